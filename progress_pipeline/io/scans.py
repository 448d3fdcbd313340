"""Scan files: listing epochs in scans/, reading LAS/LAZ/ASCII point clouds, writing LAS/LAZ.

Coordinates come back as float64 metres relative to a caller-chosen origin. Georeferenced scans
(state plane, 10^6-10^7 ft) lose centimetres in float32, so nothing here ever goes through float32:
LAS integers are scaled and shifted to the local origin in float64 in one step.
"""

from __future__ import annotations

import datetime as dt
import itertools
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

import laspy
import numpy as np
import pandas as pd

from ..errors import InputError
from ..model import ScanEpoch
from ._atomic import atomic_output

SCAN_SUFFIXES = (".las", ".laz", ".txt", ".xyz", ".csv")
LAS_SUFFIXES = (".las", ".laz")
IGNORED_SUFFIXES = (".part", ".tmp")  # uploads in progress, our own atomic temp files

# COPC files are named <name>.copc.laz by convention, so allow that right after the date too.
_NAME_RE = re.compile(r"^(\d{4})-(\d{2})-(\d{2})(?:_.*|\.copc)?\.(?:las|laz|txt|xyz|csv)$", re.IGNORECASE | re.DOTALL)
_BAD_NAME = "cannot tell the scan date from the file name; expected YYYY-MM-DD[_anything].las|.laz|.txt|.xyz|.csv"

# Points decoded per laspy call: large enough for lazrs to decode many LAZ chunks (50k points each) in
# parallel, small enough that the raw record buffer stays well below the float64 output array.
CHUNK_POINTS = 1_000_000


def _laz_backend() -> laspy.LazBackend | None:
    available = laspy.LazBackend.detect_available()
    for backend in (laspy.LazBackend.LazrsParallel, laspy.LazBackend.Lazrs):
        if backend in available:
            return backend
    return available[0] if available else None


_LAZ_BACKEND = _laz_backend()


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text or type(err).__name__


# ---------------------------------------------------------------------------------------------- listing


def is_ignored(path: Path) -> bool:
    """Hidden files and unfinished uploads / temp files are never scans (nor errors)."""
    name = path.name
    return name.startswith(".") or name.lower().endswith(IGNORED_SUFFIXES)


def scan_date(path: Path) -> dt.date:
    """The scan date encoded in the file name ``YYYY-MM-DD[_anything].ext``."""
    path = Path(path)
    m = _NAME_RE.match(path.name)
    if not m:
        raise InputError(path, _BAD_NAME)
    try:
        return dt.date(int(m[1]), int(m[2]), int(m[3]))
    except ValueError:  # 2018-13-40
        raise InputError(path, _BAD_NAME) from None


@dataclass(frozen=True)
class ScanListing:
    """What a scans/ folder holds: the epochs; names that are not scans (``ignored``: never read, warned
    about); and ``problems``: entries that look like scans but cannot be taken as one (a broken symbolic
    link, a folder, a scan suffix without a date)."""

    epochs: tuple[ScanEpoch, ...]
    ignored: tuple[tuple[Path, str], ...] = ()
    problems: tuple[InputError, ...] = ()

    def warnings(self) -> list[str]:
        return [str(InputError(path, f"{why}; ignored")) for path, why in self.ignored]

    def checked(self, scans_dir: Path) -> tuple[ScanEpoch, ...]:
        """The epochs, or the first problem (or 'no scan files') as an error: a project folder's strict view."""
        if self.problems:
            raise self.problems[0]
        if not self.epochs:
            raise InputError(scans_dir, f"no scan files ({'|'.join(SCAN_SUFFIXES)})")
        return self.epochs

    def problems_of(self, date: str) -> list[InputError]:
        """The problems of entries named for ``date`` (ISO)."""
        return [p for p in self.problems if Path(p.where or "").name.startswith(date)]


def scan_listing(scans_dir: Path) -> ScanListing:
    """Scan files of ``scans_dir`` grouped by date (passes of one epoch), sorted by date then name, with what
    else the folder holds. The upload sensor and the assets read landing folders through this, alike."""
    scans_dir = Path(scans_dir)
    if not scans_dir.is_dir():
        raise InputError(scans_dir, "no scan files: folder not found")
    return group_epochs((path, _entry_problem(path)) for path in sorted(scans_dir.iterdir()))


