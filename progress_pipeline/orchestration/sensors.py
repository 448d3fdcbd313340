"""The upload sensor (one per project, running by default) and the roll-up automation sensor.

Upload sensor, watching ``<lake>/landing/<project>/scans/``:

* **Complete upload** = a scan file whose size and mtime are unchanged across two consecutive ticks
  (ticks are >= 30 s apart). Hidden files and ``*.part`` / ``*.tmp`` are never looked at, so an uploader
  that writes ``name.las.part`` and renames it when done is seen only complete. A date is ready when every
  file of that date is complete (passes of one epoch are merged, so a date waits for all its passes).
* A ready date with a new or changed file (size/mtime differ from what was last processed, *and* the
  sha256 differs) adds the date partition if needed and requests that date's assets only, with run key
  ``<date>:<hash of its files>``; the roll-ups follow by their automation condition. The same file seen
  again does nothing; a touched file with the same content does nothing; a changed file re-runs its date;
  a pass added or removed later re-runs its date.
* Work per tick is capped (dates requested, files and bytes hashed); the rest waits for the next tick.
* **First tick** (no cursor: the sensor was just turned on, or the project is new to this instance): every
  scan already there is *historical*. Its dates are added as partitions, nothing is run. Process them with
  a deliberate backfill (UI, or ``progress-pipeline backfill``). This keeps a folder of 50 old scans from
  flooding the instance.
* The project's unpartitioned assets (design, schedule, ... virtual cloud) are needed by every date. When
  none has been materialized in this instance, the first ready date's run includes them and other dates
  wait until they exist. When project.toml, design/ or a CSV changes (size/mtime, stable over two ticks),
  the sensor requests the unpartitioned assets again (the dates are then shown stale; backfill to redo them).

Cursor (JSON): ``files`` name -> [size, mtime_ns, stable ticks, sha256 or null] as last seen; ``done`` name ->
[size, mtime_ns, sha256] as last processed (sha256 null for historical files); ``design`` the fingerprint
(size/mtime) of the project files.
"""

import contextlib
import hashlib
import json
from pathlib import Path

import dagster as dg
from dagster import SensorEvaluationContext

from ..errors import InputError
from ..io.lake import contract_files, sha256_file
from ..io.scans import SCAN_SUFFIXES, is_ignored, scan_date
from .assets import ProjectAssets
from .resources import LakeResource

CURSOR_VERSION = 1
MAX_DATES_PER_TICK = 4
MAX_FILES_HASHED_PER_TICK = 16
MAX_BYTES_HASHED_PER_TICK = 2 << 30  # sha256 runs at ~1 GB/s: well inside a tick's 60 s
TAG_PROJECT = "progress_pipeline/project"
TAG_TRIGGER = "progress_pipeline/trigger"


def _observe_scans(scans: Path) -> tuple[dict[str, tuple[int, int, str]], list[str]]:
    """name -> (size, mtime_ns, ISO date) of candidate scan files; names that cannot be scans."""
    found, odd = {}, []
    if not scans.is_dir():
        return found, odd
    for path in sorted(scans.iterdir()):
        if is_ignored(path) or not path.is_file():
            continue
        if path.suffix.lower() not in SCAN_SUFFIXES:
            odd.append(path.name)
            continue
        try:
            date = scan_date(path).isoformat()
            st = path.stat()
        except (InputError, OSError):
            odd.append(path.name)
            continue
        found[path.name] = (st.st_size, st.st_mtime_ns, date)
    return found, odd


def _design_fingerprint(landing: Path) -> str:
    """Size and mtime of the project's non-scan files (project.toml, design/, the CSVs)."""
    items = []
    for rel in contract_files(landing):
        if not rel.startswith("scans/"):
            st = (landing / rel).stat()
            items.append((rel, st.st_size, st.st_mtime_ns))
    return hashlib.sha256(json.dumps(items).encode()).hexdigest()[:16]


def _new_cursor() -> dict:
    return {
        "v": CURSOR_VERSION,
        "files": {},
        "done": {},
        "design": None,
        "design_done": None,
        "design_stable": 0,
        "design_requested": 0,
    }


