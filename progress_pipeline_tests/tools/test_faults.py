"""Fault injection: crashes, kills, full disks, concurrent runs, tampering and odd input, each ending as
docs/reliability.md says (the right result, or one line + exit 2; no partial table, no stray temp file,
nothing earlier lost). Corrupt scans are built from the real fixtures in ../shared/fixtures/las; what could
take a process down runs in a subprocess, so a regression fails the test instead of killing pytest.

Most tests start from one run of a one-date tiny project (module fixture ``base``) and work on copies."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
import pyarrow
import pytest

from progress_pipeline.errors import InputError, LakeError, PipelineError
from progress_pipeline.io import _atomic as atomic_module
from progress_pipeline.io import _links as links_module
from progress_pipeline.io import lake as lake_module
from progress_pipeline.io import scans as scans_module
from progress_pipeline.io.lake import HASH_CACHE, Lake, StoredAsset, read_hash_cache
from progress_pipeline.io.project import load_project
from progress_pipeline.io.scans import read_epoch, read_scan, write_las
from progress_pipeline.io.verify import verify
from progress_pipeline.orchestration import assets as assets_module
from progress_pipeline.orchestration import io_manager as io_manager_module
from progress_pipeline.orchestration.assets import project_assets
from progress_pipeline.orchestration.io_manager import LakeIOManager
from progress_pipeline.orchestration.lineage_checks import project_checks
from progress_pipeline.orchestration.resources import PipelineSettings
from progress_pipeline.orchestration.runner import (
    QUIET,
    materialize_project,
    refresh_rollups,
    run_resources,
)
from progress_pipeline.tools.cli import main
from progress_pipeline_tests.builders import GEOREF, make_project, write_box_stl
from progress_pipeline_tests.conftest import FIXTURES, requires_fixtures

NAME = "tiny-bridge"
DATE = "2018-07-01"
PYTHON = sys.executable


def one_date_project(root: Path) -> Path:
    """The tiny bridge with one scan date, an element without schedule rows (named with '$...$', which
    matplotlib would read as mathtext) and a README.md among the scans."""
    make_project(root)
    for p in (root / "scans").glob("2018-07-15*"):
        p.unlink()
    write_box_stl(root / "design" / "Sidewalk_$x$.stl", (0.0, 0.0, 4.5), (20.0, 1.0, 4.7))
    (root / "scans" / "README.md").write_text("uploaded by the field crew\n")
    return root


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def temps(root: Path) -> list[Path]:
    return list(Path(root).rglob(".*.tmp"))


def flip_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(data)


def materialize_in_process(lake, selection, dates=(DATE,), assets=None, **kwargs):
    """The project's assets materialized in-process on a fresh instance that knows ``dates`` (as the daemon's run
    worker materializes them: the IO manager's set-up is the same)."""
    pa = project_assets(NAME)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions(pa.partitions_def.name, list(dates))
    kwargs.setdefault("resources", run_resources(lake))
    return dg.materialize(assets or pa.assets, selection=selection(pa), instance=instance, run_config=QUIET, **kwargs)


