# The webserver's and the daemon's workspace in a deployment: the code location is served by its own process
# (the "code-server" service of docker-compose.yaml; the chart's user-code deployment on Kubernetes writes its
# own), so both see the same definitions and the runs it launches outlive a restart of either.
load_from:
  - grpc_server:
      host: code-server
      port: 4000
      location_name: progress_pipeline
