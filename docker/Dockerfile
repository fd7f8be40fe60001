# pvtol-mav: the offboard service and the built-in SITL in one slim image, for amd64 and arm64 (a Raspberry Pi or
# a Jetson beside the autopilot):
#   docker build -f docker/Dockerfile -t pvtol-mav .
#   docker buildx build --platform linux/amd64,linux/arm64 -f docker/Dockerfile -t pvtol-mav .
# Every dependency has wheels for both; JSBSim (the optional F450 plant) has x86-64 wheels only, so arm64 images
# go without it (`--plant jsbsim` then says so in one line).
FROM python:3.11-slim

ARG TARGETARCH
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 MAVLINK20=1 PVTOL_STATUS_FILE=/tmp/pvtol-status.json
WORKDIR /app
COPY pyproject.toml README.md ./
COPY pvtol_mav ./pvtol_mav
COPY sitl ./sitl
COPY examples ./examples
RUN if [ "${TARGETARCH:-amd64}" = "amd64" ]; then pip install --no-cache-dir '.[jsbsim]'; \
    else pip install --no-cache-dir --only-binary=:all: .; fi \
    && useradd --create-home --uid 10001 --groups dialout pvtol \
    && mkdir -p /logs && chown pvtol /logs
USER pvtol
VOLUME ["/logs"]
# `serve` writes its status file each second: healthy while it runs with a live autopilot link (`fly` and `sitl`
# containers set their own check in compose.yaml)
HEALTHCHECK --interval=10s --timeout=5s --start-period=30s --retries=3 \
    CMD ["sh", "-c", "pvtol-mav health --status-file \"$PVTOL_STATUS_FILE\""]
ENTRYPOINT ["pvtol-mav"]
CMD ["--help"]
