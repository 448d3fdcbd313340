"""Verification of a lake against its lineage: every file's bytes re-hashed and compared with what was recorded.

What is checked, per project:

* the lineage chain: ``lineage/_<project>.head`` names the newest lineage file and its sha256, and every
  lineage file names its predecessor's (``Lake.append_lineage``), so an edited, removed or added lineage
  file breaks the chain where it sits;
* asset files: each file under ``assets/<project>/`` is the version its newest lineage row records (a file
  no row names, or one a row retired, is a mismatch too);
* versions: each ``archive/`` file holds the bytes its name (their sha256) says;
* landing files: each scan and project file a lineage row read still has the bytes it had then (withdrawn
  ones in ``withdrawn/`` too); a landing file nothing has read yet has nothing to be checked against;
* reports: each file the newest ``progress_report`` lists (``reports/<project>/``) has its listed sha256, and
  every file there older than that report is listed.

Lock files (``locks/``) hold no data (who writes now) and are not checked.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

from ..errors import one_line
from ._atomic import is_temp
from .lake import (
    ARCHIVE,
    ASSETS,
    LANDING,
    LINEAGE_SCHEMA,
    PREVIOUS_KEY,
    REPORTS,
    WITHDRAWN_ASSET,
    Lake,
    head_record,
    sha256_file,
)

REPORT_ASSET = "progress_report"


@dataclass(frozen=True)
class Mismatch:
    """One file whose bytes are not what the lineage recorded (or that the lineage does not know)."""

    file: str  # lake path
    problem: str

    def __str__(self) -> str:
        return one_line(f"{self.file}: {self.problem}")


class _Hashes:
    """sha256 per file, each file read once per verification."""

    def __init__(self, lake: Lake):
        self.lake, self._seen = lake, {}

    def __call__(self, rel: str) -> str | None:
        if rel not in self._seen:
            path = self.lake.abspath(rel)
            self._seen[rel] = sha256_file(path) if path.is_file() else None
        return self._seen[rel]


def projects_in(lake: Lake) -> list[str]:
    """Every project the lake knows: in landing, in assets/ or in the lineage."""
    names = set(lake.landing_projects())
    assets = lake.root / ASSETS
    if assets.is_dir():
        names |= {p.name for p in assets.iterdir() if p.is_dir()}
    names |= {p.name.split("_")[2] for p in lake.lineage_files()}
    return sorted(names)


def verify(lake: Lake, project: str | None = None) -> list[Mismatch]:
    """Every mismatch between the lake's files and their lineage (of one project, or of all)."""
    out = []
    for name in [project] if project else projects_in(lake):
        out += verify_project(lake, name)
    return out


def verify_project(
    lake: Lake,
    project: str,
    assets: Iterable[str] | None = None,
    partitions: Iterable[str | None] | None = None,
    *,
    chain: bool = True,
    landing: bool = True,
) -> list[Mismatch]:
    """The project's mismatches; ``assets`` / ``partitions`` narrow it to those asset files (the Dagster asset
    checks), ``chain`` and ``landing`` switch the lineage-chain and landing-file parts."""
    sha = _Hashes(lake)
    out: list[Mismatch] = []
    files = lake.lineage_files(project)
    if chain:
        out += _verify_chain(lake, project, files, sha)
    assets = None if assets is None else set(assets)
    partitions = None if partitions is None else set(partitions)
    rows = []
    for path in files:
        try:
            rows.append(pq.read_table(path, schema=LINEAGE_SCHEMA).to_pylist()[0])
        except Exception:
            continue

    def wanted(row) -> bool:
        return (assets is None or row["asset"] in assets) and (partitions is None or row["partition"] in partitions)

    latest: dict[str, dict] = {}  # asset file -> its newest row
    for row in rows:
        if row["asset"] != WITHDRAWN_ASSET and row["output_file"]:
            latest[row["output_file"]] = row
    for rel, row in sorted(latest.items()):
        if not wanted(row):
            continue
        actual = sha(rel)
        run = f"run {(row['run_id'] or '-')[:8]}, {row['materialized_at']:%Y-%m-%d %H:%M:%S}"
        if row["output_hash"] is None:
            if actual is not None:
                out.append(Mismatch(rel, f"present, but its lineage retired it ({run})"))
        elif actual is None:
            out.append(Mismatch(rel, f"missing; lineage records it ({run})"))
        elif actual != row["output_hash"]:
            out.append(Mismatch(rel, _changed(lake, rel, row, run)))
    for row in rows:
        version = row.get("version_file")
        if version and wanted(row):
            actual = sha(version)
            if actual is None:
                out.append(Mismatch(version, "missing; a lineage row keeps this version of its asset here"))
            elif actual != Path(version).stem:
                out.append(Mismatch(version, f"its bytes hash to {actual[:12]}, not to its name: edited since kept"))
    if assets is None:
        named = set(latest) | {r["version_file"] for r in rows if r.get("version_file")}
        for folder in (ASSETS, ARCHIVE):
            base = lake.root / folder / project
            for path in sorted(base.rglob("*.parquet")) if base.is_dir() else []:
                rel = lake.relpath(path)
                if rel not in named and not path.name.startswith("."):
                    out.append(Mismatch(rel, "no lineage row names this file"))
    if landing and assets is None:
        out += _verify_landing(rows, sha)
    if assets is None or REPORT_ASSET in assets:
        out += _verify_report(lake, project, latest, sha)
    return out


