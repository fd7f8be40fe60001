# Whole SITL set-ups: a broker, a simulated vehicle and the offboard service on a private network.
#
#   docker compose -f docker/compose.yaml --profile builtin up          # the built-in SITL (quad, PX4 flavour)
#   docker compose -f docker/compose.yaml --profile px4 up              # PX4 v1.15.4 SITL (SIH, headless)
#   PVTOL_CONNECT=tcp://ardupilot:5760 PVTOL_AUTOPILOT=ardupilot docker compose -f docker/compose.yaml --profile ardupilot up
#   docker compose -f docker/compose.yaml --profile serve up -d        # the long-running service and a built-in SITL;
#   mosquitto_pub -t pvtol/1/cmd -m '{"v":1,"cmd":"takeoff"}'          # fly a mission (again and again)
#
# The px4 and ardupilot images are built here from the upstream sources at pinned tags (px4-sitl.Dockerfile,
# ardupilot-sitl.Dockerfile; the first build takes a while):
#   docker compose -f docker/compose.yaml --profile px4 --profile ardupilot build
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
    healthcheck: {disable: true}
    command:
      - sitl
      - --plant=${SITL_PLANT:-quad}
      - --autopilot=${SITL_AUTOPILOT:-px4}
      - --speedup=${SITL_SPEEDUP:-1}
      - --sensors=${SITL_SENSORS:-auto}
      - --connect=udpout://service:14540
      - --connect=udpout://${GCS_HOST:-host.docker.internal}:14550

  px4:
    profiles: [px4]
    build:
      context: .
      dockerfile: px4-sitl.Dockerfile
    image: ${PX4_SITL_IMAGE:-pvtol-mav/px4-sitl:1.15.4}  # the tag the local build gets
    pull_policy: build  # never pulled from a registry: built (from the layer cache once built)
    init: true
    environment:
      PX4_OFFBOARD_HOST: service  # PX4 sends the offboard link to service:14540 (PVTOL_CONNECT's default)
      PX4_GCS_HOST: ${GCS_HOST:-host.docker.internal}  # the GCS link (UDP 14550); unresolvable: a warning only
      PX4_SIM_SPEED_FACTOR: ${SITL_SPEEDUP:-1}
    networks: [pvtol]
    expose: ["14580/udp", "18570/udp"]

  ardupilot:
    profiles: [ardupilot]
    build:
      context: .
      dockerfile: ardupilot-sitl.Dockerfile
    image: ${ARDUPILOT_SITL_IMAGE:-pvtol-mav/ardupilot-sitl:copter-4.5.7}  # the tag the local build gets
    pull_policy: build
    init: true
    environment:
      SITL_SPEEDUP: ${SITL_SPEEDUP:-1}
      ARDUPILOT_PARAMS: GUID_OPTIONS=${ARDUPILOT_GUID_OPTIONS:-0} ${ARDUPILOT_PARAMS:-}
    networks: [pvtol]
    expose: ["5760"]

  service:
    <<: *pvtol
    profiles: [builtin, px4, ardupilot]
    healthcheck: {disable: true}  # one flight, then it exits
    depends_on:
      mosquitto:
        condition: service_healthy
      ardupilot:  # the service connects to it (TCP 5760); only with the ardupilot profile
        condition: service_healthy
        required: false
    command:
      - fly
      - --connect=${PVTOL_CONNECT:-udpin://0.0.0.0:14540}
      - --autopilot=${PVTOL_AUTOPILOT:-auto}
      - --config=${PVTOL_CONFIG:-/app/examples/default.toml}
      - --mqtt=mqtt://mosquitto:1883
      - --mqtt-id=${VEHICLE_ID:-1}
      - --log=/logs
      - --report=/logs/report.json
      - --arm  # the SITL is another container, not loopback: arming it is what `compose up` asks for
    volumes:
      - ${PVTOL_LOGS:-./logs}:/logs

  # the companion-computer service: keeps its link, flies a mission per `takeoff` command, restarts on failure
  sitl-serve:
    <<: *pvtol
    profiles: [serve]
    healthcheck: {disable: true}
    command:
      - sitl
      - --plant=${SITL_PLANT:-quad}
      - --autopilot=${SITL_AUTOPILOT:-px4}
      - --speedup=${SITL_SPEEDUP:-1}
      - --connect=udpout://serve:14540
      - --connect=udpout://${GCS_HOST:-host.docker.internal}:14550

  serve:
    <<: *pvtol
    profiles: [serve]
    restart: unless-stopped
    stop_grace_period: 90s  # SIGTERM in flight lands first
    depends_on:
      mosquitto:
        condition: service_healthy
    command:
      - serve
      - --connect=${PVTOL_SERVE_CONNECT:-udpin://0.0.0.0:14540}
      - --autopilot=${PVTOL_AUTOPILOT:-auto}
      - --config=${PVTOL_CONFIG:-/app/examples/default.toml}
      - --mqtt=mqtt://mosquitto:1883
      - --mqtt-id=${VEHICLE_ID:-1}
      - --log=/logs
      - --status-file=/tmp/pvtol-status.json
    volumes:
      - ${PVTOL_LOGS:-./logs}:/logs
    # a serial autopilot instead (PVTOL_SERVE_CONNECT=serial:///dev/ttyACM0:921600):
    # devices: ["/dev/ttyACM0:/dev/ttyACM0"]

networks:
  pvtol:
    driver: bridge
