# The code location of progress_pipeline, and the one image of a deployment: it serves the definitions
# (`dagster code-server start`, the default command), runs the webserver and the daemon (docker-compose.yaml
# overrides the command), and is the image of every run (DefaultRunLauncher: subprocesses of the code server;
# DockerRunLauncher / K8sRunLauncher: containers or pods of this image).
#
#   docker build -f deploy/Dockerfile -t progress-pipeline:0.1.0 .        (from the repository root)
FROM python:3.11-slim-bookworm

# open3d's shared libraries (it is imported headless: no display, no GPU)
RUN apt-get update \
    && apt-get install -y --no-install-recommends libusb-1.0-0 libgomp1 libgl1 libx11-6 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/progress_pipeline
COPY pyproject.toml README.md ./
COPY progress_pipeline ./progress_pipeline
# The package with the Dagster integrations it is deployed with (dagster-postgres, dagster-aws from its own
# dependencies; dagster-docker, dagster-k8s from the deploy extra), all pinned in pyproject.toml.
RUN pip install --no-cache-dir ".[deploy]" && python -c "import open3d, laspy, dagster_postgres, dagster_aws, dagster_k8s"

# The production instance (PostgreSQL from DAGSTER_PG_URL) and the workspace naming the code server.
ENV DAGSTER_HOME=/opt/dagster/dagster_home
COPY deploy/dagster.yaml deploy/workspace.yaml /opt/dagster/dagster_home/

# Nothing is written into the image at run time: the lake is in the bucket (PROGRESS_PIPELINE_LAKE=s3://...),
# Dagster's state in PostgreSQL; scratch space (the lake's local cache of scans) under /tmp.
RUN useradd --create-home --uid 1000 dagster
USER dagster
EXPOSE 4000
CMD ["dagster", "code-server", "start", "-h", "0.0.0.0", "-p", "4000", \
     "-m", "progress_pipeline.orchestration.definitions", "-a", "defs"]
