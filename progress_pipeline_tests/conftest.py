"""Shared test settings: where the real LAS/IFC fixtures live and a marker for tests that need them."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# ../shared/fixtures relative to the repo root (read in place, never copied into the repo).
FIXTURES = Path(
    os.environ.get("PROGRESS_PIPELINE_FIXTURES") or Path(__file__).resolve().parents[1].parent / "shared" / "fixtures"
)
LAS_FIXTURES = sorted((FIXTURES / "las").glob("*.la[sz]"))
IFC_FIXTURES = sorted((FIXTURES / "ifc").glob("*.ifc"))

requires_fixtures = pytest.mark.skipif(not LAS_FIXTURES, reason="../shared/fixtures not found (real LAS/IFC test data)")


# `progress-pipeline run` goes through a data lake (default $PROGRESS_PIPELINE_LAKE or ./data_lake): keep tests
# out of the repository's data_lake/. Module-scoped fixtures see the session lake, each test its own.
# The command line records its runs into $DAGSTER_HOME when set: a developer's own instance must not collect the
# tests' runs, so without a test setting it each lake keeps its instance (<lake>/.dagster).
@pytest.fixture(scope="session", autouse=True)
def _session_lake(tmp_path_factory):
    patch = pytest.MonkeyPatch()
    patch.setenv("PROGRESS_PIPELINE_LAKE", str(tmp_path_factory.mktemp("session_lake")))
    patch.delenv("DAGSTER_HOME", raising=False)
    yield
    patch.undo()


@pytest.fixture(autouse=True)
def _test_lake(tmp_path, monkeypatch):
    monkeypatch.setenv("PROGRESS_PIPELINE_LAKE", str(tmp_path / "data_lake"))
    monkeypatch.delenv("DAGSTER_HOME", raising=False)  # `run` records into $DAGSTER_HOME: never a developer's


@pytest.fixture
def tiny_project(tmp_path) -> Path:
    """The tiny bridge (``builders.make_project``) as a fresh project folder of this test."""
    from progress_pipeline_tests.builders import make_project

    return make_project(tmp_path / "tiny")
