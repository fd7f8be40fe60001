# PX4 SITL (SIH: simulator-in-hardware, headless, no Gazebo) built from the upstream sources at a pinned tag.
#   docker build -f docker/px4-sitl.Dockerfile -t pvtol-mav/px4-sitl:1.15.4 docker
#   docker run --rm --init -e PX4_OFFBOARD_HOST=<host of the offboard API> pvtol-mav/px4-sitl:1.15.4
# The runtime stage holds build/px4_sitl_default (its bin/ and etc/, i.e. the px4 binary, its px4-* command links
# and the generated ROMFS) and nothing of the source tree. See px4-sitl-entrypoint.sh for the environment.

ARG UBUNTU=ubuntu:22.04

FROM ${UBUNTU} AS build
# The upstream tag; px4-sitl-patch.sh checks the lines it changes, so another tag fails the build loudly.
ARG PX4_VERSION=v1.15.4
ARG PX4_REPO=https://github.com/PX4/PX4-Autopilot.git
ENV DEBIAN_FRONTEND=noninteractive PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        ca-certificates git build-essential cmake ninja-build python3 python3-pip \
    && rm -rf /var/lib/apt/lists/*
# The Python modules the PX4 build runs (message generation, ROMFS, parameters, Kconfig).
RUN python3 -m pip install \
        empy==3.3.4 jinja2 pyyaml kconfiglib jsonschema future packaging pyros-genmsg numpy toml pyserial psutil \
        setuptools lxml
WORKDIR /src
# --branch with a tag: a detached checkout at the tag, whose ref is fetched (the build's version comes from
# `git describe --tags`).
RUN git clone --depth 1 --branch "${PX4_VERSION}" "${PX4_REPO}" PX4-Autopilot \
    && git -C PX4-Autopilot submodule update --init --recursive --depth 1 --jobs 8 \
    && test "$(git -C PX4-Autopilot rev-parse "refs/tags/${PX4_VERSION}^{commit}")" = "$(git -C PX4-Autopilot rev-parse HEAD)"
WORKDIR /src/PX4-Autopilot
# `px4` also generates the ROMFS (build/px4_sitl_default/etc) and the bin/px4-* command links.
RUN cmake -S . -B build/px4_sitl_default -G Ninja -DCONFIG=px4_sitl_default \
    && ninja -C build/px4_sitl_default px4 \
    && test -x build/px4_sitl_default/bin/px4 \
    && test -f build/px4_sitl_default/etc/init.d-posix/rcS \
    && test -f build/px4_sitl_default/etc/init.d-posix/airframes/10040_sihsim_quadx
COPY px4-sitl-patch.sh /usr/local/bin/px4-sitl-patch.sh
RUN sh /usr/local/bin/px4-sitl-patch.sh build/px4_sitl_default/etc

FROM ${UBUNTU}
ARG PX4_VERSION=v1.15.4
ENV DEBIAN_FRONTEND=noninteractive
# bc: rcS computes the failsafe timeouts with it when PX4_SIM_SPEED_FACTOR is set (a factor other than 1).
RUN apt-get update \
    && apt-get install -y --no-install-recommends bc libstdc++6 \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --create-home --uid 10002 px4
COPY --from=build /src/PX4-Autopilot/build/px4_sitl_default/bin /opt/px4_sitl_default/bin
COPY --from=build /src/PX4-Autopilot/build/px4_sitl_default/etc /opt/px4_sitl_default/etc
COPY px4-sitl-entrypoint.sh /usr/local/bin/px4-sitl-entrypoint
RUN chmod 0755 /usr/local/bin/px4-sitl-entrypoint
LABEL org.opencontainers.image.title="PX4 SITL (SIH, headless)" \
      org.opencontainers.image.source="https://github.com/PX4/PX4-Autopilot" \
      org.opencontainers.image.version="${PX4_VERSION}"
ENV PX4_DIR=/opt/px4_sitl_default
USER px4
WORKDIR /home/px4
# 14580/udp: the offboard link (PX4 sends to <PX4_OFFBOARD_HOST>:14540); 18570/udp: the GCS link (sends to :14550).
EXPOSE 14580/udp 18570/udp
# Up once the offboard link's socket (UDP 14580 = 0x38E4) is bound, i.e. rcS got through px4-rc.mavlink.
HEALTHCHECK --interval=5s --timeout=3s --start-period=10s --retries=6 \
    CMD grep -qi ':38E4 ' /proc/net/udp
ENTRYPOINT ["/usr/local/bin/px4-sitl-entrypoint"]
