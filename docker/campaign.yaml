# Fault campaigns on a Dask cluster: a scheduler, N workers (each flight runs inside a worker: the built-in SITL
# and the service on the worker's loopback) and the campaign client, all from the pvtol-mav image.
#
#   docker compose -f docker/campaign.yaml up --scale worker=4           # 4 worker containers, 1 flight each
#   CAMPAIGN_FLIGHTS=1000 CAMPAIGN_SEED=7 docker compose -f docker/campaign.yaml up
#
# Workers on other machines join the same scheduler: `dask worker tcp://SCHEDULER_HOST:8786 --nthreads 1`
# (pvtol-mav installed there), and any machine runs a campaign on it with
# `pvtol-mav campaign --scheduler tcp://SCHEDULER_HOST:8786`. The table and summary land in ${PVTOL_LOGS}.
name: pvtol-campaign

x-pvtol: &pvtol
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: ${PVTOL_IMAGE:-pvtol-mav:latest}
  networks: [campaign]

services:
  scheduler:
    <<: *pvtol
    entrypoint: ["dask", "scheduler"]
    command: ["--host", "0.0.0.0", "--port", "8786", "--no-dashboard"]
    environment:
      # a flight whose worker died runs once more, then counts as lost (what the embedded cluster does)
      DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES: "1"
    ports:
      - "${DASK_SCHEDULER_PORT:-8786}:8786"
    healthcheck:
      test: ["CMD", "python", "-c", "import socket; socket.create_connection(('127.0.0.1', 8786), 2)"]
      interval: 5s
      timeout: 3s
      retries: 10

  worker:
    <<: *pvtol
    entrypoint: ["dask", "worker"]
    command: ["tcp://scheduler:8786", "--nworkers", "${DASK_WORKER_PROCS:-1}", "--nthreads", "1", "--no-dashboard"]
    deploy:
      replicas: ${DASK_WORKERS:-2}
    depends_on:
      scheduler:
        condition: service_healthy

  campaign:
    <<: *pvtol
    command:
      - campaign
      - --scheduler=tcp://scheduler:8786
      - --flights=${CAMPAIGN_FLIGHTS:-20}
      - --seed=${CAMPAIGN_SEED:-1}
      - --out=/logs/campaign
    volumes:
      - ${PVTOL_LOGS:-./logs}:/logs
    depends_on:
      scheduler:
        condition: service_healthy
      worker:
        condition: service_started

networks:
  campaign:
    driver: bridge
