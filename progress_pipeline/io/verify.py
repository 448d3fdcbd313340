"""Verification of a lake against its lineage: every file's bytes re-hashed and compared with what was recorded.

What is checked, per project:

* the lineage chain: ``lineage/_<project>.head`` names the newest lineage file and its sha256, and every
  lineage file names its predecessor's (``Lake.append_lineage``), so an edited, removed or added lineage
  file breaks the chain where it sits;
* asset files: each file under ``assets/<project>/`` is the version its newest lineage row records (a file
  no row names, or one a row retired, is a mismatch too);
* versions: each ``archive/`` file holds the bytes its name (their sha256) says;
* landing files: each scan and project file a lineage row read still has the bytes it had then (withdrawn
  ones in ``withdrawn/`` too), and so does each file of ``scans/`` that is no scan (a stray README.md: its
  first bytes recorded by ``Lake.record_unread``; one not recorded yet is reported as unrecorded); a scan
  nothing has read yet (its date not run) has nothing to be checked against;
* reports: each file of ``reports/<project>/`` has the sha256 its newest listing records (``progress_report``,
  ``owner_exports``), and every file there older than the newest listing is listed;
* the hash cache (``.cache/sha256.json``): each entry still in force (the file's size, mtime, inode and ctime
  unchanged) holds the file's sha256.

Lock files (``locks/``) hold no data (who writes now) and are not checked.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import pyarrow.parquet as pq

from ..errors import InputError, one_line
from ._atomic import is_temp
from .lake import (
    ARCHIVE,
    ASSETS,
    HASH_CACHE,
    LANDING,
    LINEAGE_SCHEMA,
    PREVIOUS_KEY,
    REPORTS,
    UI_PICTURES,
    WITHDRAWN_ASSET,
    Lake,
    head_record,
    read_hash_cache,
    sha256_file,
)

LISTING_ASSETS = ("progress_report", "owner_exports", "labelled_cloud")  # their tables list report files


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
    return out + verify_hash_cache(lake, project)


def verify_hash_cache(lake: Lake, project: str | None = None) -> list[Mismatch]:
    """The entries of the lake's hash cache (``Lake.sha256``) still in force hold their files' sha256: a wrong
    one would have a changed file pass for unchanged. An entry no longer in force (its file changed or gone)
    is never used, whatever it says."""
    path = lake.root / HASH_CACHE
    rel = lake.relpath(path)
    if not path.is_file():
        return []
    entries = read_hash_cache(path)
    if entries is None:
        return [Mismatch(rel, "edited or unreadable (its checksum does not match): the lake ignores it; delete it")]
    out = []
    for key, entry in sorted(entries.items()):
        file = Path(key)
        try:
            st = file.stat()
            in_force = list(entry[:4]) == [st.st_size, st.st_mtime_ns, st.st_ino, st.st_ctime_ns]
        except (OSError, TypeError, ValueError):
            continue
        if project is not None and lake.relpath(file).split("/")[1:2] != [project]:
            continue
        if in_force and sha256_file(file) != entry[4]:
            out.append(Mismatch(rel, f"its sha256 for {lake.relpath(file)} is not the file's: edited"))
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
        out += _unrecorded_strays(lake, project)
    if assets is None or set(assets) & set(LISTING_ASSETS):
        out += _verify_reports(lake, project, latest, sha)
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


def _unrecorded_strays(lake: Lake, project: str) -> list[Mismatch]:
    """Files of landing/<project>/scans/ that are no scans and whose bytes no lineage row records (put there
    after the last run or sensor tick, which record them: ``Lake.record_unread``): nothing vouches for them."""
    try:
        listing = lake.scan_listing(project)
    except InputError:
        return []
    recorded = lake.unread_files(project)
    return [
        Mismatch(
            rel,
            "unrecorded: not a scan file, and no lineage row records its bytes yet (the next run or upload-sensor"
            " tick records them)",
        )
        for rel in sorted(lake.relpath(path) for path, _ in listing.ignored)
        if rel not in recorded
    ]


def _verify_reports(lake: Lake, project: str, latest: dict, sha: _Hashes) -> list[Mismatch]:
    """Files of reports/<project>/ against the newest listing naming each: ``progress_report`` and
    ``owner_exports`` list files with their sha256, a date's ``labelled_cloud`` its files without (then the
    file waits for the report to list it). A file no listing names is a mismatch when it is older than the
    newest listing (a listing should have named it)."""
    newest: dict[str, tuple[float, str | None]] = {}  # report file -> (when listed, sha256 or None)
    by_suffix: list[tuple[str, float]] = []  # labelled clouds: paths relative to the report's own folder
    listed_until = 0.0
    # poc_table redraws the UI's pictures whenever it runs, a report listing names them only when the report is
    # rendered too (not after a --no-report run): drawn after the newest listing naming them, they wait for it
    pictures_drawn = max(
        (r["materialized_at"].timestamp() for r in latest.values() if r["asset"] == "poc_table" and r["output_hash"]),
        default=-1.0,
    )
    for rel, row in latest.items():
        if row["asset"] not in LISTING_ASSETS or row["output_hash"] is None or sha(rel) != row["output_hash"]:
            continue  # none, retired, or the listing itself is off (reported above)
        when = row["materialized_at"].timestamp()
        listed_until = max(listed_until, when)
        for item in pq.read_table(lake.abspath(rel)).to_pylist():
            if "sha256" in item:
                if newest.get(item["file"], (-1.0,))[0] < when:
                    newest[item["file"]] = (when, item["sha256"])
            else:
                by_suffix.append(("/" + item["file"], when))
    out = []
    base = lake.root / REPORTS / project
    for path in sorted(base.rglob("*")) if base.is_dir() else []:
        rel = lake.relpath(path)
        if not path.is_file() or is_temp(path):
            continue
        when, expected = newest.get(rel, (-1.0, None))
        for suffix, cloud_when in by_suffix:
            if rel.endswith(suffix) and cloud_when > when:
                when, expected = cloud_when, None  # rewritten by a newer labelled cloud: not listed yet
        if rel.startswith(f"{REPORTS}/{project}/{UI_PICTURES}/") and pictures_drawn > when:
            when, expected = pictures_drawn, None  # redrawn by a newer poc_table: not listed yet
        if when < 0:
            if path.stat().st_mtime <= listed_until:
                out.append(Mismatch(rel, "no report listing names this file"))
        elif expected is not None and sha(rel) != expected:
            out.append(Mismatch(rel, "sha256 differs from the one its report listing records: edited"))
    for rel, (_when, expected) in sorted(newest.items()):
        if expected is not None and sha(rel) is None:
            out.append(Mismatch(rel, "missing; a report listing names it"))
    return out
