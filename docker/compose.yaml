# Whole SITL set-ups: a broker, a simulated vehicle and the offboard service on a private network.
#
#   docker compose -f docker/compose.yaml --profile builtin up          # the built-in SITL (quad, PX4 flavour)
#   PVTOL_CONNECT=udpin://0.0.0.0:14540 docker compose -f docker/compose.yaml --profile px4 up
#   PVTOL_CONNECT=tcp://ardupilot:5760 PVTOL_AUTOPILOT=ardupilot docker compose -f docker/compose.yaml --profile ardupilot up
#
# Everything is set by environment variables (defaults after ":-").
name: pvtol-mav

x-pvtol: &pvtol
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: ${PVTOL_IMAGE:-pvtol-mav:latest}
  networks: [pvtol]

services:
  mosquitto:
    image: ${MOSQUITTO_IMAGE:-eclipse-mosquitto:2}
    volumes:
      - ./mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
    ports:
      - "${MQTT_PORT:-1883}:1883"
    networks: [pvtol]
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-t", "$$SYS/broker/uptime", "-C", "1", "-W", "3"]
      interval: 10s
      timeout: 5s
      retries: 5

  sitl:
    <<: *pvtol
    profiles: [builtin]
    command:
      - sitl
      - --plant=${SITL_PLANT:-quad}
      - --autopilot=${SITL_AUTOPILOT:-px4}
      - --speedup=${SITL_SPEEDUP:-1}
      - --sensors=${SITL_SENSORS:-mocap}
      - --mavlink=udpout://service:14540
      - --mavlink=udpout://${GCS_HOST:-host.docker.internal}:14550

  px4:
    profiles: [px4]
    image: ${PX4_SITL_IMAGE:-jonasvautherin/px4-gazebo-headless:1.14.3}
    command: ["service"]  # the host that receives the offboard link (port 14540)
    networks: [pvtol]

  ardupilot:
    profiles: [ardupilot]
    image: ${ARDUPILOT_SITL_IMAGE:-radarku/ardupilot-sitl:latest}
    networks: [pvtol]
    expose: ["5760"]

  service:
    <<: *pvtol
    depends_on:
      mosquitto:
        condition: service_healthy
    command:
      - fly
      - --connect=${PVTOL_CONNECT:-udpin://0.0.0.0:14540}
      - --autopilot=${PVTOL_AUTOPILOT:-auto}
      - --config=${PVTOL_CONFIG:-/app/examples/default.toml}
      - --mqtt=mqtt://mosquitto:1883
      - --mqtt-id=${VEHICLE_ID:-1}
      - --log=/logs
      - --report=/logs/report.json
    volumes:
      - ${PVTOL_LOGS:-./logs}:/logs

networks:
  pvtol:
    driver: bridge
