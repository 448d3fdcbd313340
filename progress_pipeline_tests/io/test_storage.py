"""The lake's filesystem layer (io/storage.py) on a local folder and on a moto S3 server on 127.0.0.1: the same
answers from both (listing, stat tokens, reads, atomic writes), the cache of S3 objects keyed by ETag, the
report folder pulled and pushed, landing registration refusing changed bytes on both."""

from __future__ import annotations

import os
import time

import pytest

from progress_pipeline.errors import InputError
from progress_pipeline.io.lake import Lake
from progress_pipeline.io.storage import Storage
from progress_pipeline_tests import servers

pytestmark = pytest.mark.skipif(bool(servers.why_not_s3()), reason=servers.why_not_s3() or "")


@pytest.fixture(scope="module")
def s3(tmp_path_factory):
    with servers.s3_server(tmp_path_factory.mktemp("moto")) as server:
        server.create_bucket("lake")
        yield server


@pytest.fixture
def s3_env(s3, tmp_path, monkeypatch):
    for key, value in s3.env.items():
        monkeypatch.setenv(key, value)
    monkeypatch.setenv("PROGRESS_PIPELINE_CACHE", str(tmp_path / "cache"))
    return s3


@pytest.fixture(params=["local", "s3"])
def storage(request, tmp_path) -> Storage:
    if request.param == "local":
        return Storage(tmp_path / "lake")
    request.getfixturevalue("s3_env")
    return Storage(f"s3://lake/{request.node.name.replace('[', '_').replace(']', '')}")


def test_both_backends_list_stat_read_and_write_alike(storage):
    storage.write_bytes("assets/p/a.parquet", b"one")
    storage.write_bytes("assets/p/b/2018-07-01.parquet", b"two!")
    assert storage.read_bytes("assets/p/a.parquet") == b"one"
    assert list(storage.list("assets/p")) == ["a.parquet"]
    assert storage.list_dirs("assets/p") == ["b"]
    assert set(storage.walk("assets")) == {"p/a.parquet", "p/b/2018-07-01.parquet"}
    assert storage.stat("assets/p/b/2018-07-01.parquet").size == 4
    assert storage.stat("assets/p/missing.parquet") is None and storage.stat("assets/p/b") is None
    before = storage.stat("assets/p/a.parquet").token
    storage.write_bytes("assets/p/a.parquet", b"ONE")  # same size, new content: a new token
    assert storage.stat("assets/p/a.parquet").token != before
    assert storage.list("nothing/here") == {} and storage.list_dirs("nothing") == []


def test_local_writes_leave_no_temp_file_and_listings_skip_writers_temp_files(tmp_path):
    storage = Storage(tmp_path / "lake")
    storage.write_bytes("lineage/x.parquet", b"row")
    (tmp_path / "lake" / "lineage" / ".y.parquet.1234.tmp").write_bytes(b"half")  # a writer in progress
    assert list(storage.list("lineage")) == ["x.parquet"]
    assert sorted(p.name for p in (tmp_path / "lake" / "lineage").iterdir()) == [".y.parquet.1234.tmp", "x.parquet"]


def test_s3_fetch_downloads_once_per_etag_and_again_when_the_object_changes(s3_env, tmp_path):
    storage = Storage("s3://lake/fetch")
    storage.write_bytes("landing/p/scans/2018-07-01.las", b"first version")
    path = storage.fetch("landing/p/scans/2018-07-01.las")
    assert path.read_bytes() == b"first version" and path.is_relative_to(tmp_path / "cache")
    stamp = path.stat().st_mtime_ns
    time.sleep(0.01)
    assert storage.fetch("landing/p/scans/2018-07-01.las").stat().st_mtime_ns == stamp  # a cache hit
    storage.write_bytes("landing/p/scans/2018-07-01.las", b"second version")
    assert storage.fetch("landing/p/scans/2018-07-01.las").read_bytes() == b"second version"
    assert storage.rel_of(path) == "landing/p/scans/2018-07-01.las"


def test_s3_report_folder_pulls_then_pushes_only_what_changed(s3_env):
    lake = Lake("s3://lake/report")
    lake.storage.write_bytes("reports/p/report/index.html", b"<html>old</html>")
    lake.storage.write_bytes("reports/p/report/2018-07-01/cloud.laz", b"laz bytes")
    with lake.report_folder("p") as folder:
        assert (folder / "report" / "index.html").read_bytes() == b"<html>old</html>"  # pulled
        untouched = lake.storage.stat("reports/p/report/2018-07-01/cloud.laz").token
        (folder / "report" / "index.html").write_bytes(b"<html>new</html>")
        (folder / "report" / "2018-07-15").mkdir()
        (folder / "report" / "2018-07-15" / "plan.png").write_bytes(b"png")
    assert lake.storage.read_bytes("reports/p/report/index.html") == b"<html>new</html>"
    assert lake.storage.read_bytes("reports/p/report/2018-07-15/plan.png") == b"png"
    assert lake.storage.stat("reports/p/report/2018-07-01/cloud.laz").token == untouched
    with pytest.raises(RuntimeError), lake.report_folder("p") as folder:  # a failed step pushes nothing
        (folder / "report" / "index.html").write_bytes(b"<html>half</html>")
        raise RuntimeError("step failed")
    assert lake.storage.read_bytes("reports/p/report/index.html") == b"<html>new</html>"


