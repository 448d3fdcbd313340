# The production Dagster instance of progress_pipeline (SPEC: "deploy/dagster.yaml is the production instance
# configuration, Postgres from DAGSTER_PG_URL"). Every Dagster process of a deployment reads it from
# $DAGSTER_HOME/dagster.yaml: the code server, the webserver, the daemon, the run workers, and the
# `progress-pipeline run | backfill` command line (which then records its runs here too).
#
# Environment it needs (README, "Production"):
#   DAGSTER_PG_URL               postgresql://USER:PASSWORD@HOST:5432/DATABASE   (runs, event log, schedules)
#   DAGSTER_COMPUTE_LOGS_BUCKET  bucket for the steps' stdout/stderr (the lake's bucket will do)
#   AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION   the S3-compatible store (boto3's own
#                                variables; leave AWS_ENDPOINT_URL unset on AWS itself)
#   PROGRESS_PIPELINE_LAKE       s3://BUCKET/PREFIX, read by the code location, not by this file
#
# The Kubernetes deployment does not use this file: the Helm chart writes the same instance from
# deploy/helm/values.yaml (K8sRunLauncher there).

# Runs, the event log (materializations, partitions, pool slots) and schedule/sensor state on PostgreSQL.
storage:
  postgres:
    postgres_url:
      env: DAGSTER_PG_URL

# Runs are queued and the daemon launches them within the limits below.
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    dequeue_interval_seconds: 1 # a launched run starts within a second, not Dagster's 5 s; one query a look

concurrency:
  runs:
    max_concurrent_runs: 8 # every kind of run at once: date runs, project inputs, roll-ups
  pools:
    # A date run holds one slot of the pool "progress_pipeline_scan_dates" (every date asset is in it) from the
    # moment it is launched until it ends, so the pool's limit K is the number of dates computing at once.
    # `progress-pipeline backfill --submit --parallel K` sets it (default from the measured memory per date,
    # docs/performance.md), as does `dagster instance concurrency set progress_pipeline_scan_dates K`.
    granularity: run
    default_limit: 2 # K until one of the above sets it: two 3-6 M-point dates fit in 8 GB

# How a dequeued run starts. The default: a subprocess of the code server that serves the run's code location
# (one machine, or docker-compose). The alternatives, from the integrations pinned in pyproject.toml's
# `deploy` extra:
#
#   DockerRunLauncher (a container per run, from the code server's image; docker-compose with the Docker socket
#   mounted into the daemon):
#     run_launcher:
#       module: dagster_docker
#       class: DockerRunLauncher
#       config:
#         env_vars: [DAGSTER_PG_URL, DAGSTER_COMPUTE_LOGS_BUCKET, PROGRESS_PIPELINE_LAKE, AWS_ENDPOINT_URL,
#                    AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION]
#         network: progress_pipeline
#
#   K8sRunLauncher (a Kubernetes Job per run): configured by the Helm chart, deploy/helm/values.yaml.
run_launcher:
  module: dagster.core.launcher
  class: DefaultRunLauncher

# A run whose worker died (machine restart, out of memory) is marked failed after the timeouts below instead
# of hanging, and launched again once (only for such crashes: a date whose input is bad fails for good).
run_monitoring:
  enabled: true
  start_timeout_seconds: 300
  poll_interval_seconds: 30
run_retries:
  enabled: true
  max_retries: 1
  retry_on_asset_or_op_failure: false

# The steps' stdout/stderr, shown in the UI, in the bucket (no volume shared between the processes).
compute_logs:
  module: dagster_aws.s3.compute_log_manager
  class: S3ComputeLogManager
  config:
    bucket:
      env: DAGSTER_COMPUTE_LOGS_BUCKET
    prefix: dagster-compute-logs
    skip_empty_files: true

telemetry:
  enabled: false
