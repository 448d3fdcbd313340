"""Benchmarks and result checks for progress_pipeline (not part of the test suite)."""