def _entry_problem(path: Path) -> str | None:
    """Why a folder entry cannot be a scan whatever its name (a broken link, a folder), or None."""
    if path.is_symlink() and not path.exists():
        return f"broken symbolic link: its target {os.readlink(path)} does not exist"
    if path.is_dir():
        return "unexpected folder; scan files must sit directly in scans/"
    return None


def group_epochs(entries) -> ScanListing:
    """``(path, problem or None)`` entries of a scans/ folder (a local one, or a listing of object storage,
    where a "folder" is a common prefix) grouped by date, with the rules of ``scan_listing``."""
    by_date: dict[dt.date, list[Path]] = {}
    ignored: list[tuple[Path, str]] = []
    problems: list[InputError] = []
    for path, problem in entries:
        path = Path(path)
        if is_ignored(path):
            continue
        if problem:
            problems.append(InputError(path, problem))
            continue
        if path.suffix.lower() not in SCAN_SUFFIXES:
            ignored.append((path, f"not a scan file (scans are {'|'.join(SCAN_SUFFIXES)})"))
            continue
        try:
            by_date.setdefault(scan_date(path), []).append(path)
        except InputError as err:
            problems.append(err)
    epochs = tuple(
        ScanEpoch(date, tuple(sorted(files, key=lambda p: p.name))) for date, files in sorted(by_date.items())
    )
    return ScanListing(epochs, tuple(ignored), tuple(problems))


def list_epochs(scans_dir: Path) -> tuple[ScanEpoch, ...]:
    """Scan files of ``scans_dir`` grouped by date (passes of one epoch), sorted by date then name. Names
    that are not scans (README.md) are left out (``scan_listing`` says which); an entry that looks like a
    scan but cannot be one (a broken link, a folder, no date) is an error, as is a folder without scans."""
    return scan_listing(scans_dir).checked(scans_dir)


# ---------------------------------------------------------------------------------------------- reading


def _is_las(path: Path) -> bool:
    return path.suffix.lower() in LAS_SUFFIXES


def _check_las_header(path: Path) -> None:
    """Sanity-check the fixed LAS header before laspy sees it.

    laspy trusts the VLR count and offsets: a corrupt header claiming 10^8 VLRs keeps it busy for
    minutes. Every VLR header is 54 bytes, so the count is bounded by the space before the points.
    """
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(375)  # the LAS 1.4 header; 1.0-1.3 headers are prefixes of it (227+ bytes)
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except OSError as err:
        raise InputError(path, f"cannot read: {_one_line(err)}") from None
    if len(head) == 0:
        raise InputError(path, "not a LAS/LAZ file: the file is empty")
    if head[:4] != b"LASF":
        raise InputError(path, "not a LAS/LAZ file: no LASF signature")
    if len(head) < 227:
        raise InputError(path, f"not a LAS/LAZ file: header truncated ({len(head)} bytes)")
    major, minor = head[24], head[25]
    header_size, point_offset, n_vlrs = struct.unpack_from("<HII", head, 94)
    if (major, minor) not in {(1, 0), (1, 1), (1, 2), (1, 3), (1, 4)}:
        raise InputError(path, f"not a LAS/LAZ file: unsupported LAS version {major}.{minor}")
    if not 227 <= header_size <= point_offset <= size or header_size + 54 * n_vlrs > point_offset:
        raise InputError(
            path,
            f"corrupt LAS header: header size {header_size}, {n_vlrs} VLRs, point data at byte {point_offset}"
            f" of {size}",
        )
    if minor >= 4:
        if header_size < 375:
            raise InputError(path, f"corrupt LAS 1.4 header: header size {header_size} < 375")
        evlr_start, n_evlrs = struct.unpack_from("<QI", head, 235)
        if n_evlrs and evlr_start + 60 * n_evlrs > size:  # every EVLR header is 60 bytes
            raise InputError(path, f"corrupt LAS header: {n_evlrs} EVLRs from byte {evlr_start} of {size}")
    if head[104] & 0xC0:  # the point format's compression bits: LAZ
        legacy_count = struct.unpack_from("<I", head, 107)[0]
        count = struct.unpack_from("<Q", head, 247)[0] if minor >= 4 and len(head) >= 255 else 0
        _check_laz_chunk_table(path, size, header_size, point_offset, n_vlrs, count or legacy_count)


