# Dagster code location of progress_pipeline: `dagster dev -h 127.0.0.1` from this folder (see README,
# "Operating it in Dagster"). The lake is $PROGRESS_PIPELINE_LAKE or ./data_lake (relative to this folder).
load_from:
  - python_module:
      module_name: progress_pipeline.orchestration.definitions
      attribute: defs
      working_directory: .
      location_name: progress_pipeline
