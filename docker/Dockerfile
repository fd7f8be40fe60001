# pvtol-mav: the offboard service and the built-in SITL in one slim image.
#   docker build -f docker/Dockerfile -t pvtol-mav .
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 MAVLINK20=1
WORKDIR /app
COPY pyproject.toml README.md ./
COPY pvtol_mav ./pvtol_mav
COPY sitl ./sitl
COPY examples ./examples
RUN pip install --no-cache-dir . \
    && useradd --create-home --uid 10001 pvtol \
    && mkdir -p /logs && chown pvtol /logs
USER pvtol
VOLUME ["/logs"]
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
    CMD ["python", "-c", "import pvtol_mav.control, sitl; print('ok')"]
ENTRYPOINT ["pvtol-mav"]
CMD ["--help"]
