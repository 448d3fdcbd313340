"""progress_pipeline.io.scans on real LAS/LAZ files (laspy/PDAL test data) and synthetic state-plane scans."""

from __future__ import annotations

import datetime as dt
import shutil
import struct

import laspy
import numpy as np
import pytest

from progress_pipeline.config import UNIT_TO_METRES
from progress_pipeline.errors import InputError
from progress_pipeline.io.scans import (
    list_epochs,
    read_epoch,
    read_epoch_within,
    read_scan,
    scan_bounds,
    scan_date,
    scan_listing,
    write_las,
)
from progress_pipeline.model import ScanEpoch
from progress_pipeline_tests.conftest import FIXTURES, LAS_FIXTURES, requires_fixtures

US_FT = UNIT_TO_METRES["us-ft"]


def _laspy_xyz(path) -> tuple[laspy.LasData, np.ndarray]:
    las = laspy.read(path)
    xyz = np.column_stack([np.asarray(las.x, np.float64), np.asarray(las.y, np.float64), np.asarray(las.z, np.float64)])
    return las, xyz


# ------------------------------------------------------------------------------------------ real files


@requires_fixtures
@pytest.mark.parametrize("path", LAS_FIXTURES, ids=[p.name for p in LAS_FIXTURES])
def test_read_real_las(path):
    las, ref = _laspy_xyz(path)
    origin = np.round(las.header.mins) + 0.25  # a non-integer origin too
    pts = read_scan(path, 1.0, origin)
    assert pts.dtype == np.float64 and pts.shape == (las.header.point_count, 3)
    assert pts.flags.c_contiguous
    np.testing.assert_allclose(pts, ref - origin, rtol=0, atol=1e-6)
    # lone-star.laz's header box is off by ~2 mm (9 scale units); the others agree to the scale.
    tol = max(float(np.max(las.header.scales)), 0.005)
    np.testing.assert_allclose(pts.min(axis=0) + origin, las.header.mins, rtol=0, atol=tol)
    np.testing.assert_allclose(pts.max(axis=0) + origin, las.header.maxs, rtol=0, atol=tol)
    lo, hi = scan_bounds(path, 1.0)
    np.testing.assert_array_equal(lo, las.header.mins)
    np.testing.assert_array_equal(hi, las.header.maxs)


@requires_fixtures
def test_read_feet_las_to_metres():
    path = FIXTURES / "las" / "mvk-thin.las"
    _, ref = _laspy_xyz(path)
    origin = np.array([623_000.0, 386_000.0, 0.0])  # metres
    pts = read_scan(path, US_FT, origin)
    np.testing.assert_allclose(pts, ref * US_FT - origin, rtol=0, atol=1e-6)
    lo, hi = scan_bounds(path, US_FT)
    np.testing.assert_allclose(lo, ref.min(axis=0) * US_FT, atol=0.01 * US_FT)
    np.testing.assert_allclose(hi, ref.max(axis=0) * US_FT, atol=0.01 * US_FT)
    # Header says x 2045001.76-2049993.92 US ft, i.e. about 623.3 km.
    assert 623_300 < lo[0] < 623_400


@requires_fixtures
def test_read_epoch_concatenates_passes(tmp_path):
    a = shutil.copy(FIXTURES / "las" / "simple.las", tmp_path / "2018-06-22_pass1.las")
    b = shutil.copy(FIXTURES / "las" / "plane.laz", tmp_path / "2018-06-22_pass2.laz")  # simple.laz: the same pass
    c = tmp_path / "2018-06-22_pass3.txt"
    np.savetxt(c, [[635700.0, 849000.0, 420.0], [635701.0, 849001.0, 421.0]], fmt="%.3f")
    (epoch,) = list_epochs(tmp_path)
    origin = np.array([635000.0, 849000.0, 400.0])
    pts = read_epoch(epoch, 1.0, origin)
    single, second = read_scan(a, 1.0, origin), read_scan(b, 1.0, origin)
    assert pts.shape == (len(single) + len(second) + 2, 3)
    np.testing.assert_array_equal(pts[: len(single)], single)
    np.testing.assert_array_equal(pts[len(single) : len(single) + len(second)], second)
    np.testing.assert_allclose(pts[-2:], [[700.0, 0.0, 20.0], [701.0, 1.0, 21.0]], atol=1e-9)


