"""Dagster orchestration: per-project asset groups over the lake's landing area, date partitions, the upload
sensor, roll-ups refreshed by automation, lineage in Parquet. Thin glue over ``pipeline.py`` and ``io/``.

``definitions.defs`` is the code location (see workspace.yaml); ``runner`` materializes in-process for the CLI.
"""
