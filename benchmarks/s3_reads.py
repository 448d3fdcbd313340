"""Reading scans from an S3 landing area, measured against a moto S3 server on 127.0.0.1: the lake's way (the
object downloaded once into the local cache keyed by its ETag, then read from disk; a second read is a cache
hit) against laspy reading the object in place through a seekable file of s3fs or of pyarrow.fs, and the
listing of the landing prefix (s3fs, which gives the ETag the sensor and the cache key need, against pyarrow.fs,
which does not).

    .venv/bin/python benchmarks/s3_reads.py SCAN_FILE [SCAN_FILE ...]

Loopback moto is no real S3 (no network latency, a Python server): what it shows is the number of requests
and bytes each strategy costs relative to the others, not absolute S3 speed. docs/performance.md keeps the table.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

import laspy
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from progress_pipeline_tests import servers  # noqa: E402


def timed(fn, repeat: int = 3) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def read_points(source) -> int:
    with laspy.open(source) as reader:
        pts = reader.read()
    return len(np.asarray(pts.x))


def main(argv=None) -> int:
    files = [Path(a) for a in (argv or sys.argv[1:])]
    if not files:
        print(__doc__)
        return 2
    work = Path(tempfile.mkdtemp(prefix="s3reads-"))
    with servers.s3_server(work) as s3:
        os.environ.update(s3.env)
        os.environ["PROGRESS_PIPELINE_CACHE"] = str(work / "cache")
        s3.create_bucket("bench")
        import pyarrow.fs as pafs
        import s3fs

        from progress_pipeline.io.storage import Storage

        storage = Storage("s3://bench/lake")
        for f in files:
            storage.put_file(f, f"landing/p/scans/{f.name}")
        fs = s3fs.S3FileSystem()
        pa_fs, _ = pafs.FileSystem.from_uri("s3://bench")
        print(
            "| file | MB | points | local disk s | cache: first (download + read) s | cache: hit s | laspy on s3fs file s | laspy on pyarrow file s |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for f in files:
            rel = f"landing/p/scans/{f.name}"
            key = f"bench/lake/{rel}"
            local_s, n = timed(lambda f=f: read_points(f))
            t0 = time.perf_counter()
            read_points(storage.fetch(rel))
            first = time.perf_counter() - t0
            hit, _ = timed(lambda rel=rel: read_points(storage.fetch(rel)))

            def on_s3fs(key=key):
                with fs.open(key, "rb") as remote:
                    return read_points(remote)

            def on_pyarrow(key=key):
                with pa_fs.open_input_file(key) as remote:
                    return read_points(remote)

            s3fs_s, _ = timed(on_s3fs)
            pa_s, _ = timed(on_pyarrow)
            mb = f.stat().st_size / 1e6
            print(
                f"| {f.name} | {mb:.1f} | {n:,} | {local_s:.2f} | {first:.2f} | {hit:.2f} | {s3fs_s:.2f} | {pa_s:.2f} |"
            )
        listing_s3fs, found = timed(lambda: fs.ls("bench/lake/landing/p/scans", detail=True, refresh=True))
        listing_pa, _ = timed(lambda: pa_fs.get_file_info(pafs.FileSelector("bench/lake/landing/p/scans")))
        etags = all("ETag" in info for info in found)
        print(
            f"\nlisting {len(found)} objects: s3fs {listing_s3fs * 1e3:.0f} ms (ETag given: {etags}); pyarrow.fs {listing_pa * 1e3:.0f} ms (no ETag)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