def corrupt_chunk_count(src: Path, dest: Path, count: int = 0x7FFFFFFF) -> Path:
    """A LAZ file with a valid header whose chunk table claims ``count`` chunks (one 4-byte count)."""
    data = bytearray(src.read_bytes())
    point_offset = struct.unpack_from("<I", data, 96)[0]
    (table_at,) = struct.unpack_from("<q", data, point_offset)
    struct.pack_into("<I", data, table_at + 4, count)
    dest.write_bytes(data)
    return dest


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """``run`` on the one-date project, once: (project folder, lake, stderr of the run)."""
    root = one_date_project(tmp_path_factory.mktemp("faults") / "tiny")
    lake = root.parent / "lake"
    result = subprocess.run(
        [PYTHON, "-m", "progress_pipeline.tools.cli", "run", str(root), "--lake", str(lake)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    return root, Lake(lake), result.stderr


@pytest.fixture
def copy(base, tmp_path):
    """Private copies of the base project folder and lake: (project folder, lake)."""
    root, lake, _ = base
    shutil.copytree(root, tmp_path / "tiny")
    shutil.copytree(lake.root, tmp_path / "lake")
    return tmp_path / "tiny", Lake(tmp_path / "lake")


def cli(*args) -> subprocess.CompletedProcess:
    return subprocess.run(
        [PYTHON, "-m", "progress_pipeline.tools.cli", *map(str, args)], capture_output=True, text=True, timeout=600
    )


# ------------------------------------------------------------------------------------ odd input, warned


def test_unscheduled_element_and_stray_readme_are_warned_and_the_run_succeeds(base):
    _root, lake, stderr = base
    warnings = [line for line in stderr.splitlines() if line.startswith("progress-pipeline: warning:")]
    assert any("no rows for Sidewalk_$x$" in w and "planned POC stays empty" in w for w in warnings)
    assert any(w.endswith("README.md: not a scan file (scans are .las|.laz|.txt|.xyz|.csv); ignored") for w in warnings)
    assert (lake.scans_dir(NAME) / "README.md").is_file()  # in landing too: as_built_cloud ran beside it
    poc = lake.read_asset(lake.asset_rel(NAME, "poc_table")).to_pandas()
    row = poc.set_index("element").loc["Sidewalk_$x$"]  # the '$...$' name went through the report's pictures
    assert pd.isna(row["planned_poc"])
    assert lake.read_asset(lake.asset_rel(NAME, "progress_report")).table.num_rows > 0
    assert verify(lake) == [] and not temps(lake.root)


def test_a_dangling_symlink_in_scans_is_one_line_naming_it(tiny_project, tmp_path, capsys):
    (tiny_project / "scans" / "2018-07-20.las").symlink_to(tmp_path / "nowhere.las")
    assert main(["run", str(tiny_project), "--lake", str(tmp_path / "lake")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "scans/2018-07-20.las: broken symbolic link" in line and "nowhere.las" in line
    assert not (tmp_path / "lake" / "landing").exists()  # refused before anything landed


def test_control_point_columns_swapped_are_named(tiny_project):
    path = tiny_project / "control_points.csv"
    header, *rows = path.read_text().splitlines()
    swapped = [",".join(row.split(",")[3:] + row.split(",")[:3]) for row in rows]  # scan values under design_*
    path.write_text("\n".join([header, *swapped]) + "\n")
    with pytest.raises(InputError, match="columns look swapped") as err:
        load_project(tiny_project)
    assert err.value.where.endswith("control_points.csv") and "\n" not in str(err.value)


def test_the_same_pass_uploaded_twice_is_refused(tiny_project):
    """A .las and a .laz (or a text file) of one pass: the doubled density would pass for better coverage."""
    scans = tiny_project / "scans"
    points = read_scan(scans / f"{DATE}_pass1.las", 1.0, GEOREF[:3, 3])
    write_las(scans / f"{DATE}_pass1_again.laz", points, GEOREF[:3, 3])
    project = load_project(tiny_project)
    epoch = next(e for e in project.epochs if e.key == DATE)
    with pytest.raises(InputError, match=f"holds the same points as {DATE}_pass1.las") as err:
        read_epoch(epoch, 1.0, project.scan_origin)
    assert err.value.where.endswith(f"{DATE}_pass1_again.laz") and "\n" not in str(err.value)
    (scans / f"{DATE}_pass1_again.laz").unlink()
    np.savetxt(scans / f"{DATE}_pass1.txt", points + GEOREF[:3, 3], fmt="%.4f")  # the same pass as text
    epoch = next(e for e in load_project(tiny_project).epochs if e.key == DATE)
    with pytest.raises(InputError, match="holds the same points as"):
        read_epoch(epoch, 1.0, project.scan_origin)
    other = next(e for e in project.epochs if e.key != DATE)
    assert len(read_epoch(other, 1.0, project.scan_origin)) > 0  # distinct passes are read as before


def test_a_partition_key_is_validated_before_any_path_is_built(copy):
    _root, lake = copy
    with pytest.raises(LakeError, match="not a scan date partition"):
        lake.asset_rel(NAME, "raw_poc", "../../x")
    result = materialize_in_process(  # a partition key a UI user can type
        lake, lambda pa: pa.date_keys, dates=["../../x"], partition_key="../../x", raise_on_error=False
    )
    assert not result.success
    (failure,) = [e for e in result.all_events if e.is_step_failure]
    assert "not a scan date partition" in failure.step_failure_data.user_failure_data.description
    assert not list(lake.root.parent.glob("x*")) and not list((lake.root / "assets").rglob("x.parquet"))


# ------------------------------------------------------------------------------------------ crashes


@requires_fixtures
def test_a_corrupt_laz_chunk_table_is_one_line_not_an_abort(tmp_path):
    """One changed 4-byte count made lazrs reserve 34 GB and abort the process (SIGABRT, exit 134)."""
    bad = []
    for name in ("autzen_trim.laz", "simple.copc.laz", "lone-star.laz"):
        for count in (0x7FFFFFFF, 0, 1000):
            bad.append(corrupt_chunk_count(FIXTURES / "las" / name, tmp_path / f"{count}_{name}", count))
    script = textwrap.dedent(
        """
        import sys, numpy as np
        from progress_pipeline.errors import InputError
        from progress_pipeline.io.scans import read_scan
        for path in sys.argv[1:]:
            try:
                read_scan(path, 1.0, np.zeros(3))
                print("read")
            except InputError as err:
                print(err)
        """
    )
    result = subprocess.run([PYTHON, "-c", script, *map(str, bad)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-2000:]
    lines = result.stdout.splitlines()
    assert len(lines) == len(bad)
    assert all(line.startswith(f"{p}: corrupt LAZ file: ") and "chunk" in line for line, p in zip(lines, bad))


@requires_fixtures
def test_what_one_scan_file_may_allocate_is_bounded(monkeypatch):
    real = os.sysconf
    pages = (1 << 20) // real("SC_PAGE_SIZE")  # a machine with 1 MiB of memory
    monkeypatch.setattr(scans_module.os, "sysconf", lambda k: pages if k == "SC_PHYS_PAGES" else real(k))
    assert len(read_scan(FIXTURES / "las" / "simple.las", 1.0, np.zeros(3))) == 1065  # 25 kB: fits
    with pytest.raises(InputError, match="scan too large: 110000 points need"):
        read_scan(FIXTURES / "las" / "autzen_trim.laz", 1.0, np.zeros(3))


@requires_fixtures
def test_a_failed_date_writes_no_roll_up_and_its_error_is_one_line_naming_the_users_file(tiny_project, tmp_path):
    """A corrupt LAZ whose name holds a newline, beside a good date, in a fresh lake: exit 2, one line naming
    the project folder's file (not the landing copy), and no poc_table of the good date alone."""
    name = "2018-07-20_bad\npass.laz"
    corrupt_chunk_count(FIXTURES / "las" / "autzen_trim.laz", tiny_project / "scans" / name)
    for p in (tiny_project / "scans").glob("2018-07-15*"):
        p.unlink()
    lake = Lake(tmp_path / "lake")
    result = cli("run", tiny_project, "--lake", lake.root)
    assert result.returncode == 2, result.stderr
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("progress-pipeline: ") and "2018-07-20_bad\\npass.laz: corrupt LAZ file" in line
    assert str(tiny_project / "scans") in line and "landing" not in line
    assert lake.has_asset(lake.asset_rel(NAME, "raw_poc", DATE))  # the good date ran
    for rollup in ("poc_table", "registration_table", "progress_report"):
        assert not lake.has_asset(lake.asset_rel(NAME, rollup))
    assert not temps(lake.root) and verify(lake) == []
    # the bad scan is in landing now: taking it out of the project folder is not enough, the line says how
    (tiny_project / "scans" / name).unlink()
    result = cli("run", tiny_project, "--lake", lake.root)
    (line,) = result.stderr.strip().splitlines()
    assert result.returncode == 2 and f"progress-pipeline withdraw {NAME} 2018-07-20_bad\\npass.laz" in line, line
    assert main(["withdraw", NAME, "2018-07-20", "--lake", str(lake.root)]) == 0  # kept under withdrawn/
    assert main(["run", str(tiny_project), "--lake", str(lake.root), "--no-report"]) == 0  # unblocked
    assert lake.read_asset(lake.asset_rel(NAME, "poc_table")).data["dates"] == [DATE]


def test_disk_full_during_the_landing_copy_is_one_line_and_nothing_lands(tiny_project, tmp_path, capsys, monkeypatch):
    real = shutil.copyfileobj
    copied = []

    def fills_up(fin, fout, length=0):
        if len(copied) == 3:  # the fourth file: half of it, then the disk is full
            fout.write(fin.read(100))
            raise OSError(errno.ENOSPC, "No space left on device")
        copied.append(fin.name)
        return real(fin, fout, length)

    def other_file_system(src, dest):
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    monkeypatch.setattr(links_module.os, "link", other_file_system)  # no hard link: the bytes are copied
    monkeypatch.setattr(links_module.shutil, "copyfileobj", fills_up)
    assert main(["run", str(tiny_project), "--lake", str(tmp_path / "lake")]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert "No space left on device; nothing was added" in line and len(copied) == 3
    landing = tmp_path / "lake" / "landing" / NAME
    assert not [p for p in landing.rglob("*") if p.is_file()]  # all or nothing: no file, no temp file


@pytest.mark.skipif(os.geteuid() != 0 or not shutil.which("mount"), reason="mounting a tmpfs needs root")
def test_a_really_full_disk_during_the_landing_copy(tiny_project, tmp_path, capsys):
    mount = tmp_path / "small"
    mount.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)]).returncode:
        pytest.skip("no tmpfs mount here")
    try:
        assert main(["run", str(tiny_project), "--lake", str(mount / "lake")]) == 2
        (line,) = capsys.readouterr().err.strip().splitlines()
        assert "No space left on device; nothing was added" in line
        assert not [p for p in (mount / "lake").rglob("*") if p.is_file() and "locks" not in p.parts]
    finally:
        subprocess.run(["umount", str(mount)])


KILLED_MID_WRITE = textwrap.dedent(
    """
    import os, signal, sys
    from progress_pipeline.io import lake
    from progress_pipeline.io._atomic import atomic_output

    def dies_half_way(self, rel, table, provenance, data=None):
        if "as_built_cloud/" in rel:  # kill -9 while the date's cloud is half written
            with atomic_output(self.abspath(rel)) as f:
                f.write(b"PAR1" + bytes(100_000))
                f.flush()
                os.kill(os.getpid(), signal.SIGKILL)
        return real(self, rel, table, provenance, data)

    real, lake.Lake.write_asset = lake.Lake.write_asset, dies_half_way
    from progress_pipeline.tools.cli import main
    sys.exit(main(sys.argv[1:]))
    """
)


def test_kill_9_mid_run_leaves_no_stray_temp_file_and_loses_nothing(copy):
    root, lake = copy
    before = sha256(lake.abspath(lake.asset_rel(NAME, "poc_table")))
    killed = subprocess.run(
        [PYTHON, "-c", KILLED_MID_WRITE, "run", str(root), "--lake", str(lake.root), "--recompute"],
        capture_output=True,
        timeout=600,
    )  # --recompute: the lake already holds this date, which run would otherwise keep without writing
    assert killed.returncode == -9
    assert temps(lake.root)  # the killed writer's temp file is there...
    assert sha256(lake.abspath(lake.asset_rel(NAME, "poc_table"))) == before  # ...and no partial roll-up
    assert main(["run", str(root), "--lake", str(lake.root)]) == 0  # the lock died with the process
    assert not temps(lake.root)  # ...and the next run removed it
    assert verify(lake) == []


def test_a_dagster_run_removes_the_temp_files_killed_writers_left_in_its_project(copy):
    _root, lake = copy
    dead = subprocess.Popen([PYTHON, "-c", ""])
    dead.wait()
    host = atomic_module._HOST
    stale = [  # writers that were killed: a date file, the project's lineage head, the hash cache
        lake.root / "assets" / NAME / "raw_poc" / f".{DATE}.parquet.{host}.{dead.pid}.abcdefgh.tmp",
        lake.lineage_dir / f"._{NAME}.head.{host}.{dead.pid}.abcdefgh.tmp",
        lake.root / ".cache" / f".sha256.json.{host}.{dead.pid}.abcdefgh.tmp",
    ]
    kept = [
        lake.root / "assets" / NAME / f".poc_table.parquet.{host}.{os.getpid()}.abcdefgh.tmp",  # a live writer's
        lake.lineage_dir / f"._other-bridge.head.{host}.{dead.pid}.abcdefgh.tmp",  # another project's (its runs')
    ]
    for path in stale + kept:
        path.write_bytes(b"half written")
    result = materialize_in_process(lake, lambda pa: [pa.key("registration_table")])
    assert result.success
    assert [p for p in stale if p.exists()] == [] and all(p.exists() for p in kept)


# ------------------------------------------------------------------------------------------ concurrency


@contextlib.contextmanager
def lock_held_by_another_process(lake: Lake):
    """The project's lock in ``lake`` held by another process until the block ends."""
    holder = subprocess.Popen(
        [
            PYTHON,
            "-c",
            "import sys, time\nfrom progress_pipeline.io.lake import Lake\nfrom progress_pipeline.io.locks import holding\n"
            f"with holding(Lake({str(lake.root)!r}).lock({NAME!r})):\n    print('held', flush=True)\n    time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        yield
    finally:
        holder.kill()
        holder.wait()


def test_a_second_run_of_a_project_on_the_same_lake_is_refused_with_one_line(copy, capsys):
    root, lake = copy
    with lock_held_by_another_process(lake):
        assert main(["run", str(root), "--lake", str(lake.root), "--method", "spr811"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        (line,) = [line for line in err if not line.startswith("progress-pipeline: warning:")]  # the folder's
        assert f"project {NAME} in lake" in line and "busy: held by process" in line


def test_an_in_process_materialization_holds_its_projects_lock_too(copy, monkeypatch):
    # dg.materialize names its assets only in its steps (no asset selection): it must still wait for the lock
    _root, lake = copy
    monkeypatch.setattr(io_manager_module, "RUN_LOCK_WAIT_S", 0.5)
    with lock_held_by_another_process(lake):
        result = materialize_in_process(lake, lambda pa: [pa.key("registration_table")], raise_on_error=False)
        assert not result.success
        (failure,) = [e for e in result.all_events if e.is_failure]
        assert "busy: held by process" in str(failure.event_specific_data)
    assert materialize_in_process(lake, lambda pa: [pa.key("registration_table")]).success  # the lock let go


def test_a_run_never_reads_another_runs_settings(copy):
    _root, lake = copy
    manager = LakeIOManager(root=str(lake.root))
    rel = lake.asset_rel(NAME, "registration_settings")
    stored = lake.read_asset(rel)
    writer = stored.provenance["run_id"]
    manager._same_inputs_in_run("some-other-run", stored)  # a run that only reads them: fine
    rewritten = StoredAsset(rel, "0" * 64, stored.table, {**stored.provenance, "run_id": "x"}, stored.data)
    with pytest.raises(PipelineError, match="rewritten by run x"):
        manager._same_inputs_in_run("some-other-run", rewritten)  # changed under a running run
    with pytest.raises(PipelineError, match=f"while run {writer[:8]} uses it"):
        manager._same_inputs_in_run(writer, rewritten)  # the run that wrote them reads another run's


def test_the_virtual_cloud_is_decoded_once_per_process_while_its_file_is_unchanged(copy):
    """Runs of one process (a date each) share the decoded virtual cloud and what is built from it; a file
    written again is decoded again, and one edited in place is refused, not served from memory."""
    _root, lake = copy
    rel = lake.asset_rel(NAME, "virtual_cloud")
    first = LakeIOManager(root=str(lake.root))._read(rel)[1]
    tree = first.cloud.derived("tree", lambda: object())
    again = LakeIOManager(root=str(lake.root))._read(rel)[1]  # another run's IO manager
    assert again is first and again.cloud.derived("tree", lambda: None) is tree
    path = lake.root / rel
    data = path.read_bytes()
    path.unlink()
    path.write_bytes(data)  # the same bytes, a new file
    rewritten = LakeIOManager(root=str(lake.root))._read(rel)[1]
    assert rewritten is not first and np.array_equal(rewritten.cloud.points, first.cloud.points)
    flip_byte(path)
    with pytest.raises(PipelineError):
        LakeIOManager(root=str(lake.root))._read(rel)


def test_a_date_run_reads_none_of_the_clouds_it_wrote_back_from_their_files(copy, monkeypatch):
    """The scan and its segments are kept as written (decoded from the table just encoded, the metadata as the
    file holds it), not read back from their files (a 6 M-point epoch: 0.2 s to read and unzip the scan). What
    the run measures is what the run that read them back measured."""
    _root, lake = copy
    before = lake.read_asset(lake.asset_rel(NAME, "raw_poc", DATE)).to_pandas()
    read, original = [], Lake.read_asset

    def recording(self, rel, *args, **kwargs):
        read.append(rel)
        return original(self, rel, *args, **kwargs)

    monkeypatch.setattr(Lake, "read_asset", recording)
    assert materialize_in_process(lake, lambda pa: pa.date_keys, partition_key=DATE).success
    assert not [r for r in read if "/as_built_cloud/" in r or "/segments/" in r], read
    after = original(lake, lake.asset_rel(NAME, "raw_poc", DATE)).to_pandas()
    pd.testing.assert_frame_equal(after, before)


# ------------------------------------------------------------------------------- tampering, verify


def test_verify_finds_a_one_byte_edit_in_any_lake_file(copy, capsys):
    _root, lake = copy
    assert main(["verify", "--lake", str(lake.root)]) == 0
    capsys.readouterr()
    # every file the lake holds but the locks (who writes now) and Dagster's own instance (.dagster/: its run
    # records, not lake data): assets, kept versions, lineage and its head, landing (the stray README.md
    # included), the report, the hash cache
    files = sorted(
        p
        for p in lake.root.rglob("*")
        if p.is_file() and p.relative_to(lake.root).parts[0] not in ("locks", ".dagster")
    )
    stray = lake.scans_dir(NAME) / "README.md"
    assert stray in files and len(files) > 50
    kinds = {lake.relpath(p).split("/")[0] for p in files}
    assert kinds == {"assets", "archive", "landing", "lineage", "reports", ".cache"}, kinds
    missed = []
    for path in files:
        saved = path.read_bytes()
        flip_byte(path)
        if not any(m.file == lake.relpath(path) for m in verify(Lake(lake.root), NAME)):
            missed.append(lake.relpath(path))
        path.write_bytes(saved)
    assert missed == [], f"{len(missed)} of {len(files)} one-byte edits not found: {missed}"
    # and through the command: one line naming the file, exit 2
    flip_byte(stray)
    assert main(["verify", NAME, "--lake", str(lake.root)]) == 2
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith(f"landing/{NAME}/scans/README.md: sha256 differs"), line
    stray.write_text("uploaded by the field crew\n")
    assert verify(lake) == []


def test_a_stray_file_nothing_recorded_yet_is_reported_as_unrecorded(copy):
    root, lake = copy
    notes = lake.scans_dir(NAME) / "site-photo.jpg"  # put straight into landing after the last run
    notes.write_bytes(b"\xff\xd8\xff\xe0 a photo")
    (mismatch,) = verify(lake)
    assert mismatch.file == lake.relpath(notes) and mismatch.problem.startswith("unrecorded:")
    assert main(["run", str(root), "--lake", str(lake.root), "--no-report"]) == 0  # a run records its bytes
    assert lake.relpath(notes) in lake.unread_files(NAME) and verify(lake) == []
    flip_byte(notes)
    (mismatch,) = verify(lake)
    assert mismatch.file == lake.relpath(notes) and "landing files are never modified" in mismatch.problem


def test_a_kept_version_is_its_own_file_so_an_edit_in_place_of_the_current_one_leaves_it(tmp_path):
    lake = Lake(tmp_path / "lake")
    rel = lake.asset_rel(NAME, "raw_poc", DATE)
    row = {"asset_key": f"{NAME}/raw_poc", "project": NAME, "asset": "raw_poc", "partition": DATE}
    table = pyarrow.table({"element": ["Deck", "Pier_1"], "poc": [100.0, 37.5]})
    written = lake.record_asset(rel, table, {"run_id": "r1"}, None, row, keep_version=True)
    kept = lake.abspath(lake.version_rel(NAME, "raw_poc", DATE, written.sha256))
    live = lake.abspath(rel)
    assert kept.is_file() and not os.path.samefile(kept, live)  # not a hard link
    inode = live.stat().st_ino
    with open(live, "r+b") as f:  # an edit in place: the same inode, as an editor or a script might
        f.seek(live.stat().st_size // 2)
        byte = f.read(1)
        f.seek(-1, os.SEEK_CUR)
        f.write(bytes([byte[0] ^ 0x01]))
    assert live.stat().st_ino == inode and sha256(kept) == written.sha256 == kept.stem  # the kept version intact
    assert [m.file for m in verify(lake, NAME)] == [rel]  # the edited current file is named, nothing else


def test_run_computes_an_edited_file_again_instead_of_keeping_it(copy):
    root, lake = copy
    rel = lake.asset_rel(NAME, "raw_poc", DATE)
    clean = lake.read_asset(rel).to_pandas()
    flip_byte(lake.abspath(rel))  # its footer included: the file is not what its lineage row records
    assert main(["run", str(root), "--lake", str(lake.root), "--no-report"]) == 0  # not kept as unchanged
    pd.testing.assert_frame_equal(lake.read_asset(rel).to_pandas(), clean)
    assert verify(lake) == []  # the kept version is its own file: the edit in place did not reach it


def test_verify_names_a_wrong_sha256_in_the_lakes_hash_cache(copy):
    _root, lake = copy
    path = lake.root / HASH_CACHE
    entries = read_hash_cache(path)
    key = next(k for k in entries if k.endswith("schedule.csv"))
    entries[key][4] = "0" * 64  # a cache that would have a changed schedule pass for unchanged
    path.write_text(json.dumps({"entries": entries, "check": lake_module._cache_check(entries)}))
    (mismatch,) = verify(lake)
    assert mismatch.file == HASH_CACHE and "schedule.csv" in mismatch.problem


def test_a_tampered_raw_poc_is_refused_by_the_roll_up_and_its_check_fails(copy):
    _root, lake = copy
    rel = lake.asset_rel(NAME, "raw_poc", DATE)
    before = sha256(lake.abspath(lake.asset_rel(NAME, "poc_table")))
    flip_byte(lake.abspath(rel))
    error = refresh_rollups(lake, NAME)
    assert error and rel in error and "differs from the one its lineage records" in error and "\n" not in error
    assert sha256(lake.abspath(lake.asset_rel(NAME, "poc_table"))) == before
    pa = project_assets(NAME)
    result = materialize_in_process(
        lake,
        lambda pa: dg.AssetSelection.checks_for_assets(pa.key("raw_poc"), pa.key("poc_table")),
        assets=[*pa.assets, *project_checks(pa)],
        raise_on_error=False,
    )
    verdicts = {e.asset_key.path[-1]: e.passed for e in result.get_asset_check_evaluations()}
    assert verdicts == {"raw_poc": False, "poc_table": True}  # the tampered one red in the UI


def test_a_roll_up_that_fails_after_computing_writes_no_table_and_no_lineage_row(copy, monkeypatch):
    """The roll-up's pictures are drawn before its table is handed to the lake: a failure there (matplotlib's
    mathtext on a '$...$' name was one) leaves the earlier poc_table and no lineage row of its own."""
    _root, lake = copy
    rel = lake.asset_rel(NAME, "poc_table")
    before, rows = sha256(lake.abspath(rel)), len(lake.lineage_files(NAME))

    def fails(*args, **kwargs):
        raise ValueError("Sidewalk_$x$: Unknown symbol: \\x")

    monkeypatch.setattr(assets_module, "_pictures", fails)
    result = materialize_in_process(lake, lambda pa: [pa.key("poc_table")], raise_on_error=False)
    assert not result.success
    assert sha256(lake.abspath(rel)) == before and len(lake.lineage_files(NAME)) == rows
    assert not temps(lake.root) and verify(lake) == []


# ------------------------------------------------------------------------------------------ history


def test_a_replaced_scan_keeps_the_earlier_results_and_the_roll_up_names_its_version(copy, capsys):
    root, lake = copy
    pass2 = f"{DATE}_pass2.laz"
    old_poc = lake.read_asset(lake.asset_rel(NAME, "raw_poc", DATE))
    assert main(["withdraw", NAME, pass2, "--lake", str(lake.root), "--reason", "wrong pass"]) == 0
    assert "withdrawn: landing/tiny-bridge/withdrawn/" in capsys.readouterr().out
    assert not lake.has_asset(lake.asset_rel(NAME, "raw_poc", DATE))  # retired: derived from a withdrawn scan
    assert lake.read_asset(lake.asset_rel(NAME, "poc_table")).data["dates"] == []
    assert lake.register_project(root, NAME) == []  # the withdrawn file is not registered again
    # the replacement: the same pass without its first 10 000 points
    points = read_scan(root / "scans" / pass2, 1.0, GEOREF[:3, 3])[10_000:]
    write_las(lake.scans_dir(NAME) / f"{DATE}_pass2b.laz", points, GEOREF[:3, 3])
    out = materialize_project(lake, NAME, dg.DagsterInstance.ephemeral())
    assert not out.failed and out.rollup_error is None

    history = lake.history(NAME, "raw_poc", DATE)
    (earlier,) = history[history["output_hash"] == old_poc.sha256].itertuples()
    kept = lake.read_asset(earlier.version_file)
    pd.testing.assert_frame_equal(kept.to_pandas(), old_poc.to_pandas())  # what POC, from which files and run
    assert f"landing/{NAME}/scans/{pass2}" in earlier.source_files and earlier.run_id == old_poc.provenance["run_id"]
    (withdrawal,) = lake.read_lineage(NAME, ["withdrawn"]).itertuples()
    assert withdrawal.source_files == [f"landing/{NAME}/scans/{pass2}"] and "wrong pass" in withdrawal.parameters
    current = lake.read_asset(lake.asset_rel(NAME, "raw_poc", DATE))
    poc_table = lake.read_asset(lake.asset_rel(NAME, "poc_table"))
    assert poc_table.data["versions"][DATE]["sha256"] == current.sha256 != old_poc.sha256
    assert verify(lake) == []


def test_after_a_design_change_the_roll_ups_leave_out_dates_of_the_old_design(copy):
    _root, lake = copy
    pa = project_assets(NAME)
    resources = {**run_resources(lake), "pipeline_settings": PipelineSettings(method="spr811")}
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions(pa.partitions_def.name, [DATE])
    for selection in (pa.design_keys, pa.rollup_keys):
        assert dg.materialize(
            pa.assets, selection=selection, instance=instance, resources=resources, run_config=QUIET
        ).success
    poc = lake.read_asset(lake.asset_rel(NAME, "poc_table"))
    assert poc.data["dates"] == [] and poc.data["dates_stale"] == [DATE] and poc.table.num_rows == 0
    registration = lake.read_asset(lake.asset_rel(NAME, "registration_table"))
    assert registration.data["dates_stale"] == [DATE]


def test_a_date_whose_scans_are_deleted_leaves_the_roll_ups(copy):
    _root, lake = copy
    old_poc = lake.read_asset(lake.asset_rel(NAME, "raw_poc", DATE))
    for p in lake.scans_dir(NAME).glob(f"{DATE}*"):
        p.unlink()
    assert refresh_rollups(lake, NAME) is None  # the owner exports too (landing holds no scan now)
    poc = lake.read_asset(lake.asset_rel(NAME, "poc_table"))
    assert poc.data["dates"] == [] and poc.table.num_rows == 0
    # the date's results left assets/ for the archive, in lineage: what POC it gave is still there
    assert not lake.asset_partitions(NAME, "raw_poc") and not lake.asset_partitions(NAME, "as_built_cloud")
    retired = lake.history(NAME, "raw_poc", DATE).iloc[-1]
    assert pd.isna(retired.output_hash) and "no longer in landing" in retired.parameters
    pd.testing.assert_frame_equal(lake.read_asset(retired.version_file).to_pandas(), old_poc.to_pandas())
    assert verify(lake) == [] and (lake.report_dir(NAME) / "report" / "index.html").is_file()  # kept, listed


def test_keep_going_measures_the_other_dates_and_names_the_refused_one(tiny_project, tmp_path):
    """``evaluate`` scores a bridge with a refused date (its cells count as unknown) instead of dropping the whole
    bridge: ``run_in_lake(keep_going=True)`` builds the roll-ups from the dates measured and lists the refused
    date with its one-line reason; ``run`` (the default) still fails on it."""
    from progress_pipeline.orchestration.runner import run_in_lake

    origin = np.array([2_345_000.0, 456_000.0, 0.0])
    for path in sorted((tiny_project / "scans").glob("2018-07-15_*")):  # a date of another site: 500 m away
        write_las(path, read_scan(path, 1.0, origin), origin + [500.0, 0.0, 0.0])
    with pytest.raises(PipelineError, match="2018-07-15.*none of its .* points lies within"):
        run_in_lake(tiny_project, tmp_path / "strict", report=False)
    result = run_in_lake(tiny_project, tmp_path / "lake", report=False, keep_going=True)
    assert set(result.poc["scan_date"]) == {"2018-07-01"} and len(result.poc) == 4  # the four elements
    assert list(result.refused) == ["2018-07-15"] and "none of its" in result.refused["2018-07-15"]
    assert set(result.registration["scan_date"]) == {"2018-07-01"}