_LASZIP_VLR = (b"laszip encoded", 22204)
_VARIABLE_CHUNKS = 0xFFFFFFFF  # laszip's chunk size for chunks of varying point counts (COPC)
_MIN_CHUNK_BYTES = 20  # a chunk starts with one raw point record, 20 bytes or more


def _check_laz_chunk_table(
    path: Path, size: int, header_size: int, point_offset: int, n_vlrs: int, n_points: int
) -> None:
    """Validate a LAZ file's chunk table (its count, offsets and sizes against the file) before any decoder
    sees it: lazrs trusts the 4-byte chunk count and reserves memory for that many entries, so one changed
    count (2^31 chunks: a 34 GB allocation) aborts the whole process instead of failing the file."""

    def corrupt(problem: str) -> InputError:
        return InputError(path, f"corrupt LAZ file: {problem}")

    with open(path, "rb") as f:
        f.seek(header_size)
        vlr = None
        for _ in range(n_vlrs):
            head = f.read(54)
            if len(head) < 54:
                raise corrupt("its VLRs run past the point data")
            user_id, (record_id, length) = head[2:18].rstrip(b"\0"), struct.unpack_from("<HH", head, 18)
            if (user_id, record_id) == _LASZIP_VLR:
                vlr = f.read(length)
            else:
                f.seek(length, os.SEEK_CUR)
        if vlr is None or len(vlr) < 34:
            raise corrupt("compressed points but no laszip VLR describing them")
        compressor, chunk_size = struct.unpack_from("<H", vlr, 0)[0], struct.unpack_from("<I", vlr, 12)[0]
        if compressor not in (2, 3):  # pointwise (1) has no chunk table; lazrs reads chunked files only
            raise corrupt(f"unsupported laszip compressor {compressor}")
        f.seek(point_offset)
        (table_at,) = struct.unpack("<q", f.read(8) or b"\0" * 8)
        if table_at == -1:  # written by a streaming writer: the offset is in the file's last 8 bytes
            f.seek(size - 8)
            (table_at,) = struct.unpack("<q", f.read(8))
        if not point_offset + 8 <= table_at <= size - 8:
            raise corrupt(f"chunk table at byte {table_at}, outside the point data (bytes {point_offset}-{size})")
        f.seek(table_at)
        version, chunks = struct.unpack("<II", f.read(8))
        data_bytes = table_at - point_offset - 8
        if chunk_size == _VARIABLE_CHUNKS:
            if not 1 <= chunks <= min(n_points, data_bytes // _MIN_CHUNK_BYTES):
                raise corrupt(f"chunk table of {chunks} chunks for {n_points} points in {data_bytes} bytes")
        else:
            needed = -(-n_points // chunk_size) if chunk_size else -1
            if chunk_size == 0 or not needed <= chunks <= needed + 1 or chunks * _MIN_CHUNK_BYTES > data_bytes:
                raise corrupt(
                    f"chunk table of {chunks} chunks; {n_points} points in chunks of {chunk_size} need {needed}"
                )
        if version != 0:
            raise corrupt(f"chunk table version {version}")
        f.seek(table_at)
        try:
            import lazrs

            entries = lazrs.read_chunk_table_only(f, lazrs.LazVlr(vlr))
        except Exception as err:
            raise corrupt(f"unreadable chunk table: {_one_line(err)}") from None
    points, sizes = [int(e[0]) for e in entries], [int(e[1]) for e in entries]  # u64 each: Python ints
    if len(sizes) != chunks or min(sizes, default=0) <= 0 or sum(sizes) != data_bytes:
        raise corrupt(f"chunk sizes add up to {sum(sizes)} bytes, the point data holds {data_bytes}")
    if chunk_size == _VARIABLE_CHUNKS and (min(points) <= 0 or sum(points) != n_points):
        raise corrupt(f"chunks hold {sum(points)} points, the header says {n_points}")


def _check_allocation(path: Path, n_points: int) -> None:
    """Bound what one file may allocate: its points as float64 must fit in this machine's memory."""
    need = 24 * n_points
    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # not on this platform: numpy's MemoryError is the bound
        return
    if need > memory:
        raise InputError(
            path,
            f"corrupt header or scan too large: {n_points} points need {need / 2**30:.1f} GiB, this machine "
            f"has {memory / 2**30:.1f} GiB",
        )


def _open_las(path: Path) -> laspy.LasReader:
    _check_las_header(path)
    try:
        return laspy.open(path, laz_backend=_LAZ_BACKEND)
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except (laspy.errors.LaspyException, ValueError, RuntimeError, OSError, EOFError) as err:
        raise InputError(path, f"not a LAS/LAZ file: {_one_line(err)}") from None


def _header_transform(path: Path, header: laspy.LasHeader) -> tuple[np.ndarray, np.ndarray]:
    scales = np.asarray(header.scales, dtype=np.float64)
    offsets = np.asarray(header.offsets, dtype=np.float64)
    if not (np.all(np.isfinite(scales)) and np.all(scales != 0) and np.all(np.isfinite(offsets))):
        raise InputError(path, f"invalid LAS header scale {scales.tolist()} or offset {offsets.tolist()}")
    return scales, offsets


def _read_las_into(
    path: Path,
    scale: float,
    origin: np.ndarray,
    out: np.ndarray | None = None,
    box: tuple[np.ndarray, np.ndarray] | None = None,
    raw_out: np.ndarray | None = None,
) -> np.ndarray | tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Decode a LAS/LAZ file chunk by chunk straight into a float64 (N, 3) array (``out`` if given).

    With ``box`` = (low, high) (metres, local origin, bounds included) only the points inside are kept,
    written compactly from the start of ``out``; the filled part is returned. Cropping chunk by chunk
    never materializes the whole file as float64 and tests contiguous columns (the same float64 values
    and comparisons as cropping afterwards). With ``raw_out`` (int32, same rows as ``out``) the kept points'
    integer X, Y, Z are written there too, and (filled part, (scales, shift)) is returned: what
    ``RawPoints.points`` needs to give the same float64 values again."""
    with _open_las(path) as reader:
        n = int(reader.header.point_count)
        if n == 0:
            raise InputError(path, "the scan holds no points")
        scales, offsets = _header_transform(path, reader.header)
        if not reader.header.are_points_compressed:
            need = reader.header.offset_to_point_data + n * reader.header.point_format.size
            if need > path.stat().st_size:
                raise InputError(
                    path,
                    f"truncated LAS file: the header says {n} points ({need} bytes), the file has {path.stat().st_size}",
                )
        # Shift to the local origin in file units *before* the unit scale, all in float64:
        # metres = (X * sx + (ox - origin / scale)) * scale keeps sub-mm at 10^7.
        shift = offsets - np.asarray(origin, dtype=np.float64) / scale
        if out is None:
            _check_allocation(path, n)
            try:
                out = np.empty((n, 3), dtype=np.float64)
            except (MemoryError, ValueError):
                raise InputError(path, f"corrupt LAS header or scan too large: {n} points") from None
        elif (box is None and out.shape != (n, 3)) or (box is not None and (out.ndim != 2 or len(out) < n)):
            raise ValueError(f"output array of shape {out.shape} for {n} points")
        i = kept = 0
        columns = np.empty((3, min(CHUNK_POINTS, n))) if box is not None else None
        try:
            for chunk in reader.chunk_iterator(CHUNK_POINTS):
                m = len(chunk)
                if m == 0:
                    break
                if i + m > n:
                    m = n - i
                raw = chunk.array
                # Straight into the output without a box; into a scratch chunk, then the kept rows, with one.
                inside = np.ones(m, dtype=bool) if box is not None else None
                for k, name in enumerate("XYZ"):
                    col = out[i : i + m, k] if box is None else columns[k, :m]
                    np.multiply(raw[name][:m], scales[k], out=col)
                    col += shift[k]
                    if scale != 1.0:
                        col *= scale
                    if box is not None:
                        inside &= col >= box[0][k]
                        inside &= col <= box[1][k]
                    elif raw_out is not None:
                        raw_out[i : i + m, k] = raw[name][:m]
                if box is not None:
                    take = np.flatnonzero(inside)
                    for k, name in enumerate("XYZ"):
                        out[kept : kept + len(take), k] = columns[k, :m][take]
                        if raw_out is not None:
                            raw_out[kept : kept + len(take), k] = raw[name][:m][take]
                    kept += len(take)
                i += m
                if i >= n:
                    break
        except (laspy.errors.LaspyException, ValueError, RuntimeError, OSError, EOFError) as err:
            raise InputError(path, f"corrupt or truncated LAS/LAZ data: {_one_line(err)}") from None
        if i != n:
            raise InputError(path, f"truncated LAS/LAZ file: the header says {n} points, only {i} could be read")
    filled = out if box is None else out[:kept]
    return filled if raw_out is None else (filled, (scales, shift))


def _sniff_ascii(path: Path) -> tuple[str, int]:
    """Return (pandas separator, rows to skip) from the first non-empty line(s)."""
    try:
        with open(path, "rb") as f:
            head = f.read(1 << 16)
    except FileNotFoundError:
        raise InputError(path, "file not found") from None
    except OSError as err:
        raise InputError(path, f"cannot read: {_one_line(err)}") from None
    head = head.removeprefix(b"\xef\xbb\xbf")  # UTF-8 byte-order mark (pandas drops it via utf-8-sig)
    if b"\x00" in head:
        raise InputError(path, "not a text point file (binary data)")
    # Only the first two non-blank lines matter (a header, then data); split on \n as pandas counts rows.
    lines = (ln.decode("latin-1") for ln in head.split(b"\n"))
    nonblank = list(itertools.islice(((i, ln) for i, ln in enumerate(lines) if ln.strip()), 2))
    if not nonblank:
        raise InputError(path, "the scan holds no points")

    def tokens(line: str) -> list[str]:
        return [t for t in re.split(r"[,\s]+", line.strip()) if t]

    def numeric(toks: list[str]) -> bool:
        try:
            [float(t) for t in toks[:3]]
        except ValueError:
            return False
        return True

    first_index, first = nonblank[0]
    skip = 0
    data_line = first
    if not numeric(tokens(first)):  # a single header line such as "x y z" or "//X,Y,Z,R,G,B"
        skip = first_index + 1
        if len(nonblank) < 2:
            raise InputError(path, "the scan holds no points")
        data_line = nonblank[1][1]
        if not numeric(tokens(data_line)):
            raise InputError(path, f"non-numeric values in the first data line: {data_line.strip()[:60]!r}")
    ntok = len(tokens(data_line))
    if ntok < 3:
        raise InputError(path, f"fewer than 3 columns (found {ntok}); expected x y z")
    sep = "," if "," in data_line else r"\s+"
    return sep, skip


def _read_ascii(path: Path, scale: float, origin: np.ndarray) -> np.ndarray:
    sep, skip = _sniff_ascii(path)
    kwargs = dict(
        sep=sep,
        header=None,
        skiprows=skip,
        usecols=[0, 1, 2],
        engine="c",
        encoding="utf-8-sig",
        encoding_errors="replace",  # a degree sign in a header must not fail the file; numbers are ASCII
        skipinitialspace=sep == ",",
    )
    try:
        xyz = pd.read_csv(path, dtype=np.float64, **kwargs).to_numpy(dtype=np.float64)
    except ValueError:
        raise InputError(path, _non_numeric_problem(path, kwargs)) from None
    except (pd.errors.ParserError, OSError) as err:
        raise InputError(path, f"cannot parse the point file: {_one_line(err)}") from None
    if len(xyz) == 0:
        raise InputError(path, "the scan holds no points")
    bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        row = int(np.argmax(bad)) + 1
        raise InputError(path, f"non-finite or missing coordinate in data row {row} (of {len(xyz)})")
    xyz -= np.asarray(origin, dtype=np.float64) / scale
    if scale != 1.0:
        xyz *= scale
    return np.ascontiguousarray(xyz)


def _non_numeric_problem(path: Path, kwargs: dict) -> str:
    """Error path only: find the first non-numeric value to name it in the message."""
    try:
        raw = pd.read_csv(path, dtype=str, keep_default_na=False, **kwargs)
        for col in raw.columns:
            values = raw[col].str.strip()
            num = pd.to_numeric(values, errors="coerce")
            bad = num.isna() & (values != "") & (values.str.lower() != "nan")
            if bad.any():
                row = int(np.argmax(bad.to_numpy())) + 1
                return f"non-numeric value {raw[col].iloc[row - 1]!r} in data row {row}, column {col + 1}"
    except (ValueError, pd.errors.ParserError):
        pass
    return "non-numeric values in the first three columns"


def read_scan(path: Path, scale: float, origin: np.ndarray) -> np.ndarray:
    """Points of one scan file as float64 (N, 3) metres: file coordinates * ``scale`` - ``origin``."""
    path = Path(path)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    if _is_las(path):
        return _read_las_into(path, float(scale), origin)
    if path.suffix.lower() in SCAN_SUFFIXES:
        return _read_ascii(path, float(scale), origin)
    raise InputError(path, f"unsupported scan file; expected one of {', '.join(SCAN_SUFFIXES)}")


def read_epoch(epoch: ScanEpoch, scale: float, origin: np.ndarray) -> np.ndarray:
    """All passes of an epoch concatenated (LAS passes are decoded straight into the result array)."""
    return _read_epoch(epoch, scale, origin, None)[0]


@dataclass(frozen=True)
class RawPoints:
    """A LAS epoch's points as the files store them: integer X, Y, Z and per pass the header's scales and the
    shift to the local origin. ``points()`` computes the same float64 metres as the reader, bit for bit, so
    the lake can keep a scan as its own integers (compact and exact)."""

    xyz: np.ndarray  # (N, 3) int32
    pass_of: np.ndarray  # (N,) uint8: index into ``passes``
    passes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]  # (scales, shift)
    unit_scale: float

    def points(self) -> np.ndarray:
        out = np.empty(self.xyz.shape, dtype=np.float64)
        # The reader keeps the passes in order, each one block of rows: slices then, not index arrays.
        starts = np.searchsorted(self.pass_of, np.arange(len(self.passes) + 1)) if _ascending(self.pass_of) else None
        for p, (scales, shift) in enumerate(self.passes):
            rows = np.flatnonzero(self.pass_of == p) if starts is None else slice(int(starts[p]), int(starts[p + 1]))
            for k in range(3):  # the reader's operations, in its order (``_read_las_into``)
                col = np.multiply(self.xyz[rows, k], scales[k])
                col += shift[k]
                if self.unit_scale != 1.0:
                    col *= self.unit_scale
                out[rows, k] = col
        return out


def _ascending(values: np.ndarray) -> bool:
    return bool(len(values) < 2 or np.all(values[1:] >= values[:-1]))


def read_epoch_within(
    epoch: ScanEpoch, scale: float, origin: np.ndarray, low: np.ndarray, high: np.ndarray
) -> tuple[np.ndarray, int, RawPoints | None]:
    """The points of all passes of an epoch inside the box [low, high] (metres, relative to ``origin``; bounds
    included), the number of points read, and (when every pass is LAS/LAZ) the kept points as the files'
    integers (``RawPoints``). LAS/LAZ passes are cropped while they are decoded."""
    box = (np.asarray(low, dtype=np.float64).reshape(3), np.asarray(high, dtype=np.float64).reshape(3))
    return _read_epoch(epoch, scale, origin, box, raw=True)


def _read_epoch(epoch: ScanEpoch, scale: float, origin: np.ndarray, box, raw: bool = False):
    """(points, points read) and, with ``raw``, the kept points' ``RawPoints`` (None unless all passes are LAS)."""
    files = list(epoch.files)
    origin = np.asarray(origin, dtype=np.float64).reshape(3)
    if len(files) == 1 and box is None and not raw:
        points = read_scan(files[0], scale, origin)
        return points, len(points)
    # ASCII counts are only known after parsing; LAS counts come from the header, so LAS passes
    # need no intermediate copy.
    parts: dict[Path, np.ndarray | int] = {}
    for path in files:
        if _is_las(path):
            with _open_las(path) as reader:
                parts[path] = int(reader.header.point_count)
        else:
            parts[path] = read_scan(path, scale, origin)
    total = sum(p if isinstance(p, int) else len(p) for p in parts.values())
    check_distinct_passes(parts, scale, origin)
    _check_allocation(files[0], total)
    keep_raw = raw and all(isinstance(p, int) for p in parts.values()) and len(files) <= 255
    try:
        out = np.empty((total, 3), dtype=np.float64)  # pages beyond what cropping keeps are never touched
        raw_xyz = np.empty((total, 3), dtype=np.int32) if keep_raw else None
        pass_of = np.empty(total, dtype=np.uint8) if keep_raw else None
    except (MemoryError, ValueError):
        raise InputError(files[0], f"corrupt LAS header or scan too large: {total} points") from None
    passes = []
    i = 0
    for p, path in enumerate(files):
        part = parts[path]
        if isinstance(part, int):
            if part == 0:
                raise InputError(path, "the scan holds no points")
            if keep_raw:
                target = out[i : i + part] if box is None else out[i:]
                filled, header = _read_las_into(path, float(scale), origin, target, box, raw_out=raw_xyz[i:])
                pass_of[i : i + len(filled)] = p
                passes.append(tuple(tuple(float(v) for v in a) for a in header))
                i += len(filled)
            elif box is None:
                _read_las_into(path, float(scale), origin, out[i : i + part])
                i += part
            else:
                i += len(_read_las_into(path, float(scale), origin, out[i:], box))
        else:
            if box is not None:
                part = part[np.all((part >= box[0]) & (part <= box[1]), axis=1)]
            out[i : i + len(part)] = part
            i += len(part)
    points = out if i == total else out[:i]
    if not raw:
        return points, total
    if not keep_raw:
        return points, total, None
    return points, total, RawPoints(raw_xyz[:i], pass_of[:i], tuple(passes), float(scale))


SAME_PASS_SAMPLE = 2048  # leading points compared when two passes of a date have the same count and bounds


def _pass_signature(path: Path, part: np.ndarray | int, scale: float, origin: np.ndarray):
    """(bounds or None, leading points), metres relative to ``origin``, of one pass; LAS from its header
    and first points only; ASCII from its parsed points."""
    if isinstance(part, np.ndarray):
        return (part.min(axis=0), part.max(axis=0)), part[:SAME_PASS_SAMPLE]
    with _open_las(path) as reader:
        h = reader.header
        lo, hi = np.asarray(h.mins, dtype=np.float64), np.asarray(h.maxs, dtype=np.float64)
        bounds = (lo * scale - origin, hi * scale - origin) if np.all(lo < hi) else None
        scales, offsets = _header_transform(path, h)
        try:
            chunk = next(iter(reader.chunk_iterator(SAME_PASS_SAMPLE)))
        except Exception as err:
            raise InputError(path, f"corrupt or truncated LAS/LAZ data: {_one_line(err)}") from None
        xyz = np.column_stack([chunk.array[c].astype(np.float64) for c in "XYZ"]) * scales + offsets
    return bounds, xyz * scale - origin


def check_distinct_passes(parts: dict, scale: float, origin: np.ndarray) -> None:
    """Refuse a date whose passes include the same points twice (a .las and a .laz of one pass): the doubled
    density would pass for better coverage. Two passes are the same when their point counts match, their
    bounds and their leading points agree within 2 mm (or a file's coordinate resolution, if coarser).
    ``parts``: path -> LAS point count (header) or the parsed ASCII points."""
    counts: dict[int, list[Path]] = {}
    for path, part in parts.items():
        counts.setdefault(part if isinstance(part, int) else len(part), []).append(path)
    for n, paths in counts.items():
        if len(paths) < 2 or n == 0:
            continue
        signatures = [(p, _pass_signature(p, parts[p], scale, origin)) for p in paths]
        for i, (a, (bounds_a, lead_a)) in enumerate(signatures):
            for b, (bounds_b, lead_b) in signatures[i + 1 :]:
                tol = max(0.002, *(_resolution(p) * scale for p in (a, b)))
                apart = bounds_a is not None and bounds_b is not None
                if apart and not all(np.allclose(x, y, rtol=0, atol=tol) for x, y in zip(bounds_a, bounds_b)):
                    continue
                m = min(len(lead_a), len(lead_b))
                if np.allclose(lead_a[:m], lead_b[:m], rtol=0, atol=tol):
                    raise InputError(
                        b,
                        f"holds the same points as {a.name} ({n} points, same bounds and coordinates): one pass "
                        "uploaded twice would count its points double; keep one of them",
                    )


def _resolution(path: Path) -> float:
    """The coarsest coordinate step of a LAS file (file units; 0 for ASCII)."""
    if not _is_las(path):
        return 0.0
    with _open_las(path) as reader:
        return float(np.max(np.abs(reader.header.scales)))


def scan_bounds(path: Path, scale: float) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) of a scan in metres (not origin-subtracted); LAS from the header alone."""
    path = Path(path)
    if _is_las(path):
        with _open_las(path) as reader:
            h = reader.header
            if int(h.point_count) == 0:
                raise InputError(path, "the scan holds no points")
            lo = np.asarray(h.mins, dtype=np.float64)
            hi = np.asarray(h.maxs, dtype=np.float64)
        # Some writers leave the header box unset (zeros) or wrong; then read the points instead.
        if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi) and np.any(lo != hi):
            return lo * scale, hi * scale
    pts = read_scan(path, scale, np.zeros(3))
    return pts.min(axis=0), pts.max(axis=0)


ASCII_BYTES_PER_POINT = 30  # "x y z" of a georeferenced scan with millimetres, one line: about 30 bytes


def point_count(path: Path) -> int:
    """How many points a scan file holds: LAS/LAZ from the header, ASCII estimated from the file size (sizing
    the workers, not the method)."""
    path = Path(path)
    if _is_las(path):
        with _open_las(path) as reader:
            return int(reader.header.point_count)
    return path.stat().st_size // ASCII_BYTES_PER_POINT


# ---------------------------------------------------------------------------------------------- writing


def write_las(
    path: Path,
    points: np.ndarray,
    origin: np.ndarray,
    scale: float = 1.0,
    classification: np.ndarray | None = None,
    extra: dict[str, np.ndarray] | None = None,
    precision: float = 0.001,
    creation_date: dt.date | None = None,
    vlrs: list | None = None,
) -> None:
    """Write points (metres, relative to ``origin`` metres) as LAS 1.4 point format 6, LAZ if ``.laz``.

    File coordinates are (points + origin) / scale in file units, stored with header scale ``precision``
    (file units) and an offset at the rounded origin, so the integers stay small and exact.
    ``creation_date`` goes into the header (default today); pass it for byte-identical reruns. ``vlrs``:
    extra variable-length records for the header (e.g. a classification lookup).
    """
    path = Path(path)
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points hold non-finite coordinates")
    origin_units = np.asarray(origin, dtype=np.float64).reshape(3) / scale
    offsets = np.round(origin_units)

    header = laspy.LasHeader(point_format=6, version="1.4")
    header.offsets = offsets
    header.scales = np.full(3, float(precision))
    if creation_date is not None:
        header.creation_date = creation_date
    header.vlrs.extend(vlrs or [])
    if any(isinstance(v, laspy.vlrs.known.WktCoordinateSystemVlr) for v in header.vlrs):
        header.global_encoding.wkt = True  # LAS 1.4: the CRS is the WKT record (required for point format 6+)
    for name, values in (extra or {}).items():
        values = np.asarray(values)
        if values.shape != (len(pts),):
            raise ValueError(f"extra dimension {name!r} must be ({len(pts)},), got {values.shape}")
        header.add_extra_dim(laspy.ExtraBytesParams(name=name, type=values.dtype))

    # Integers relative to the offset, computed from small local numbers: (p / scale + (o - offset)) / precision.
    ints = np.round((pts / scale + (origin_units - offsets)) / precision)
    if len(ints) and (ints.min() < np.iinfo(np.int32).min or ints.max() > np.iinfo(np.int32).max):
        raise ValueError("points span more than the int32 range at this precision")

    record = laspy.ScaleAwarePointRecord.zeros(len(pts), header=header)
    record.X = ints[:, 0].astype(np.int32)
    record.Y = ints[:, 1].astype(np.int32)
    record.Z = ints[:, 2].astype(np.int32)
    if classification is not None:
        record.classification = np.asarray(classification, dtype=np.uint8)
    for name, values in (extra or {}).items():
        record[name] = np.asarray(values)
    las = laspy.LasData(header=header, points=record)

    compress = path.suffix.lower() == ".laz"
    with atomic_output(path) as f:
        las.write(f, do_compress=compress, laz_backend=_LAZ_BACKEND if compress else None)
