# Values for Dagster's official Helm chart (https://docs.dagster.io/deployment/oss/deployment-options/kubernetes):
#
#   helm repo add dagster https://dagster-io.github.io/helm
#   kubectl create secret generic progress-pipeline-s3 --from-literal=AWS_ACCESS_KEY_ID=... \
#     --from-literal=AWS_SECRET_ACCESS_KEY=... [--from-literal=AWS_ENDPOINT_URL=https://minio.example:9000]
#   kubectl create secret generic dagster-postgresql-secret --from-literal=postgresql-password=...
#   helm upgrade --install progress-pipeline dagster/dagster --version 1.13.27 -f deploy/helm/values.yaml
#
# What it stands up: the webserver and the daemon (Dagster's own images), one user-code deployment serving
# progress_pipeline's definitions (the image of deploy/Dockerfile), runs as Kubernetes Jobs (K8sRunLauncher),
# one pod per run: a date run is one pod, and the daemon's run queue keeps at most K of them running at once
# (the pool limit below). The instance is PostgreSQL (an external, managed server: back it up), the lake and
# the steps' logs are in the bucket.
#
# No executor override: a run does not fan out. Each scan date is its own run (so its own pod); within it the
# six steps share the date's clouds in one process (deploy/dagster.yaml's note; one process per step measured
# 3x slower), so dagster_k8s.k8s_job_executor, a pod per step, would only add pod start-ups and reloads.
#
# Checked against the chart's values.schema.json (deploy/helm/values.schema.json, the parts these values use) by
# progress_pipeline_tests/tools/test_deploy.py.

global:
  postgresqlSecretName: dagster-postgresql-secret

dagsterWebserver:
  envSecrets:
    - name: progress-pipeline-s3 # the webserver reads the steps' logs from the bucket

dagster-user-deployments:
  enabled: true
  deployments:
    - name: progress-pipeline
      image:
        repository: registry.example.org/progress-pipeline # the image of deploy/Dockerfile, pushed
        tag: "0.1.0"
        pullPolicy: IfNotPresent
      codeServerArgs:
        - "-m"
        - "progress_pipeline.orchestration.definitions"
        - "-a"
        - "defs"
      port: 3030
      includeConfigInLaunchedRuns:
        enabled: true # the run pods get this deployment's env, secrets and image
      env:
        - name: PROGRESS_PIPELINE_LAKE
          value: s3://progress-pipeline/lake
        - name: AWS_REGION
          value: us-east-1
      envSecrets:
        - name: progress-pipeline-s3
      resources:
        requests:
          cpu: 500m
          memory: 1Gi # the code server lists the lake and builds the definitions; it runs no date

runLauncher:
  type: K8sRunLauncher
  config:
    k8sRunLauncher:
      imagePullPolicy: IfNotPresent
      loadInclusterConfig: true
      envConfigMaps: []
      envSecrets:
        - name: progress-pipeline-s3
      envVars: []
      volumeMounts: []
      volumes: []
      # One date run of a 3-6 M-point epoch (README, "Sizing"): ~2 cores busy, peak ~7 GB at 6 M points.
      resources:
        requests:
          cpu: "2"
          memory: 8Gi
        limits:
          memory: 10Gi
      failPodOnRunFailure: true

postgresql:
  enabled: false # an external, managed PostgreSQL (backups, point-in-time recovery)
  postgresqlHost: postgres.example.org
  postgresqlUsername: dagster
  postgresqlDatabase: dagster
  postgresqlParams:
    sslmode: require
  service:
    port: 5432

computeLogManager:
  type: S3ComputeLogManager
  config:
    s3ComputeLogManager:
      bucket: progress-pipeline
      prefix: dagster-compute-logs
      skipEmptyFiles: true

dagsterDaemon:
  envSecrets:
    - name: progress-pipeline-s3 # the upload sensor lists the bucket's landing area
  runCoordinator:
    enabled: true
    type: QueuedRunCoordinator
    config:
      queuedRunCoordinator: # the limits are in additionalInstanceConfig.concurrency (Dagster refuses both)
        dequeueIntervalSeconds: 1 # a launched run starts within a second, not Dagster's 5 s
  runMonitoring:
    enabled: true
    startTimeoutSeconds: 300
    pollIntervalSeconds: 60
    maxResumeRunAttempts: 0
  runRetries:
    enabled: true
    maxRetries: 1
    retryOnAssetOrOpFailure: false # a pod killed or evicted is retried; a date with bad input fails for good

# Pools at run granularity: a date run holds one slot of "progress_pipeline_scan_dates" while it runs, so its
# limit is how many date pods run at once. Set it to what the node pool holds (8 GB and 2 cores a date) with
# `progress-pipeline backfill --submit --parallel K` or `dagster instance concurrency set progress_pipeline_scan_dates K`.
additionalInstanceConfig:
  concurrency:
    runs:
      max_concurrent_runs: 32 # every kind of run: date pods, project inputs, roll-ups
    pools:
      granularity: run
      default_limit: 8

telemetry:
  enabled: false