def scan_upload_sensor(
    pa: ProjectAssets,
    *,
    minimum_interval_seconds: int = 30,
    max_dates_per_tick: int = MAX_DATES_PER_TICK,
    max_files_hashed_per_tick: int = MAX_FILES_HASHED_PER_TICK,
    max_bytes_hashed_per_tick: int = MAX_BYTES_HASHED_PER_TICK,
    default_status: dg.DefaultSensorStatus = dg.DefaultSensorStatus.RUNNING,
) -> dg.SensorDefinition:
    project = pa.project
    design_keys, date_keys = pa.design_keys, pa.date_keys
    parts = pa.partitions_def

    @dg.sensor(
        name=f"{pa.prefix}_scan_upload_sensor",
        target=dg.AssetSelection.assets(*design_keys, *date_keys),
        minimum_interval_seconds=minimum_interval_seconds,
        default_status=default_status,
        description=f"Watches landing/{project}/scans/: a date whose files are all complete (size and mtime stable over two ticks) and new or changed is added as a partition and its assets requested. Scans present on the first tick are registered only (backfill them).",
    )
    def upload_sensor(context: SensorEvaluationContext, lake: LakeResource):
        lk = lake.lake
        state = json.loads(context.cursor) if context.cursor else None
        if not state or state.get("v") != CURSOR_VERSION:
            state = None
        observed, odd = _observe_scans(lk.scans_dir(project))
        design_fp = _design_fingerprint(lk.landing_dir(project))
        known = set(context.instance.get_dynamic_partitions(parts.name))
        tags = {TAG_PROJECT: project, TAG_TRIGGER: "upload-sensor"}
        if odd:
            context.log.warning(
                f"landing/{project}/scans: not scan files (name YYYY-MM-DD[_anything].las|.laz|.txt|.xyz|.csv), ignored: {', '.join(odd[:10])}"
            )

        # ------------------------------------------------------------ first tick: register history, run nothing
        if state is None:
            state = _new_cursor()
            state["files"] = {n: [s, m, 0, None] for n, (s, m, _) in observed.items()}
            state["done"] = {n: [s, m, None] for n, (s, m, _) in observed.items()}
            state["design"] = state["design_done"] = design_fp
            dates = sorted({d for *_, d in observed.values()} - known)
            requests = [parts.build_add_request(dates)] if dates else []
            return dg.SensorResult(
                dynamic_partitions_requests=requests,
                cursor=json.dumps(state),
                skip_reason=f"first tick: {len(observed)} scan files already in landing/{project}/scans registered as history"
                f" ({len(dates)} new date partitions); nothing run, launch a backfill to process them",
            )

        # ------------------------------------------------------------------------ stability per file
        files: dict[str, list] = {}  # name -> [size, mtime_ns, stable ticks, sha256 of this size/mtime or None]
        for name, (size, mtime, _) in observed.items():
            prev = state["files"].get(name)
            if prev and prev[0] == size and prev[1] == mtime:
                files[name] = [size, mtime, prev[2] + 1, prev[3]]
            else:
                files[name] = [size, mtime, 0, None]
        state["files"] = files
        done: dict[str, list] = dict(state["done"])
        vanished_dates = set()  # a pass removed: its date re-runs with the passes left
        for name in [n for n in done if n not in observed]:
            with contextlib.suppress(InputError):
                vanished_dates.add(scan_date(Path(name)).isoformat())
            del done[name]

        by_date: dict[str, list[str]] = {}
        for name, (*_, date) in observed.items():
            by_date.setdefault(date, []).append(name)

        # ------------------------------------------------------ ready dates whose content changed (capped)
        hashed_files = hashed_bytes = 0
        ready: list[tuple[str, dict[str, str | None]]] = []  # (date, name -> sha256)
        waiting = over_budget = 0
        for date in sorted(by_date):
            names = sorted(by_date[date])
            if any(files[n][2] < 1 for n in names):
                waiting += 1
                continue  # a file of this date just appeared or is still growing
            touched = [n for n in names if n not in done or done[n][0] != files[n][0] or done[n][1] != files[n][1]]
            if not touched and date not in vanished_dates:
                continue
            need = [n for n in touched if files[n][3] is None]
            cost = sum(files[n][0] for n in need)
            if (
                need
                and hashed_files
                and (
                    hashed_files + len(need) > max_files_hashed_per_tick
                    or hashed_bytes + cost > max_bytes_hashed_per_tick
                )
            ):
                over_budget += 1
                continue
            for n in need:
                files[n][3] = sha256_file(lk.scans_dir(project) / n)
            hashed_files += len(need)
            hashed_bytes += cost
            if date not in vanished_dates and all(n in done and done[n][2] == files[n][3] for n in touched):
                for n in touched:  # same bytes (touched, copied again): remember the new size/mtime only
                    done[n] = files[n][:2] + [files[n][3]]
                continue
            ready.append((date, {n: (files[n][3] if n in touched else done[n][2]) for n in names}))

        # -------------------------------------------------------------------------------- run requests
        runs: list[dg.RunRequest] = []
        design_present = all(context.instance.get_latest_materialization_event(k) is not None for k in design_keys)
        if design_present:
            state["design_requested"] = 0
        # project.toml, design/ or a CSV changed (and stable for a tick): refresh the unpartitioned assets
        if design_fp != state["design"]:
            state["design"], state["design_stable"] = design_fp, 0
        else:
            state["design_stable"] += 1
        if state["design_stable"] >= 1 and design_fp != state["design_done"]:
            state["design_done"] = design_fp
            if design_present:
                runs.append(
                    dg.RunRequest(
                        run_key=f"design:{design_fp}",
                        asset_selection=design_keys,
                        tags={**tags, TAG_TRIGGER: "project-files-changed"},
                    )
                )
            else:
                state["design_requested"] = 0  # a fixed project folder: let the next date's run try again

        deferred = 0
        requested_dates = []
        newest = {d: max(observed[n][1] for n in names) for d, names in by_date.items()}  # mtime, ns
        for date, hashes in ready:
            if len(runs) >= max_dates_per_tick:
                deferred += 1
                continue
            if design_present:
                selection = date_keys
            elif not state["design_requested"] or newest[date] > state["design_requested"]:
                # The project's first run in this instance; or the project inputs are still missing and this
                # date was uploaded after they were last requested (their run failed: with coarse = "auto" a
                # new date is more evidence to find the design in). One such run per tick: a request stamps
                # the newest upload seen, so no other date of this tick is newer.
                selection = design_keys + date_keys
                state["design_requested"] = max(m for _, m, _ in observed.values())
            else:
                deferred += 1  # waits until the unpartitioned assets exist
                continue
            digest = hashlib.sha256(json.dumps(sorted(hashes.items())).encode()).hexdigest()[:16]
            runs.append(
                dg.RunRequest(run_key=f"{date}:{digest}", partition_key=date, asset_selection=selection, tags=tags)
            )
            requested_dates.append(date)
            for n, h in hashes.items():
                done[n] = files[n][:2] + [h]
        state["done"] = done  # dates deferred keep their old state: they are retried next tick
        add = sorted({d for d, _ in ready} - known)  # deferred dates show up as partitions already
        cursor = json.dumps(state)
        requests = [parts.build_add_request(add)] if add else []
        if runs:
            context.log.info(f"{project}: requesting {', '.join(r.partition_key or 'project inputs' for r in runs)}")
            return dg.SensorResult(run_requests=runs, dynamic_partitions_requests=requests, cursor=cursor)
        reasons = []
        if waiting:
            reasons.append(f"{waiting} date(s) with an upload still in progress")
        if deferred or over_budget:
            reasons.append(f"{deferred + over_budget} date(s) deferred to the next tick")
        return dg.SensorResult(
            dynamic_partitions_requests=requests,
            cursor=cursor,
            skip_reason="; ".join(reasons) or "no new or changed scan upload",
        )

    return upload_sensor
