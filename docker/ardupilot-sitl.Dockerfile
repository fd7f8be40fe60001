# ArduCopter SITL (its built-in multicopter model, headless) built from the upstream sources at a pinned stable tag.
#   docker build -f docker/ardupilot-sitl.Dockerfile -t pvtol-mav/ardupilot-sitl:copter-4.5.7 docker
#   docker run --rm --init -p 5760:5760 -e ARDUPILOT_PARAMS="GUID_OPTIONS=8" pvtol-mav/ardupilot-sitl:copter-4.5.7
# The runtime stage holds build/sitl/bin/arducopter and Tools/autotest/default_params/copter.parm only.
# See ardupilot-sitl-entrypoint.sh for the environment.

ARG UBUNTU=ubuntu:22.04

FROM ${UBUNTU} AS build
ARG ARDUPILOT_VERSION=Copter-4.5.7
ARG ARDUPILOT_REPO=https://github.com/ArduPilot/ardupilot.git
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN apt-get update \
    && apt-get install -y --no-install-recommends ca-certificates git build-essential python3 python3-pip \
    && rm -rf /var/lib/apt/lists/*
# empy 3 (not 4) for the DroneCAN code generator; pymavlink/future for mavgen; pexpect as sim_vehicle.py uses.
RUN python3 -m pip install empy==3.3.4 future pexpect pymavlink dronecan lxml pyserial
WORKDIR /src
RUN git clone --recursive --depth 1 --shallow-submodules --branch "${ARDUPILOT_VERSION}" "${ARDUPILOT_REPO}" ardupilot \
    && test "$(git -C ardupilot rev-parse "refs/tags/${ARDUPILOT_VERSION}^{commit}")" = "$(git -C ardupilot rev-parse HEAD)"
WORKDIR /src/ardupilot
RUN ./waf configure --board sitl \
    && ./waf copter \
    && test -x build/sitl/bin/arducopter \
    && test -f Tools/autotest/default_params/copter.parm

FROM ${UBUNTU}
ARG ARDUPILOT_VERSION=Copter-4.5.7
RUN apt-get update \
    && apt-get install -y --no-install-recommends libstdc++6 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 10003 ardupilot
COPY --from=build /src/ardupilot/build/sitl/bin/arducopter /opt/ardupilot/bin/arducopter
COPY --from=build /src/ardupilot/Tools/autotest/default_params/copter.parm /opt/ardupilot/copter.parm
COPY ardupilot-sitl-entrypoint.sh /usr/local/bin/ardupilot-sitl-entrypoint
RUN chmod 0755 /usr/local/bin/ardupilot-sitl-entrypoint
LABEL org.opencontainers.image.title="ArduCopter SITL (headless)" \
      org.opencontainers.image.source="https://github.com/ArduPilot/ardupilot" \
      org.opencontainers.image.version="${ARDUPILOT_VERSION}"
ENV ARDUPILOT_BIN=/opt/ardupilot/bin/arducopter ARDUPILOT_DEFAULTS=/opt/ardupilot/copter.parm SITL_SPEEDUP=1
USER ardupilot
WORKDIR /home/ardupilot
# SERIAL0: MAVLink on TCP 5760 (SITL's default "tcp:0:wait": it waits for the first client before it starts).
EXPOSE 5760/tcp
# Up once something listens on TCP 5760 (0x1680); read from /proc, since a probe connection would be taken as
# the vehicle's MAVLink client.
HEALTHCHECK --interval=2s --timeout=2s --start-period=5s --retries=15 \
    CMD grep -qi '^ *[0-9]*: [0-9A-F]*:1680 00000000:0000 0A ' /proc/net/tcp
ENTRYPOINT ["/usr/local/bin/ardupilot-sitl-entrypoint"]
