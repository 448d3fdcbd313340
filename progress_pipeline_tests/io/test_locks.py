"""The project lock in the lake (io/locks.py): exclusive against everyone else, shared among Dagster runs,
re-entrant within one thread (the CLI holds it while its in-process runs ask again), gone with its process."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

from progress_pipeline.errors import LakeBusy
from progress_pipeline.io.lake import Lake
from progress_pipeline.io.locks import holding


def in_thread(fn):
    out = {}

    def run():
        try:
            out["value"] = fn()
        except Exception as err:  # handed back to the test
            out["error"] = err

    t = threading.Thread(target=run)
    t.start()
    t.join()
    if "error" in out:
        raise out["error"]
    return out.get("value")


def take_and_leave(lock, **how):
    lock.acquire(**how)
    lock.release()


def test_an_exclusive_holder_refuses_others_and_is_reentrant_in_its_thread(tmp_path):
    lake = Lake(tmp_path)
    with holding(lake.lock("p")):
        with holding(lake.lock("p")), holding(lake.lock("p"), shared=True):  # the same thread: re-entrant
            pass
        with pytest.raises(LakeBusy, match="project p in lake .*: busy: held by process"):
            in_thread(lambda: take_and_leave(lake.lock("p"), shared=True))
        in_thread(lambda: take_and_leave(lake.lock("q")))  # another project: free
    in_thread(lambda: take_and_leave(lake.lock("p")))  # released: free again


def test_shared_holders_coexist_and_keep_out_an_exclusive_one(tmp_path):
    lake = Lake(tmp_path)
    with holding(lake.lock("p"), shared=True):
        in_thread(lambda: take_and_leave(lake.lock("p"), shared=True))
        with pytest.raises(LakeBusy):
            in_thread(lambda: take_and_leave(lake.lock("p"), wait_s=0.5))


def test_the_lock_goes_with_a_killed_process(tmp_path):
    code = (
        "import os, signal\nfrom progress_pipeline.io.lake import Lake\nfrom progress_pipeline.io.locks import holding\n"
        f"Lake({str(tmp_path)!r}).lock('p').acquire()\nos.kill(os.getpid(), signal.SIGKILL)"
    )
    assert subprocess.run([sys.executable, "-c", code]).returncode == -9
    with holding(Lake(tmp_path).lock("p")):
        pass
