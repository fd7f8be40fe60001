# Logins, an ACL and signed commands on top of compose.yaml: only the operator may command a vehicle.
#
#   docker compose -f docker/compose.yaml -f docker/compose.auth.yaml --profile serve up -d
#
# The secrets, made once in docker/secrets/ (never committed; the image's user pvtol, uid 10001, reads them):
#   mkdir -p docker/secrets && cd docker/secrets && umask 077
#   openssl rand -hex 32 > command.key                 # the operator's key: the service checks every command with it
#   openssl rand -hex 16 > service.password; openssl rand -hex 16 > operator.password
#   docker run --rm -v "$PWD:/s" eclipse-mosquitto:2 sh -c 'mosquitto_passwd -c -b /s/passwd pvtol-service \
#       "$(cat /s/service.password)" && mosquitto_passwd -b /s/passwd operator "$(cat /s/operator.password)"'
#   sudo chown 10001 command.key service.password      # mode 0600, owned by the service's user
# and a command, signed, from the host (the operator's login and key):
#   PVTOL_MQTT_PASSWORD_FILE=docker/secrets/operator.password PVTOL_COMMAND_KEY_FILE=docker/secrets/command.key \
#       pvtol-mav command takeoff --mqtt mqtt://operator@localhost:1883
services:
  mosquitto:
    volumes:
      - ./mosquitto-auth.conf:/mosquitto/config/mosquitto.conf:ro
      - ./mosquitto.acl:/mosquitto/config/acl:ro
      - ${MQTT_PASSWD_FILE:-./secrets/passwd}:/mosquitto/config/passwd:ro
    healthcheck:  # anonymous is refused on 1883: the check uses the container's own loopback listener
      test: ["CMD", "mosquitto_sub", "-p", "1880", "-t", "$$SYS/broker/uptime", "-C", "1", "-W", "3"]

  service:
    environment: &pvtol-auth
      PVTOL_MQTT_USERNAME: pvtol-service
      PVTOL_MQTT_PASSWORD_FILE: /run/secrets/mqtt_service_password
      PVTOL_COMMAND_KEY_FILE: /run/secrets/command_key
    secrets: [mqtt_service_password, command_key]

  serve:
    environment: *pvtol-auth
    secrets: [mqtt_service_password, command_key]

secrets:
  mqtt_service_password:
    file: ${MQTT_SERVICE_PASSWORD_FILE:-./secrets/service.password}
  command_key:
    file: ${PVTOL_COMMAND_KEY_HOST_FILE:-./secrets/command.key}
