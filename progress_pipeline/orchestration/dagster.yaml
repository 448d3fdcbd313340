# Dagster instance configuration of progress_pipeline (README, "Operating it in Dagster").
#
# The command line copies this file into a new instance folder (<lake>/.dagster/, or $DAGSTER_HOME when that
# folder has no dagster.yaml); from then on the copy there is the one in force: edit it, then restart the UI.
# `dagster dev` started from the repo root without DAGSTER_HOME reads this file too (storage then temporary).
telemetry:
  enabled: false

# Runs wait in a queue; the daemon starts at most max_concurrent_runs at a time. A scan-date run peaked at
# 0.97 GB resident at 0.5 M points per epoch and 1.50 GB at 6 M (docs/performance.md, "Runs through the
# daemon"), and uses one core (in-process executor). Size it as min(cores, (RAM - 2 GB) / peak per date): 2 on
# a 2-core 24 GB machine; a 16-core 32 GB machine with 6 M-point epochs takes min(16, 20) = 16.
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 2
    # the daemon looks at the queue every second, not every 5 s (Dagster's default): a run launched from the UI
    # or by a sensor starts at once; each look is one query of the run storage
    dequeue_interval_seconds: 1

# A run whose worker process died (killed, out of memory) is marked failed instead of staying "started", so
# its partition turns red and the alert sensor reports it.
run_monitoring:
  enabled: true
  start_timeout_seconds: 300
  poll_interval_seconds: 60

# Keep the sensors' tick history small: the upload sensor ticks every 30 s.
retention:
  sensor:
    purge_after_days:
      skipped: 7
      failure: 30
      success: -1