@pytest.mark.parametrize("where", ["local", "s3"])
def test_landing_registration_skips_the_same_bytes_revises_inputs_and_refuses_changed_scans(where, tmp_path, request):
    if where == "s3":
        request.getfixturevalue("s3_env")
    lake = Lake(tmp_path / "lake" if where == "local" else "s3://lake/landing-test")
    project = tmp_path / "project"
    (project / "scans").mkdir(parents=True)
    (project / "project.toml").write_text('name = "p"\n')
    (project / "schedule.csv").write_text("task\n")
    (project / "scans" / "2018-07-01.las").write_bytes(os.urandom(3000))
    assert lake.register_project(project, "p") == ["project.toml", "schedule.csv", "scans/2018-07-01.las"]
    assert lake.register_project(project, "p") == []  # the same bytes: nothing to do
    assert lake.landing_projects() == ["p"]
    assert [e.key for e in lake.epochs("p")] == ["2018-07-01"]
    assert lake.epochs("p")[0].files[0].read_bytes() == (project / "scans" / "2018-07-01.las").read_bytes()
    changed = tmp_path / "project.toml.new"  # a new file in its place (the landing copy may be a hard link)
    changed.write_text('name = "p"\nunits = "ft"\n')
    changed.replace(project / "project.toml")
    (project / "schedule.csv").unlink()
    heard = []
    assert lake.register_project(project, "p", on_revised=lambda *a: heard.append(a)) == ["project.toml"]
    assert lake.storage.read_bytes("landing/p/project.toml") == changed_bytes(project)
    assert not lake.storage.exists("landing/p/schedule.csv")
    kept = {rel: at for rel, _, at in heard}
    assert sorted(kept) == ["project.toml", "schedule.csv"]
    assert lake.storage.read_bytes(kept["project.toml"]) == b'name = "p"\n'  # the earlier file, unmodified
    assert lake.storage.read_bytes(kept["schedule.csv"]) == b"task\n"
    assert sorted(lake.read_lineage("p", assets=["withdrawn"])["output_file"]) == sorted(kept.values())
    rewritten = tmp_path / "scan.new"  # a scan written anew (a LAS writer writes a new file)
    rewritten.write_bytes(os.urandom(3000))
    rewritten.replace(project / "scans" / "2018-07-01.las")
    with pytest.raises(InputError, match="differs from .*landing"):
        lake.register_project(project, "p")


def changed_bytes(project):
    return (project / "project.toml").read_bytes()


def test_same_content_on_a_multipart_object_compares_the_bytes(s3_env, tmp_path):
    """A multipart upload's ETag is no MD5 of the bytes: the comparison falls back to reading them."""
    storage = Storage("s3://lake/multipart")
    big = tmp_path / "big.laz"
    big.write_bytes(os.urandom(12 << 20))
    storage.fs.put_file(str(big), storage.path("landing/p/scans/big.laz"), chunksize=5 << 20)
    assert "-" in storage.stat("landing/p/scans/big.laz").token
    assert storage.same_content(big, "landing/p/scans/big.laz")
    other = tmp_path / "other.laz"
    data = big.read_bytes()
    other.write_bytes(data[:-1] + bytes([data[-1] ^ 0xFF]))  # the last byte changed (a zero put there may not)
    assert not storage.same_content(other, "landing/p/scans/big.laz")


def test_a_second_s3_server_in_the_same_process_is_reached_not_the_first(s3, tmp_path_factory, monkeypatch):
    """fsspec keeps one client per set of constructor arguments: the AWS_* environment must be among them, or a
    process that changes endpoint (tests, a tool pointing at another store) keeps talking to the first one."""
    for key, value in s3.env.items():
        monkeypatch.setenv(key, value)
    Storage("s3://lake/first").write_bytes("a.txt", b"first server")
    with servers.s3_server(tmp_path_factory.mktemp("moto2")) as other:
        other.create_bucket("lake")
        monkeypatch.setenv("AWS_ENDPOINT_URL", other.endpoint)
        second = Storage("s3://lake/first")
        assert second.stat("a.txt") is None  # the other server's bucket is empty
        second.write_bytes("a.txt", b"second server")
        assert second.read_bytes("a.txt") == b"second server"
    monkeypatch.setenv("AWS_ENDPOINT_URL", s3.endpoint)
    assert Storage("s3://lake/first").read_bytes("a.txt") == b"first server"


def test_verify_and_withdraw_refuse_an_s3_lake_with_one_line(s3_env):
    from progress_pipeline.errors import LakeError

    lake = Lake("s3://lake/refuse")
    for call in (lambda: lake.verify(), lambda: lake.withdraw("tiny-bridge", "2018-07-01")):
        with pytest.raises(LakeError, match="local lake only") as err:
            call()
        assert "\n" not in str(err.value)
