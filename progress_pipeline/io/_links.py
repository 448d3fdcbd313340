"""Putting a file's bytes at a second path without copying them where the file system allows.

``clone`` tries a reflink (copy-on-write clone: btrfs, XFS, APFS-like file systems; the two paths then share
blocks until one is written, so neither can change the other), then falls back to an atomic copy.
``link_or_clone`` tries a hard link first (same file system: no bytes written at all; the two paths are one
file, so it is for files nobody modifies in place, such as the lake's landing area, whose every file's
sha256 is in the lineage and checked by ``verify``), then ``clone``.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import shutil
from pathlib import Path

from ._atomic import atomic_output

_FICLONE = 0x40049409  # Linux ioctl: clone src into dest (reflink)
_CHUNK = 1 << 22


def clone(src: Path, dest: Path) -> str:
    """Copy ``src`` to ``dest`` (replacing it atomically), by reflink when possible. Returns how: reflink | copy."""
    src, dest = Path(src), Path(dest)
    with open(src, "rb") as fin, atomic_output(dest) as fout:
        try:
            fcntl.ioctl(fout.fileno(), _FICLONE, fin.fileno())
            return "reflink"
        except OSError as err:
            if err.errno not in (errno.EOPNOTSUPP, errno.ENOTTY, errno.EXDEV, errno.EINVAL, errno.ENOSYS, errno.EBADF):
                raise
        shutil.copyfileobj(fin, fout, _CHUNK)
    return "copy"


def link_or_clone(src: Path, dest: Path) -> str:
    """``dest`` as a hard link to ``src`` when both are on one file system, else ``clone``. ``dest`` must not
    exist. Returns how: link | reflink | copy."""
    src, dest = Path(src), Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    with contextlib.suppress(OSError):
        os.link(src, dest)
        return "link"
    return clone(src, dest)


def clone_tree(src: Path, dest: Path) -> int:
    """Every file under ``src`` (hidden ones left out) cloned into the same place under ``dest``, with its
    modification time; one already there with the same size and modification time (cloned by an earlier call,
    untouched since) is left as it is, as ``rsync`` does. Returns the number of files."""
    src, dest = Path(src), Path(dest)
    n = 0
    for path in sorted(src.rglob("*")):
        rel = path.relative_to(src)
        if path.is_file() and not any(part.startswith(".") for part in rel.parts):
            n += 1
            st, target = path.stat(), dest / rel
            with contextlib.suppress(OSError):
                there = target.stat()
                if (there.st_size, there.st_mtime_ns) == (st.st_size, st.st_mtime_ns):
                    continue
            clone(path, target)
            os.utime(target, ns=(st.st_atime_ns, st.st_mtime_ns))
    return n
