"""Atomic file writing: write a hidden temp file next to the target, then os.replace it into place.

The temp name starts with "." and ends with ".tmp", so folder scanners (list_epochs, list_design, the
sensor) never pick up a half-written file. It also names its writer (``.<name>.<host>.<pid>.<random>.tmp``):
a process killed mid-write (kill -9, a power cut) leaves its temp file behind, and ``reap_stale_temps``
removes the ones whose writer is gone, so no stray temp file stays forever.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import BinaryIO

# Read once at import: os.umask can only be read by setting it, which is not thread-safe later on.
_UMASK = os.umask(0o022)
os.umask(_UMASK)

_HOST = re.sub(r"[^A-Za-z0-9-]", "-", socket.gethostname())[:40] or "host"
_TEMP_RE = re.compile(r"^\.(?P<target>.+)\.(?P<host>[A-Za-z0-9-]+)\.(?P<pid>\d+)\.[^.]+\.tmp$")
# A temp file of another host cannot be checked for a live writer: it is stale once this old (no single
# lake write takes a day).
FOREIGN_TEMP_AGE_S = 24 * 3600.0


@contextlib.contextmanager
def atomic_output(path: Path) -> Iterator[BinaryIO]:
    """Yield a binary file object; on success it replaces ``path``, on error it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{_HOST}.{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            # mkstemp makes the file 0600; give it the permissions an ordinary open() would have.
            os.fchmod(f.fileno(), 0o666 & ~_UMASK)
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def is_temp(path: Path) -> bool:
    """A temp file of ``atomic_output`` (of any writer)."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


def is_stale_temp(path: Path, now: float | None = None) -> bool:
    """A temp file of ours whose writer is gone: on this host, a process that no longer runs; on another host
    (a shared file system), older than a day. Temp files of the old naming (no writer) count as the latter."""
    m = _TEMP_RE.match(path.name)
    if m and m["host"] == _HOST:
        return not _alive(int(m["pid"]))
    try:
        age = (now or time.time()) - path.stat().st_mtime
    except FileNotFoundError:
        return False
    return age > FOREIGN_TEMP_AGE_S


def temp_target(path: Path) -> str | None:
    """The name of the file a temp file of ``atomic_output`` was to replace (None: not one, or of the old
    naming, which does not say)."""
    m = _TEMP_RE.match(Path(path).name)
    return m["target"] if m else None


def reap_stale_temps(folder: Path, of: Callable[[str], bool] | None = None) -> list[Path]:
    """Remove the stale temp files (``.*.tmp``) under ``folder`` (only those whose target name passes ``of``,
    when given); return them."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    now = time.time()
    for path in folder.rglob(".*.tmp"):
        if of is not None and not of(temp_target(path) or ""):
            continue
        if path.is_file() and is_stale_temp(path, now):
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
                removed.append(path)
    return removed
