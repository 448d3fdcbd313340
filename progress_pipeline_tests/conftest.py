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

# The suite runs its files on two workers (`-n 2 --dist loadfile`), each file whole on one worker, handed out in
# collection order (pyproject's addopts: --no-loadscope-reorder; xdist's own order, most tests first, left the
# slow files with few tests to the end, where one of them ran alone: worker sums 1128 / 874 s on main 873cc2a).
# So the slowest files are collected first (longest first: the two workers finish together), the rest after them
# in their usual order; the order of the tests inside a file is unchanged. Seconds per file (setup, calls and
# teardown summed, --durations=0) on main 873cc2a, the machine shared (load 4-5 on 2 cores): re-measure and
# re-sort when a file's time moves by much.
SLOWEST_FIRST = (
    "orchestration/test_production.py",  # 276 s
    "method/test_auto_registration.py",  # 222
    "method/test_coverage.py",  # 192
    "tools/test_faults.py",  # 185
    "orchestration/test_ui_end_to_end.py",  # 174
    "tools/test_units.py",  # 155
    "tools/test_end_to_end.py",  # 142
    "method/test_shifted_scans.py",  # 98
    "tools/test_evaluation.py",  # 85
    "orchestration/test_assets.py",  # 82
    "method/test_patterns.py",  # 73
    "report/test_report_end_to_end.py",  # 64
    "report/test_ifc_outputs.py",  # 52
    "orchestration/test_webserver.py",  # 48
    "simulate/test_ifc_model.py",  # 36 idle (the IFC demo against the STL demo, added after the profile)
    "simulate/test_family.py",  # 35
    "report/test_report_units.py",  # 27
    "simulate/test_simulate.py",  # 26
)
_TESTS = Path(__file__).resolve().parent


def pytest_collection_modifyitems(items):
    """The files of ``SLOWEST_FIRST`` first, in its order; a stable sort keeps every file's own test order."""
    rank = {name: k for k, name in enumerate(SLOWEST_FIRST)}

    def key(item):
        path = Path(item.path)
        rel = path.relative_to(_TESTS).as_posix() if path.is_relative_to(_TESTS) else ""
        return rank.get(rel, len(SLOWEST_FIRST))

    items.sort(key=key)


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
