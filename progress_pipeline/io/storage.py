"""The lake's one filesystem layer: a local folder or an S3 prefix (``s3://BUCKET/PREFIX``), through fsspec
(its local file system, or s3fs), so the lake, the IO manager, the report folder, landing registration and the
upload sensor run the same code on both.

Paths are relative to the lake root ("rel", "/"-separated). What differs by backend stays in here:

* **Writes are atomic.** Local: a hidden temp file next to the target, fsynced, renamed into place
  (``_atomic``). S3: one PUT (a multipart upload above s3fs's block size, completed atomically): an object is
  visible whole or not at all.
* **Identity without reading.** ``Stat.token`` changes whenever the content may have: on S3 the ETag (an MD5
  of the bytes for one-part uploads), locally inode, size and mtime (a file replaced by rename gets a new inode).
* **Files that readers need on disk** (laspy, trimesh, IfcOpenShell, the report's renderers) are the lake's
  own files locally; from S3 they are downloaded once into a local cache (``$PROGRESS_PIPELINE_CACHE``, else
  the temp folder), keyed by ETag: a later run on the same machine downloads only what changed.
  ``local_folder`` does the same for a folder written by others (the report): pulled, written, pushed back.

Endpoint and credentials of S3 come from the standard AWS environment (AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID,
AWS_SECRET_ACCESS_KEY, AWS_REGION), read by botocore as on any AWS client. Why s3fs and not pyarrow.fs (which
this project also has): pyarrow's S3 listing gives no ETag, which the upload sensor and the cache key need
(docs/performance.md has the measurements of both).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ._atomic import atomic_output
from ._links import clone, link_or_clone

S3_SCHEME = "s3://"
CACHE_ENV = "PROGRESS_PIPELINE_CACHE"
_TOKEN_SUFFIX = ".lake-token"  # the cache's record of which remote version a cached file holds (hidden)
_CHUNK = 1 << 22


@dataclass(frozen=True)
class Stat:
    size: int
    mtime_ns: int
    token: str  # changes whenever the content may have (S3: ETag; local: inode, size, mtime)


def is_url(location: str | Path) -> bool:
    return str(location).startswith(S3_SCHEME)


def _is_temp(name: str) -> bool:
    return name.startswith(".") and name.endswith(".tmp")


class Storage:
    """Files under one root, local or on S3. ``local_root`` is where their bytes are on disk (the root itself,
    or the cache) so that a local path maps back to its rel for lineage either way."""

    def __init__(self, location: str | Path):
        location = str(location)
        self.is_local = not is_url(location)
        if self.is_local:
            import fsspec

            self.fs = fsspec.filesystem("file")
            self.root = str(Path(location).absolute())
            self.local_root = Path(self.root)
            self.url = self.root
        else:
            import s3fs

            bucket_prefix = location[len(S3_SCHEME) :].strip("/")
            if not bucket_prefix:
                raise InputError(location, "no bucket in the lake URL (expected s3://BUCKET/PREFIX)")
            # The standard AWS variables, handed over explicitly (None: botocore's own chain, profiles and
            # roles included) so that fsspec's cache of file-system instances keys on them: a process whose
            # environment names another endpoint or account gets another client, not the first one made.
            env = os.environ.get
            self.fs = s3fs.S3FileSystem(
                use_listings_cache=False,
                endpoint_url=env("AWS_ENDPOINT_URL") or None,
                key=env("AWS_ACCESS_KEY_ID") or None,
                secret=env("AWS_SECRET_ACCESS_KEY") or None,
                token=env("AWS_SESSION_TOKEN") or None,
                client_kwargs={"region_name": env("AWS_REGION") or env("AWS_DEFAULT_REGION") or None},
            )
            self.root = bucket_prefix
            self.url = S3_SCHEME + bucket_prefix
            endpoint = os.environ.get("AWS_ENDPOINT_URL", "aws")
            key = hashlib.sha256(f"{endpoint}|{bucket_prefix}".encode()).hexdigest()[:12]
            base = Path(os.environ.get(CACHE_ENV) or Path(tempfile.gettempdir()) / "progress_pipeline_cache")
            self.local_root = base / f"{bucket_prefix.replace('/', '_')}-{key}"

    def __repr__(self) -> str:
        return f"Storage({self.url!r})"

    # ------------------------------------------------------------------------------------------- names

    def path(self, rel: str) -> str:
        """The file system's own path of ``rel``."""
        return f"{self.root}/{rel}".rstrip("/") if rel else self.root

    def uri(self, rel: str) -> str:
        """What a person can open: the absolute local path, or s3://bucket/prefix/rel."""
        return f"{self.url}/{rel}" if rel else self.url

    def local_path(self, rel: str) -> Path:
        """Where ``rel``'s bytes are (or go) on disk; ``fetch`` makes sure they are there."""
        return self.local_root / rel

    def rel_of(self, path: Path) -> str | None:
        """The rel of a file under ``local_root`` (None if elsewhere)."""
        try:
            return Path(path).absolute().relative_to(self.local_root.absolute()).as_posix()
        except ValueError:
            return None

    # ----------------------------------------------------------------------------------------- reading

    def stat(self, rel: str) -> Stat | None:
        if self.is_local:
            try:
                st = os.stat(self.path(rel))
            except FileNotFoundError:
                return None
            if not os.path.isfile(self.path(rel)):
                return None
            return Stat(st.st_size, st.st_mtime_ns, f"{st.st_ino}:{st.st_size}:{st.st_mtime_ns}")
        try:
            info = self.fs.info(self.path(rel))
        except FileNotFoundError:
            return None
        return _s3_stat(info) if info.get("type") == "file" else None

    def list(self, rel_dir: str) -> dict[str, Stat]:
        """Files directly in ``rel_dir`` (name -> Stat); temp files of writers in progress left out."""
        out = {}
        for info in self._ls(rel_dir):
            name = info["name"].rstrip("/").rsplit("/", 1)[-1]
            if info.get("type") == "file" and not _is_temp(name):
                out[name] = self._stat_of(info)
        return dict(sorted(out.items()))

    def names(self, rel_dir: str) -> list[str]:
        """The names of ``list(rel_dir)``, sorted, without a stat of each file (a local folder: one scandir)."""
        if not self.is_local:
            return list(self.list(rel_dir))
        try:
            with os.scandir(self.path(rel_dir)) as entries:
                return sorted(e.name for e in entries if e.is_file() and not _is_temp(e.name))
        except (FileNotFoundError, NotADirectoryError):
            return []

    def list_dirs(self, rel_dir: str) -> list[str]:
        return sorted(
            info["name"].rstrip("/").rsplit("/", 1)[-1] for info in self._ls(rel_dir) if info.get("type") == "directory"
        )

    def walk(self, rel_dir: str) -> dict[str, Stat]:
        """Every file under ``rel_dir`` (path relative to it -> Stat), temp files left out."""
        base = self.path(rel_dir)
        try:
            found = self.fs.find(base, detail=True)
        except FileNotFoundError:
            return {}
        out = {}
        for name, info in found.items():
            sub = name[len(base) :].lstrip("/") if name.startswith(base) else name
            if info.get("type") == "file" and not _is_temp(sub.rsplit("/", 1)[-1]):
                out[sub] = self._stat_of(info)
        return dict(sorted(out.items()))

    def _ls(self, rel_dir: str) -> list[dict]:
        try:
            return self.fs.ls(self.path(rel_dir), detail=True)
        except (FileNotFoundError, NotADirectoryError):
            return []

    def _stat_of(self, info: dict) -> Stat:
        if self.is_local:
            st = os.stat(info["name"])
            return Stat(st.st_size, st.st_mtime_ns, f"{st.st_ino}:{st.st_size}:{st.st_mtime_ns}")
        return _s3_stat(info)

    def exists(self, rel: str) -> bool:
        return self.stat(rel) is not None

    def read_bytes(self, rel: str) -> bytes:
        if self.is_local:
            return Path(self.path(rel)).read_bytes()
        return self.fs.cat_file(self.path(rel))

    def open(self, rel: str):
        """``rel`` open for reading (seekable; on S3 read by range requests as it is read)."""
        if self.is_local:
            return open(self.path(rel), "rb")
        return self.fs.open(self.path(rel), "rb")

    def fetch(self, rel: str) -> Path:
        """A local file holding ``rel``'s bytes: the lake's own file, or the cache's copy of this version."""
        path = self.local_path(rel)
        if self.is_local:
            if not path.is_file():
                raise FileNotFoundError(str(path))
            return path
        stat = self.stat(rel)
        if stat is None:
            raise FileNotFoundError(self.uri(rel))
        marker = path.with_name(f".{path.name}{_TOKEN_SUFFIX}")
        with contextlib.suppress(OSError):
            if path.is_file() and marker.read_text() == stat.token and path.stat().st_size == stat.size:
                return path
        with atomic_output(path) as out, self.fs.open(self.path(rel), "rb", block_size=_CHUNK) as remote:
            while chunk := remote.read(_CHUNK):
                out.write(chunk)
        _write_marker(marker, stat.token)
        return path

    # ----------------------------------------------------------------------------------------- writing

    def write_bytes(self, rel: str, data: bytes | memoryview) -> None:
        """``rel`` holds ``data``, atomically (never a partial file or object)."""
        if self.is_local:
            with atomic_output(Path(self.path(rel))) as f:
                f.write(data)
            return
        self.fs.pipe_file(self.path(rel), bytes(data))

    def put_file(self, local: Path, rel: str, *, link: bool = False) -> str:
        """``local``'s bytes at ``rel``, atomically. Locally a hard link when ``link`` (files nobody modifies in
        place: the landing area) else a reflink or a copy; on S3 an upload. Returns how."""
        if self.is_local:
            dest = Path(self.path(rel))
            return link_or_clone(local, dest) if link else clone(local, dest)
        self.fs.put_file(str(local), self.path(rel))
        cached = self.local_path(rel)
        if Path(local).absolute() == cached.absolute():  # a file of the cache (the report): remember its version
            _write_marker(cached.with_name(f".{cached.name}{_TOKEN_SUFFIX}"), self.stat(rel).token)
        return "upload"

    def copy(self, rel: str, dest_rel: str, *, link: bool = False) -> str:
        """``dest_rel`` holds ``rel``'s bytes: locally a reflink or a copy (its own file: nothing done to one path
        can change the other), or a hard link when ``link`` (where the file system allows); on S3 a server-side
        copy (one request; the new object appears whole). Returns how."""
        if self.is_local:
            src, dest = Path(self.path(rel)), Path(self.path(dest_rel))
            return link_or_clone(src, dest) if link else clone(src, dest)
        self.fs.copy(self.path(rel), self.path(dest_rel))
        return "copy"

    def move(self, rel: str, dest_rel: str) -> None:
        """``rel`` renamed to ``dest_rel`` (locally one rename; on S3 a copy, then the old object deleted)."""
        if self.is_local:
            Path(self.path(dest_rel)).parent.mkdir(parents=True, exist_ok=True)
            os.replace(self.path(rel), self.path(dest_rel))
            return
        self.fs.copy(self.path(rel), self.path(dest_rel))
        self.fs.rm_file(self.path(rel))

    def delete(self, rel: str) -> None:
        if self.is_local:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.path(rel))
            return
        with contextlib.suppress(FileNotFoundError):
            self.fs.rm_file(self.path(rel))

    def same_content(self, local: Path, rel: str) -> bool:
        """Whether ``rel`` holds exactly ``local``'s bytes (reads each at most once)."""
        stat = self.stat(rel)
        if stat is None or stat.size != Path(local).stat().st_size:
            return False
        if self.is_local:
            import filecmp

            dest = self.path(rel)
            return os.path.samefile(local, dest) or filecmp.cmp(local, dest, shallow=False)
        etag = stat.token.strip('"')
        if "-" not in etag:  # one-part upload: the ETag is the bytes' MD5
            return _md5(Path(local)) == etag
        return sha256_file(self.fetch(rel)) == sha256_file(Path(local))

    @contextlib.contextmanager
    def local_folder(self, rel_dir: str, *, pull: bool = True) -> Iterator[Path]:
        """A local folder holding ``rel_dir``'s files, for code that reads and writes a folder (the report):
        locally the folder itself; on S3 a folder of the cache, its files pulled first (``pull``), and on
        success every file new or changed in it pushed back (each an atomic PUT)."""
        folder = self.local_path(rel_dir)
        folder.mkdir(parents=True, exist_ok=True)
        if self.is_local:
            yield folder
            return
        if pull:
            for sub in self.walk(rel_dir):
                self.fetch(f"{rel_dir}/{sub}")
        before = _snapshot(folder)
        yield folder
        for sub, key in _snapshot(folder).items():
            if before.get(sub) != key:
                self.put_file(folder / sub, f"{rel_dir}/{sub}")


def _s3_stat(info: dict) -> Stat:
    modified = info.get("LastModified")
    mtime_ns = int(modified.timestamp() * 1e9) if modified is not None else 0
    token = str(info.get("ETag") or "").strip('"') or f"{info['size']}:{mtime_ns}"
    return Stat(int(info["size"]), mtime_ns, token)


def _write_marker(marker: Path, token: str) -> None:
    with atomic_output(marker) as f:
        f.write(token.encode())


def _snapshot(folder: Path) -> dict[str, tuple[int, int, int]]:
    """Files under ``folder`` (not the cache's markers nor temp files) -> (size, mtime_ns, inode)."""
    out = {}
    for path in folder.rglob("*"):
        name = path.name
        if path.is_file() and not name.endswith(_TOKEN_SUFFIX) and not _is_temp(name):
            st = path.stat()
            out[path.relative_to(folder).as_posix()] = (st.st_size, st.st_mtime_ns, st.st_ino)
    return out


def _digest(path: Path, h) -> str:
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _md5(path: Path) -> str:
    return _digest(path, hashlib.md5(usedforsecurity=False))


def sha256_file(path: Path) -> str:
    return _digest(path, hashlib.sha256())
