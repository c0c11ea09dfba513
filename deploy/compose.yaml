# rackqc on one host: PostgreSQL, a Dask scheduler and two workers, the nightly job and the
# dashboard, all but PostgreSQL from the image of ../Dockerfile. Walk-through: docs/deploy.md.
#
#   cp deploy/env.example deploy/.env          # then set RACKQC_PG_PASSWORD and RACKQC_INBOX in it
#   python -m rackqc.dashboard.auth deploy/users alice  # dashboard users (hashes only)
#   docker compose -f deploy/compose.yaml up -d --build
#   docker compose -f deploy/compose.yaml run --rm nightly   # what deploy/crontab runs every night
name: rackqc

x-rackqc: &rackqc
  image: rackqc:latest
  build:
    context: ..
  environment:
    RACKQC_DATA: /data
    RACKQC_DB: postgresql+psycopg://rackqc:${RACKQC_PG_PASSWORD:?set RACKQC_PG_PASSWORD in deploy/.env}@postgres:5432/rackqc
  # The Parquet series, archive and quarantine: the nightly job writes them, the Dask workers
  # read and write them, the dashboard reads them. One host, one volume (docs/deploy.md).
  volumes:
    - data:/data
  depends_on:
    postgres:
      condition: service_healthy

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: rackqc
      POSTGRES_DB: rackqc
      POSTGRES_PASSWORD: ${RACKQC_PG_PASSWORD:?set RACKQC_PG_PASSWORD in deploy/.env}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U rackqc -d rackqc"]
      interval: 5s
      retries: 30
    restart: unless-stopped

  scheduler:
    <<: *rackqc
    command: ["dask", "scheduler", "--port", "8786", "--dashboard-address", ":8787"]
    # Dask's own status pages, for this host only.
    ports:
      - "127.0.0.1:8787:8787"
    restart: unless-stopped

  worker:
    <<: *rackqc
    # One single-threaded process per worker: the models are numpy, one core each.
    command: ["dask", "worker", "tcp://scheduler:8786", "--nworkers", "1", "--nthreads", "1",
              "--memory-limit", "2GiB"]
    deploy:
      replicas: 2
    depends_on:
      postgres:
        condition: service_healthy
      scheduler:
        condition: service_started
    restart: unless-stopped

  # One-shot: not started by `up` (profile), run each night by deploy/crontab.
  nightly:
    <<: *rackqc
    profiles: ["nightly"]
    command: ["rackqc", "nightly", "/inbox",
              "--db", "postgresql+psycopg://rackqc:${RACKQC_PG_PASSWORD:?set RACKQC_PG_PASSWORD in deploy/.env}@postgres:5432/rackqc",
              "--dask", "tcp://scheduler:8786"]
    volumes:
      - data:/data
      - ${RACKQC_INBOX:?set RACKQC_INBOX in deploy/.env}:/inbox
    depends_on:
      postgres:
        condition: service_healthy
      scheduler:
        condition: service_started
    restart: "no"

  # The image's own command: rackqc serve on 0.0.0.0 with the users file below as basic auth.
  dashboard:
    <<: *rackqc
    secrets:
      - rackqc-users
    ports:
      - "8050:8050"
    restart: unless-stopped

secrets:
  rackqc-users:
    file: ./users

volumes:
  data:
  pgdata:
