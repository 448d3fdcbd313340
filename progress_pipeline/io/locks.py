"""Locks in the lake: the writers of one project take turns.

A whole-project writer (``progress-pipeline run``, ``backfill``, ``withdraw``) holds its project's lock
*exclusively*: a second one is refused with one line naming the holder. Dagster runs launched by the daemon
hold it *shared* (date and roll-up runs may run side by side), except a run that rewrites the project
inputs (the settings every date reads), which holds it exclusively: so no run ever reads another run's
settings half-way. Dagster runs wait for the lock (up to ``wait_s``); the command line does not.

The interface is two calls, ``acquire`` and ``release``, so an object-storage lake can implement it with a
conditional put (``If-None-Match: *`` on ``locks/<project>.lock`` with a lease time, deleted on release)
where this local one uses ``fcntl.flock`` on a file under ``<lake>/locks/``. A flock goes with the process:
a run killed with ``kill -9`` leaves no lock behind.

Within one thread the lock is re-entrant: the CLI holds it and materializes its runs in-process, whose IO
manager asks for it again.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import fcntl
import json
import os
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Protocol

from ..errors import LakeBusy

_HELD: dict[tuple[str, int], list] = {}  # (lock path, thread id) -> [depth, fd, shared]: re-entrancy
_HELD_GUARD = threading.Lock()


class ProjectLock(Protocol):
    def acquire(self, *, shared: bool = False, wait_s: float = 0.0) -> None: ...

    def release(self) -> None: ...


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class LocalLock:
    """``fcntl.flock`` on ``path`` (created on first use)."""

    def __init__(self, path: Path, what: str):
        self.path = Path(path)
        self.what = what  # named in the refusal ("project tiny-bridge in lake /data")

    def acquire(self, *, shared: bool = False, wait_s: float = 0.0) -> None:
        key = (str(self.path), threading.get_ident())
        with _HELD_GUARD:
            held = _HELD.get(key)
            if held is not None:
                if held[2] and not shared:
                    raise RuntimeError(f"{self.path}: an exclusive lock asked for under a shared one")
                held[0] += 1
                return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        deadline = time.monotonic() + wait_s
        while True:
            try:
                fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    holder = self._holder(fd)
                    os.close(fd)
                    raise LakeBusy(self.what, f"busy: {holder}; wait until it has finished") from None
                time.sleep(0.2)
        if not shared:  # who holds it, for the refusal of the next one
            info = {
                "pid": os.getpid(),
                "host": socket.gethostname(),
                "since": dt.datetime.now().isoformat(timespec="seconds"),
                "command": " ".join(os.path.basename(a) if i == 0 else a for i, a in enumerate(sys.argv))[:200],
            }
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps(info).encode(), 0)
        with _HELD_GUARD:
            _HELD[key] = [1, fd, shared]

    def release(self) -> None:
        key = (str(self.path), threading.get_ident())
        with _HELD_GUARD:
            held = _HELD[key]
            held[0] -= 1
            if held[0] > 0:
                return
            del _HELD[key]
        fcntl.flock(held[1], fcntl.LOCK_UN)
        os.close(held[1])

    def _holder(self, fd: int) -> str:
        try:
            info = json.loads(os.pread(fd, 4096, 0) or b"{}")
        except (OSError, ValueError):
            info = {}
        if info.get("host") == socket.gethostname() and info.get("pid") and _alive(int(info["pid"])):
            return f"held by process {info['pid']} ({info.get('command', '?')}) since {info.get('since', '?')}"
        return "held by another run (a Dagster run, or a run on another host)"


@contextlib.contextmanager
def holding(lock: ProjectLock, *, shared: bool = False, wait_s: float = 0.0):
    lock.acquire(shared=shared, wait_s=wait_s)
    try:
        yield lock
    finally:
        lock.release()
