"""What the lake's bookkeeping reads and writes per call, on a local folder: listings by name, hashes with
the hash cache written once per batch, and a report folder cloned again only where it changed."""

from __future__ import annotations

import hashlib
import os

from progress_pipeline.io._links import clone_tree
from progress_pipeline.io.lake import Lake
from progress_pipeline.io.storage import Storage


def test_names_are_the_listing_without_a_stat_of_each_file(tmp_path, monkeypatch):
    storage = Storage(tmp_path / "lake")
    for name in ("b.parquet", "a.parquet"):
        storage.write_bytes(f"lineage/{name}", b"row")
    (tmp_path / "lake" / "lineage" / ".c.parquet.1234.tmp").write_bytes(b"half")  # a writer in progress
    (tmp_path / "lake" / "lineage" / "sub").mkdir()
    assert storage.names("lineage") == list(storage.list("lineage")) == ["a.parquet", "b.parquet"]
    assert storage.names("nothing/here") == []
    stats = []
    real_stat = os.stat
    monkeypatch.setattr(os, "stat", lambda *a, **k: stats.append(a[0]) or real_stat(*a, **k))
    assert storage.names("lineage") == ["a.parquet", "b.parquet"] and stats == []


def test_a_batch_of_hashes_writes_the_hash_cache_once(tmp_path, monkeypatch):
    lake = Lake(tmp_path / "lake")
    files = []
    for k in range(4):
        files.append(tmp_path / f"f{k}.bin")
        files[-1].write_bytes(bytes([k]) * (1000 + k))
    saves = []
    real_save = Lake._save_hash_cache
    monkeypatch.setattr(Lake, "_save_hash_cache", lambda self: saves.append(1) or real_save(self))
    expected = [hashlib.sha256(f.read_bytes()).hexdigest() for f in files]
    assert lake.sha256_files(files) == expected and len(saves) == 1  # four files read, the cache written once
    assert lake.sha256_files(files) == expected and len(saves) == 1  # all remembered: nothing read or written
    files[2].write_bytes(b"changed")
    assert lake.sha256_files(files)[2] == hashlib.sha256(b"changed").hexdigest() and len(saves) == 2
    assert Lake(tmp_path / "lake").sha256(files[3]) == expected[3] and len(saves) == 2  # from the saved cache


def test_a_second_clone_of_a_tree_copies_only_the_files_that_changed(tmp_path):
    src, dest = tmp_path / "report", tmp_path / "export" / "report"
    (src / "2018-07-01").mkdir(parents=True)
    (src / "index.html").write_bytes(b"<html>index</html>")
    (src / "2018-07-01" / "cloud.laz").write_bytes(b"points" * 100)
    (src / ".render-cache.json").write_bytes(b"{}")  # hidden: not exported
    assert clone_tree(src, dest) == 2
    assert (dest / "index.html").read_bytes() == b"<html>index</html>" and not (dest / ".render-cache.json").exists()
    for rel in ("index.html", "2018-07-01/cloud.laz"):
        assert (dest / rel).stat().st_mtime_ns == (src / rel).stat().st_mtime_ns
    inodes = {rel: (dest / rel).stat().st_ino for rel in ("index.html", "2018-07-01/cloud.laz")}
    (src / "index.html").write_bytes(b"<html>new</html>")  # the report drawn again: a new index page
    assert clone_tree(src, dest) == 2
    assert (dest / "index.html").read_bytes() == b"<html>new</html>"
    assert (dest / "2018-07-01" / "cloud.laz").stat().st_ino == inodes["2018-07-01/cloud.laz"]  # left as it was
    (dest / "2018-07-01" / "cloud.laz").write_bytes(b"edited" * 100)  # same size, edited in the export
    clone_tree(src, dest)
    assert (dest / "2018-07-01" / "cloud.laz").read_bytes() == b"points" * 100  # its time differs: copied again