def _changed(lake: Lake, rel: str, row: dict, run: str) -> str:
    """Why an asset file's hash differs: edited, or written by a run that never recorded it (killed)."""
    try:
        written_by = (lake.asset_provenance(rel) or {}).get("run_id")
    except Exception:
        written_by = None
    if written_by and written_by != row["run_id"]:
        return (
            f"written by run {written_by[:8]}, which recorded no lineage row (interrupted?); the newest row is from"
            f" {run}"
        )
    return f"sha256 differs from the one lineage records ({run}): edited or corrupted since written"


def _verify_chain(lake: Lake, project: str, files: list[Path], sha: _Hashes) -> list[Mismatch]:
    head_rel = lake.relpath(lake.head_path(project))
    head = None
    try:
        head = lake.read_head(project)
    except (ValueError, OSError):
        return [Mismatch(head_rel, "unreadable: it names the newest lineage file and its sha256")]
    if head is None:
        return [Mismatch(head_rel, f"missing: {len(files)} lineage files of the project are not vouched for")] * bool(
            files
        )
    out, visited = [], set()
    if isinstance(head, dict) and head == head_record(str(head.get("file")), str(head.get("sha256"))):
        name, expected, by = head["file"], head["sha256"], head_rel
    else:  # the head was edited: walk on from the newest lineage file, vouched for by nothing
        out.append(Mismatch(head_rel, "edited: its checksum does not match the lineage file and sha256 it names"))
        name = files[-1].name if files else None
        expected, by = sha(f"lineage/{name}") if name else None, head_rel
    while name:
        rel = f"lineage/{name}"
        actual = sha(rel)
        visited.add(name)
        if actual is None:
            out.append(Mismatch(rel, f"missing; {by} names it"))
            break
        if actual != expected:
            out.append(Mismatch(rel, f"sha256 differs from the one {by} records: edited since written"))
        try:
            previous = json.loads((pq.read_schema(lake.abspath(rel)).metadata or {}).get(PREVIOUS_KEY, b"{}"))
        except Exception:
            out.append(Mismatch(rel, "unreadable lineage file"))
            break
        by = rel
        if "files" in previous:  # the start of the chain: every earlier file and its hash
            for older, older_sha in previous["files"].items():
                visited.add(older)
                if sha(f"lineage/{older}") != older_sha:
                    out.append(Mismatch(f"lineage/{older}", f"missing or edited; {by} records its sha256"))
            break
        name, expected = previous.get("file"), previous.get("sha256")
    rest = [p.name for p in files if p.name not in visited]
    if rest and out:
        out.append(Mismatch("lineage/", f"{len(rest)} earlier lineage files of {project} cannot be checked past it"))
    elif rest:
        out += [Mismatch(f"lineage/{n}", "not in the project's lineage chain (added afterwards?)") for n in rest]
    return out


def _verify_landing(rows: list[dict], sha: _Hashes) -> list[Mismatch]:
    """Landing files against the newest row that read them (or that withdrew them: then their new place)."""
    recorded: dict[str, tuple[str | None, dict]] = {}
    for row in rows:
        if row["asset"] == WITHDRAWN_ASSET:
            for old in row["source_files"] or []:
                recorded.pop(old, None)  # that path may hold a new file now
            if row["output_file"]:
                recorded[row["output_file"]] = (row["output_hash"], row)
            continue
        for rel, h in zip(row["source_files"] or [], row["source_hashes"] or []):
            if rel.startswith(f"{LANDING}/"):
                recorded[rel] = (h, row)
    out = []
    for rel, (expected, row) in sorted(recorded.items()):
        actual = sha(rel)
        if actual is not None and expected is not None and actual != expected:
            out.append(
                Mismatch(
                    rel,
                    f"sha256 differs from the one lineage records ({row['asset']}, run {(row['run_id'] or '-')[:8]}):"
                    " landing files are never modified",
                )
            )
    return out


def _verify_report(lake: Lake, project: str, latest: dict, sha: _Hashes) -> list[Mismatch]:
    rel = lake.asset_rel(project, REPORT_ASSET)
    if rel not in latest or latest[rel]["output_hash"] is None or sha(rel) != latest[rel]["output_hash"]:
        return []  # no report, or the listing itself is off (reported above)
    listing = pq.read_table(lake.abspath(rel)).to_pylist()
    out, listed = [], set()
    for item in listing:
        listed.add(item["file"])
        actual = sha(item["file"])
        if actual is None:
            out.append(Mismatch(item["file"], "missing; the progress report lists it"))
        elif actual != item["sha256"]:
            out.append(Mismatch(item["file"], "sha256 differs from the one the progress report lists: edited"))
    # A file the report does not list is a mismatch when the report should have listed it: one written since
    # (a date's labelled cloud, before the report's next refresh) is not listed yet.
    listed_at = latest[rel]["materialized_at"].timestamp()
    base = lake.root / REPORTS / project
    for path in sorted(base.rglob("*")) if base.is_dir() else []:
        unlisted = path.is_file() and not is_temp(path) and lake.relpath(path) not in listed
        if unlisted and path.stat().st_mtime <= listed_at:
            out.append(Mismatch(lake.relpath(path), "not in the progress report's listing"))
    return out