@requires_fixtures
def test_truncated_las_is_an_input_error(tmp_path):
    for name in ("simple.las", "simple.laz"):
        data = (FIXTURES / "las" / name).read_bytes()
        bad = tmp_path / f"2018-06-22_{name}"
        bad.write_bytes(data[: len(data) // 2])
        with pytest.raises(InputError, match=bad.name) as err:
            read_scan(bad, 1.0, np.zeros(3))
        assert "\n" not in str(err.value)


@requires_fixtures
@pytest.mark.parametrize(
    "name, offset, value, problem",
    [
        ("simple.las", 100, struct.pack("<I", 0x07070707), "corrupt LAS header"),  # 10^8 VLRs: laspy would spin
        ("simple.las", 96, struct.pack("<I", 10**9), "corrupt LAS header"),  # points beyond the end
        ("simple.las", 107, struct.pack("<I", 10**9), "truncated LAS file"),  # point count
        ("simple.las", 24, bytes([2, 0]), "unsupported LAS version 2.0"),
        ("1_4_w_evlr.laz", 243, struct.pack("<I", 10**8), "EVLRs"),
    ],
)
def test_corrupt_las_header_fails_fast(tmp_path, name, offset, value, problem):
    data = bytearray((FIXTURES / "las" / name).read_bytes())
    data[offset : offset + len(value)] = value
    bad = tmp_path / f"2018-06-22_{name}"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputError, match=problem) as err:
        read_scan(bad, 1.0, np.zeros(3))
    assert bad.name in str(err.value)


# ----------------------------------------------------------------------------------- state-plane precision


def _state_plane_feet(n=2000) -> np.ndarray:
    """Points near x 7.6e6 ft, y 6.9e5 ft on a 1 mm grid (0.001 ft steps), where float32 spacing is 0.5 ft."""
    k = np.arange(n, dtype=np.float64)
    return np.column_stack([7_612_345.0 + 0.001 * k, 690_123.0 + 0.001 * (k % 7), 250.0 + 0.001 * (k % 3)])


@pytest.mark.parametrize("fmt", ["txt", "csv", "xyz"])
def test_ascii_state_plane_keeps_millimetres(tmp_path, fmt):
    feet = _state_plane_feet()
    path = tmp_path / f"2018-06-22.{fmt}"
    sep = "," if fmt == "csv" else " "
    with open(path, "w") as f:
        f.write(sep.join(["x", "y", "z", "intensity"]) + "\n")  # header line and an extra column
        np.savetxt(f, np.column_stack([feet, np.full(len(feet), 7.0)]), fmt="%.3f", delimiter=sep)
    origin = np.round(feet.mean(axis=0) * US_FT)
    pts = read_scan(path, US_FT, origin)
    np.testing.assert_allclose(pts, feet * US_FT - origin, rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.diff(pts[:, 0]), 0.001 * US_FT, rtol=0, atol=1e-6)
    assert np.abs(pts).max() < 10  # local coordinates


def test_las_state_plane_round_trip(tmp_path):
    feet = _state_plane_feet()
    origin = np.round(feet.mean(axis=0) * US_FT)  # metres
    local = feet * US_FT - origin
    for suffix in ("las", "laz"):
        path = tmp_path / f"2018-06-22.{suffix}"
        write_las(path, local, origin, scale=US_FT, precision=0.0001)
        header = laspy.open(path).header
        assert header.version.minor == 4 and header.point_format.id == 6
        assert header.are_points_compressed == (suffix == "laz")
        np.testing.assert_array_equal(header.offsets, np.round(origin / US_FT))
        _, ref = _laspy_xyz(path)
        np.testing.assert_allclose(ref, feet, rtol=0, atol=1e-6)  # file holds feet
        pts = read_scan(path, US_FT, origin)
        np.testing.assert_allclose(pts, local, rtol=0, atol=1e-6)
        np.testing.assert_allclose(np.diff(pts[:, 0]), 0.001 * US_FT, rtol=0, atol=1e-6)


def test_write_las_classification_and_extra_dims(tmp_path):
    rng = np.random.default_rng(1)
    pts = rng.uniform(-50, 50, (500, 3))
    origin = np.array([500_000.0, 4_900_000.0, 100.0])
    cls = rng.integers(0, 20, 500).astype(np.uint8)
    dist = rng.normal(size=500)
    label = rng.normal(size=500).astype(np.float32)
    path = tmp_path / "out.laz"
    write_las(path, pts, origin, classification=cls, extra={"distance": dist, "label": label})
    las = laspy.read(path)
    np.testing.assert_array_equal(np.asarray(las.classification), cls)
    np.testing.assert_array_equal(np.asarray(las["distance"]), dist)
    np.testing.assert_array_equal(np.asarray(las["label"]), label)
    assert las["distance"].dtype == np.float64 and las["label"].dtype == np.float32
    np.testing.assert_allclose(read_scan(path, 1.0, origin), pts, rtol=0, atol=0.0005 + 1e-9)
    assert [p.name for p in tmp_path.iterdir()] == ["out.laz"]  # the temp file is gone


def test_write_las_is_reproducible(tmp_path):
    pts = np.random.default_rng(2).uniform(0, 10, (100, 3))
    for name in ("a.las", "b.las"):
        write_las(tmp_path / name, pts, np.zeros(3), creation_date=dt.date(2018, 6, 22))
    assert (tmp_path / "a.las").read_bytes() == (tmp_path / "b.las").read_bytes()
    assert laspy.open(tmp_path / "a.las").header.creation_date == dt.date(2018, 6, 22)


def test_ascii_variants(tmp_path):
    cases = {
        "comma_space.csv": "1.5, 2.5, 3.5\n4, 5, 6\n",
        "tabs.txt": "\t1.5\t2.5\t3.5\t9\n4\t5\t6\t9\n",
        "crlf_header.xyz": "//X Y Z R G B\r\n1.5 2.5 3.5 1 2 3\r\n\r\n4 5 6 1 2 3\r\n",
        "trailing_comma.csv": "X,Y,Z,\n1.5,2.5,3.5,\n4,5,6,\n",
        "blank_then_header.txt": "\n\n x [°]  y  z \n1.5 2.5 3.5 \n4 5 6\n\n",
        "bom.csv": "\ufeff1.5,2.5,3.5\n4,5,6\n",
        "bom_header.csv": "\ufeffx,y,z\n1.5,2.5,3.5\n4,5,6\n",
    }
    for name, text in cases.items():
        path = tmp_path / name
        path.write_text(text, encoding="utf-8")
        pts = read_scan(path, 2.0, np.array([1.0, 1.0, 1.0]))
        np.testing.assert_allclose(pts, [[2.0, 4.0, 6.0], [7.0, 9.0, 11.0]], err_msg=name)
        lo, hi = scan_bounds(path, 2.0)
        np.testing.assert_allclose(lo, [3.0, 5.0, 7.0])
        np.testing.assert_allclose(hi, [8.0, 10.0, 12.0])


# -------------------------------------------------------------------------------------------- errors


def _zero_point_las(path):
    laspy.LasData(laspy.LasHeader(point_format=6, version="1.4")).write(path)
    return path


@pytest.mark.parametrize(
    "name, content, problem",
    [
        ("empty.las", b"", "not a LAS/LAZ file"),
        ("garbage.las", bytes(range(256)) * 4, "not a LAS/LAZ file"),
        ("garbage.laz", b"LASF" + b"\x07" * 400, "LAS"),
        ("empty.txt", b"", "no points"),
        ("blank.xyz", b"\n  \n", "no points"),
        ("header_only.csv", b"x,y,z\n", "no points"),
        ("two_columns.txt", b"1 2\n3 4\n", "fewer than 3 columns"),
        ("two_columns_header.csv", b"x,y\n1,2\n", "fewer than 3 columns"),
        ("words.txt", b"x y z\na b c\n", "non-numeric"),
        ("bad_row.txt", b"1 2 3\n4 5 6\n7 oops 9\n", "non-numeric value 'oops' in data row 3"),
        ("nan.xyz", b"1 2 3\n4 nan 6\n", "non-finite"),
        ("short_row.csv", b"1,2,3\n4,5\n", "data row 2"),
        ("binary.txt", b"1 2 3\x00\x01\x02", "binary"),
    ],
)
def test_scan_errors_name_the_file(tmp_path, name, content, problem):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(InputError) as err:
        read_scan(path, 1.0, np.zeros(3))
    assert name in str(err.value) and problem in str(err.value)
    assert "\n" not in str(err.value)


def test_zero_point_las(tmp_path):
    path = _zero_point_las(tmp_path / "2018-06-22.las")
    for call in (lambda: read_scan(path, 1.0, np.zeros(3)), lambda: scan_bounds(path, 1.0)):
        with pytest.raises(InputError, match="2018-06-22.las: the scan holds no points"):
            call()


def test_missing_scan_file(tmp_path):
    with pytest.raises(InputError, match="nope.las: file not found"):
        read_scan(tmp_path / "nope.las", 1.0, np.zeros(3))


# ------------------------------------------------------------------------------------ names and epochs


@pytest.mark.parametrize(
    "name, date",
    [
        ("2018-06-22.las", dt.date(2018, 6, 22)),
        ("2018-06-22_pass1.LAZ", dt.date(2018, 6, 22)),
        ("2018-07-06_truck_b.v2.csv", dt.date(2018, 7, 6)),
        ("2018-10-01.copc.laz", dt.date(2018, 10, 1)),
        ("2018-10-01.XYZ", dt.date(2018, 10, 1)),
    ],
)
def test_scan_date(tmp_path, name, date):
    assert scan_date(tmp_path / name) == date


@pytest.mark.parametrize(
    "name",
    [
        "scan.las",
        "2018-6-22.las",
        "20180622.las",
        "2018-13-40.las",
        "2018-02-30_a.las",
        "2018-06-22pass.las",
        "2018-06-22.e57",
        "x2018-06-22.las",
    ],
)
def test_scan_date_bad_names(tmp_path, name):
    with pytest.raises(InputError, match="cannot tell the scan date from the file name") as err:
        scan_date(tmp_path / name)
    assert name in str(err.value)


def test_list_epochs_groups_passes(tmp_path):
    for name in (
        "2018-07-06.txt",
        "2018-06-22_pass2.laz",
        "2018-06-22_pass1.las",
        ".2018-08-01.las",
        "2018-08-01.las.part",
        "2018-08-02.laz.tmp",
    ):
        (tmp_path / name).write_bytes(b"")
    epochs = list_epochs(tmp_path)
    assert epochs == (
        ScanEpoch(dt.date(2018, 6, 22), (tmp_path / "2018-06-22_pass1.las", tmp_path / "2018-06-22_pass2.laz")),
        ScanEpoch(dt.date(2018, 7, 6), (tmp_path / "2018-07-06.txt",)),
    )
    assert [e.key for e in epochs] == ["2018-06-22", "2018-07-06"]


def test_list_epochs_errors(tmp_path):
    with pytest.raises(InputError, match="scans: no scan files"):
        list_epochs(tmp_path / "scans")
    (tmp_path / "scans").mkdir()
    (tmp_path / "scans" / ".DS_Store").write_bytes(b"")
    with pytest.raises(InputError, match="scans: no scan files"):
        list_epochs(tmp_path / "scans")
    (tmp_path / "scans" / "2018-06-22.las").write_bytes(b"")
    (tmp_path / "scans" / "notes.docx").write_bytes(b"")  # not a scan: left out with a warning, as the sensor does
    assert [e.key for e in list_epochs(tmp_path / "scans")] == ["2018-06-22"]
    (warning,) = scan_listing(tmp_path / "scans").warnings()
    assert warning.endswith("notes.docx: not a scan file (scans are .las|.laz|.txt|.xyz|.csv); ignored")
    (tmp_path / "scans" / "notes.docx").unlink()
    (tmp_path / "scans" / "june.las").write_bytes(b"")
    with pytest.raises(InputError, match="june.las: cannot tell the scan date"):
        list_epochs(tmp_path / "scans")


def test_read_epoch_within_equals_read_then_crop(tmp_path):
    rng = np.random.default_rng(10)
    origin = np.array([1_234_000.0, 567_000.0, 100.0])
    files = []
    for k, suffix in enumerate((".las", ".laz")):
        points = rng.random((30_000 + 7_000 * k, 3)) * [60, 40, 10]
        path = tmp_path / f"2018-08-22_pass{k + 1}{suffix}"
        write_las(path, points, origin, creation_date=dt.date(2018, 8, 22))
        files.append(path)
    epoch = ScanEpoch(dt.date(2018, 8, 22), tuple(files))
    full = read_epoch(epoch, 1.0, origin)
    low, high = np.array([10.0, 5.0, 2.0]), np.array([50.0, 30.0, 8.0])
    cropped, read, raw = read_epoch_within(epoch, 1.0, origin, low, high)
    assert read == len(full)
    assert np.array_equal(cropped, full[np.all((full >= low) & (full <= high), axis=1)])
    # the kept points as the files' integers give back the same float64 values, bit for bit (how the lake keeps them)
    assert raw.xyz.dtype == np.int32 and len(raw.passes) == 2 and np.array_equal(raw.points(), cropped)
