"""Which materializations ``run`` can keep: an asset file whose recorded provenance matches what a new
materialization would read — the same code version, the same lake files (by sha256), the same landing files —
is what that materialization would write again (the steps are deterministic), so a rerun of a project with one
new scan date computes that date and the roll-ups, not every date again.

Dagster tracks staleness in its instance; ``run`` reads the same facts from the lake (which other instances may
have written): the provenance every asset file carries in its Parquet footer.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

from ..io.lake import Lake
from ..io.project import load_project
from .assets import CODE_OF, DESIGN_ASSETS, INPUT_ASSETS, code_version


def _hashes(lake: Lake):
    """sha256 of a lake-relative path (a lake asset or a landing file), None when it is not there; each file
    hashed once per call."""
    seen: dict[str, str | None] = {}

    def of(rel: str) -> str | None:
        if rel not in seen:
            seen[rel] = lake.sha256_of(rel) if lake.storage.exists(rel) else None
        return seen[rel]

    return of


def _provenance(lake: Lake, rel: str, hash_of) -> dict | None:
    """The file's provenance, when its bytes are what its lineage row records; None otherwise (no file, or one
    edited since: never kept, so a run computes it again rather than read it)."""
    sha = hash_of(rel)
    return lake.read_provenance(rel) if sha is not None and sha == lake.recorded_hash(rel) else None


def _matches(lake: Lake, provenance: dict | None, asset: str, hash_of) -> bool:
    if not provenance or provenance.get("code_version") != code_version(CODE_OF[asset]):
        return False
    recorded = {**provenance.get("inputs", {}), **provenance.get("sources", {})}
    return all(hash_of(rel) == sha for rel, sha in recorded.items())


def inputs_current(lake: Lake, project: str, method: str | None, coarse: str | None) -> bool:
    """Whether the project inputs in the lake are what materializing them now would give: the same landing
    files (no file added, removed or changed), the same configuration (the run's overrides applied), and —
    with ``coarse = "auto"``, which searches every scan date — the same scans."""
    hash_of = _hashes(lake)
    try:
        landing = lake.fetch_landing(project)
        proj = load_project(
            landing, coarse=coarse or None, scans=lambda fetch: lake.landing_scans(project, fetch=fetch)
        )
    except Exception:  # an input error: let the materialization report it
        return False
    config = proj.config if not method else proj.config.model_copy(update={"method": method})
    files = {lake.relpath(p) for p in proj.files.values()}
    if config.registration.coarse == "auto":
        files |= {lake.relpath(f) for e in proj.epochs for f in e.files}
    for asset in INPUT_ASSETS:
        provenance = _provenance(lake, lake.asset_rel(project, asset), hash_of)
        if not _matches(lake, provenance, asset, hash_of) or set(provenance.get("sources", {})) != files:
            return False
    for asset in (a for a in DESIGN_ASSETS if a not in INPUT_ASSETS):  # the virtual cloud, built from them
        if not _matches(lake, _provenance(lake, lake.asset_rel(project, asset), hash_of), asset, hash_of):
            return False
    settings = lake.read_provenance(lake.asset_rel(project, "registration_settings"))
    return settings.get("parameters") == config.to_dict()


def current_dates(lake: Lake, project: str, dates: Iterable[str], assets: Iterable[str]) -> set[str]:
    """The dates whose every asset of ``assets`` is in the lake as materializing it now would give: the same
    code, the same upstream files, and exactly the date's scan files as they are now."""
    hash_of = _hashes(lake)
    scans = {e.key: {lake.relpath(f) for f in e.files} for e in lake.epochs(project, fetch=False)}
    current = set()
    for date in dates:
        ok = date in scans
        for asset in assets:
            if not ok:
                break
            provenance = _provenance(lake, lake.asset_rel(project, asset, date), hash_of)
            ok = _matches(lake, provenance, asset, hash_of)
            if ok:
                recorded = {s for s in provenance.get("sources", {}) if "/scans/" in s}
                ok = recorded == scans[date]
        if ok:
            current.add(date)
    return current


def _dated_inputs(provenance: dict, project: str) -> set[str]:
    """The scan dates of the per-date asset files a roll-up read (``assets/<project>/<asset>/<date>.parquet``)."""
    prefix = f"assets/{project}/"
    return {
        rel[len(prefix) :].split("/", 1)[1].removesuffix(".parquet")
        for rel in provenance.get("inputs", {})
        if rel.startswith(prefix) and rel[len(prefix) :].count("/") == 1
    }


def rollups_current(lake: Lake, project: str, dates: Iterable[str], assets: Mapping[str, bool]) -> bool:
    """Whether every roll-up of ``assets`` (name -> whether it reads every date's files) is in the lake as
    materializing it now would give: the same code, the same input files by sha256 — for a roll-up of the dates,
    read for exactly ``dates`` (a date added or withdrawn since changes the set) — and every file its listing
    names (the report's pages and clouds, the owners' files) still there with the bytes it recorded."""
    hash_of = _hashes(lake)
    wanted = set(dates)
    for asset, reads_dates in assets.items():
        rel = lake.asset_rel(project, asset)
        provenance = _provenance(lake, rel, hash_of)
        if not _matches(lake, provenance, asset, hash_of):
            return False
        if reads_dates and _dated_inputs(provenance, project) != wanted:
            return False
        listing = lake.read_asset(rel, hash_of(rel)).table
        if {"file", "sha256"} <= set(listing.column_names):
            for file, sha in zip(listing["file"].to_pylist(), listing["sha256"].to_pylist(), strict=True):
                if file is not None and hash_of(file) != sha:
                    return False
    return True
