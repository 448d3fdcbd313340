# progress_pipeline as a service on one machine: PostgreSQL (Dagster's runs, event log, schedules), MinIO (the
# S3-compatible store holding the lake and the steps' logs), the code location's server, the webserver (the UI,
# http://localhost:3000) and the daemon (sensors, the run queue, backfills). Runs are subprocesses of the
# code-server container (deploy/dagster.yaml: DefaultRunLauncher), at most K dates at once (the pool limit).
#
#   cd deploy && docker compose up -d --build
#   put a project folder into the lake: PROGRESS_PIPELINE_LAKE=s3://progress-pipeline/lake AWS_ENDPOINT_URL=...
#     progress-pipeline run PROJECT_DIR   (or upload into s3://progress-pipeline/lake/landing/<project>/), then
#     restart code-server (or UI: Deployment -> Reload) so the new project's assets and sensor appear.
#
# Passwords below are for a first look on a private machine: set POSTGRES_PASSWORD and MINIO_ROOT_PASSWORD in
# an .env file beside this one for anything else.
name: progress-pipeline

x-dagster-env: &dagster-env
  DAGSTER_PG_URL: postgresql://dagster:${POSTGRES_PASSWORD:-dagster}@postgres:5432/dagster
  DAGSTER_COMPUTE_LOGS_BUCKET: progress-pipeline
  PROGRESS_PIPELINE_LAKE: s3://progress-pipeline/lake
  AWS_ENDPOINT_URL: http://minio:9000
  AWS_ACCESS_KEY_ID: ${MINIO_ROOT_USER:-progress}
  AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:-progress-pipeline}
  AWS_REGION: us-east-1

x-dagster-image: &dagster-image
  image: progress-pipeline:${PROGRESS_PIPELINE_VERSION:-0.1.0}
  environment: *dagster-env
  restart: unless-stopped
  depends_on:
    postgres:
      condition: service_healthy
    minio-buckets:
      condition: service_completed_successfully

services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: dagster
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-dagster}
      POSTGRES_DB: dagster
    volumes:
      - postgres-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U dagster -d dagster"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  minio:
    image: minio/minio:latest
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-progress}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-progress-pipeline}
    volumes:
      - minio-data:/data
    ports:
      - "127.0.0.1:9001:9001" # MinIO's console
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 5s
      retries: 20
    restart: unless-stopped

  # The lake's bucket, versioned (every overwrite and delete recoverable: README, "Backups").
  minio-buckets:
    image: minio/mc:latest
    depends_on:
      minio:
        condition: service_healthy
    entrypoint: ["/bin/sh", "-c"]
    command:
      - >-
        mc alias set lake http://minio:9000 "$${MINIO_ROOT_USER}" "$${MINIO_ROOT_PASSWORD}" &&
        mc mb --ignore-existing lake/progress-pipeline &&
        mc version enable lake/progress-pipeline
    environment:
      MINIO_ROOT_USER: ${MINIO_ROOT_USER:-progress}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:-progress-pipeline}

  code-server:
    <<: *dagster-image
    build:
      context: ..
      dockerfile: deploy/Dockerfile
    # the image's default command: dagster code-server start -h 0.0.0.0 -p 4000 -m ...definitions -a defs
    healthcheck:
      test: ["CMD", "dagster", "api", "grpc-health-check", "-p", "4000"]
      interval: 10s
      timeout: 10s
      retries: 30
    deploy:
      resources:
        limits:
          memory: 12g # the runs live here: K date runs of README "Sizing" plus the server itself

  webserver:
    <<: *dagster-image
    command: ["dagster-webserver", "-h", "0.0.0.0", "-p", "3000", "-w", "/opt/dagster/dagster_home/workspace.yaml"]
    ports:
      - "127.0.0.1:3000:3000"
    depends_on:
      code-server:
        condition: service_healthy

  daemon:
    <<: *dagster-image
    command: ["dagster-daemon", "run", "-w", "/opt/dagster/dagster_home/workspace.yaml"]
    depends_on:
      code-server:
        condition: service_healthy

volumes:
  postgres-data:
  minio-data:
