"""Units that cannot be mixed up silently (issue 14, item 3): a CRS in the scan files must agree with project.toml's
``units``; without one, the scans' planar-fit noise and the control points tell metres from feet. Each wrong case
fails the run with one line naming the file (or date) and the likely unit, and nothing is exported."""

from __future__ import annotations

import re
from pathlib import Path

import laspy
import numpy as np
import pytest

from progress_pipeline.config import UnitsCheckConfig
from progress_pipeline.io.meshes import read_element_mesh, write_stl
from progress_pipeline.io.scans import read_scan, write_las
from progress_pipeline.method.units import control_point_scale, mixed_units, noise_evidence, planar_noise
from progress_pipeline.tools.cli import main
from progress_pipeline_tests.builders import make_project, read_csv

METRE_WKT = (
    'PROJCS["NAD83 / Oregon LCC (m)",GEOGCS["NAD83",DATUM["North_American_Datum_1983",SPHEROID["GRS 1980",6378137,'
    '298.257222101]],UNIT["degree",0.0174532925199433]],PROJECTION["Lambert_Conformal_Conic_2SP"],'
    'UNIT["metre",1,AUTHORITY["EPSG","9001"]],AUTHORITY["EPSG","2991"]]'
)


def _set_units(root: Path, units: str) -> None:
    toml = root / "project.toml"
    toml.write_text(re.sub(r'units = "[^"]*"', f'units = "{units}"', toml.read_text()))


def _tag_scans(root: Path, wkt: str) -> None:
    for path in sorted((root / "scans").glob("*.la[sz]")):
        las = laspy.read(path)
        las.header.vlrs.append(laspy.vlrs.known.WktCoordinateSystemVlr(wkt))
        las.write(path)


def _run(root: Path, tmp_path: Path, capsys) -> tuple[int, list[str], Path]:
    out = tmp_path / "export"
    code = main(["run", str(root), "--export", str(out), "--no-report", "--lake", str(tmp_path / "lake")])
    errors = [line for line in capsys.readouterr().err.splitlines() if "warning:" not in line]
    return code, errors, out


# ------------------------------------------------------------------------------------- the noise, measured


def _plane(sigma: float, n: int = 200_000, seed: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 30, (n, 2))
    return np.column_stack([xy, 0.1 * xy[:, 0] + rng.normal(0, sigma, n)])  # a tilted plane


def test_planar_noise_of_a_noisy_plane_is_its_sigma_and_scales_exactly_with_the_unit():
    cfg = UnitsCheckConfig()
    points = _plane(0.005)
    sigma, cells = planar_noise(points, cfg)
    normal_sigma = 0.005 / np.sqrt(1 + 0.1**2)  # the noise is vertical; the fit measures it along the normal
    assert cells > 1000 and sigma == pytest.approx(normal_sigma, rel=0.15)  # the flattest quarter: a bit below
    feet, _ = planar_noise(points / 0.3048, cfg)
    assert feet == pytest.approx(sigma / 0.3048, rel=1e-6)  # the same cells in either reading


def test_noise_evidence_names_the_unit_only_where_one_reading_is_implausible():
    cfg = UnitsCheckConfig()
    two_mm = _plane(0.002)  # a good scanner, in metres
    assert noise_evidence(two_mm, "m", cfg).likely is None
    wrong = noise_evidence(two_mm * 0.3048, "ft", cfg)  # read as feet: 0.6 mm, no scanner is that quiet
    assert wrong.likely == "m" and wrong.noise < cfg.noise_min <= wrong.noise_as_likely <= cfg.noise_max
    one_cm = _plane(0.01)
    assert noise_evidence(one_cm * 0.3048, "ft", cfg).likely is None  # 3 mm in feet is plausible too: no verdict
    assert noise_evidence(one_cm / 0.3048, "m", cfg).likely is None  # 2.9 cm: plausible (noisy) in metres too
    noisy = _plane(0.015) / 0.3048  # feet read as metres: 4.6 cm
    loud = noise_evidence(noisy, "m", cfg)
    assert loud.likely == "ft" and loud.noise > cfg.noise_max
    assert noise_evidence(noisy, "m", cfg.model_copy(update={"evidence": False})).likely is None


def test_control_point_spread_ratio_tells_mixed_units():
    rng = np.random.default_rng(1)
    design = rng.uniform(0, 50, (5, 3))
    assert control_point_scale(design, design @ np.diag([1, -1, 1]) + 7) == pytest.approx(1.0)
    assert mixed_units(control_point_scale(design, design / 0.3048), 0.05) == "scans-ft"
    assert mixed_units(control_point_scale(design, design * 0.3048), 0.05) == "scans-m"
    assert mixed_units(1.02, 0.05) is None


# ---------------------------------------------------------------------------------------------- end to end


def test_scans_with_a_metre_crs_but_units_ft_fail_naming_the_file(tiny_project, tmp_path, capsys):
    _tag_scans(tiny_project, METRE_WKT)
    _set_units(tiny_project, "ft")
    code, errors, out = _run(tiny_project, tmp_path, capsys)
    assert code == 2 and len(errors) == 1, errors
    assert "2018-07-01_pass1.las: its CRS (NAD83 / Oregon LCC (m), EPSG:2991) is in metres" in errors[0]
    assert 'but project.toml says units = "ft"' in errors[0]
    assert not (out / "poc.csv").exists() and not (out / "registration.csv").exists()


def test_control_points_in_feet_against_a_metre_design_fail_naming_control_points(tiny_project, tmp_path, capsys):
    rows = (tiny_project / "control_points.csv").read_text().splitlines()
    scaled = [rows[0]] + [
        ",".join([*r.split(",")[:3], *(f"{float(v) / 0.3048:.4f}" for v in r.split(",")[3:])]) for r in rows[1:]
    ]
    (tiny_project / "control_points.csv").write_text("\n".join(scaled) + "\n")
    code, errors, out = _run(tiny_project, tmp_path, capsys)
    assert code == 2 and len(errors) == 1, errors
    assert re.search(r"control_points\.csv: the scan points spread 3\.2[78]\d times the design points", errors[0])
    assert "the scans look like feet and the design like metres" in errors[0]
    assert not (out / "poc.csv").exists()


@pytest.fixture(scope="module")
def tagged_run(tmp_path_factory) -> tuple[int, Path, Path]:
    """The tiny bridge with its scans tagged with a metre CRS, ``run`` once for the module: (exit code, export
    folder, lake)."""
    base = tmp_path_factory.mktemp("tagged")
    root = make_project(base / "tagged")
    _tag_scans(root, METRE_WKT)
    out, lake = base / "export", base / "lake"
    code = main(["run", str(root), "--export", str(out), "--no-report", "--lake", str(lake)])
    return code, out, lake


def test_right_units_with_a_crs_give_the_same_poc_and_report_the_crs(tagged_run, tmp_path, capsys):
    plain = make_project(tmp_path / "plain")
    code_plain, _, out_plain = _run(plain, tmp_path / "a", capsys)
    code_tagged, out_tagged, _ = tagged_run
    assert code_plain == code_tagged == 0
    assert read_csv(out_plain / "poc.csv") == read_csv(out_tagged / "poc.csv")
    plain_rows, tagged_rows = read_csv(out_plain / "registration.csv"), read_csv(out_tagged / "registration.csv")
    assert list(tagged_rows[0])[:4] == ["scan_date", "points_in", "points_matched", "rmse_m"]
    assert list(tagged_rows[0])[-5:] == ["crs", "crs_source", "crs_unit", "crs_vertical_unit", "scan_noise_m"]
    for row in tagged_rows:
        assert (row["crs"], row["crs_source"], row["crs_unit"]) == ("NAD83 / Oregon LCC (m), EPSG:2991", "wkt", "m")
    for row in plain_rows:
        assert (row["crs"], row["crs_source"], row["crs_unit"]) == ("", "", "")
    for a, b in zip(plain_rows, tagged_rows):
        assert a["rmse_m"] == b["rmse_m"] and a["transform"] == b["transform"]
        assert float(a["scan_noise_m"]) == float(b["scan_noise_m"]) > 0


def test_the_dates_lake_provenance_names_the_crs(tagged_run):
    import pyarrow.parquet as pq

    code, _, lake = tagged_run
    assert code == 0
    files = sorted((lake / "assets").rglob("as_built_cloud/*.parquet"))
    assert len(files) == 2
    import json

    provenance = json.loads(pq.read_metadata(files[0]).metadata[b"progress_pipeline.provenance"])
    assert provenance["scan_crs"]["epsg"] == 2991 and provenance["scan_crs"]["horizontal_unit"] == "m"


# ------------------------------------------------------------ without a CRS: simulated scans (one date, small)


def _demo(root: Path, noise: float) -> Path:
    from progress_pipeline.simulate.demo import generate_demo_project

    return generate_demo_project(
        root, dates=["2018-07-24"], noise=noise, points_per_epoch=150_000, passes=1, scan_crs=False
    )


def _to_feet(root: Path) -> None:
    """Every coordinate of the project rewritten in international feet (design, control points, scans)."""
    for stl in sorted((root / "design").glob("*.stl")):
        mesh = read_element_mesh(stl, 1.0)
        write_stl(stl, mesh.vertices / 0.3048, mesh.faces)
    rows = (root / "control_points.csv").read_text().splitlines()
    feet = [rows[0]] + [",".join(f"{float(v) / 0.3048:.4f}" for v in r.split(",")) for r in rows[1:]]
    (root / "control_points.csv").write_text("\n".join(feet) + "\n")
    for scan in sorted((root / "scans").glob("*.la[sz]")):
        origin = np.round(laspy.open(scan).header.offsets)
        points = read_scan(scan, 1.0, origin)
        write_las(scan, points, origin, scale=0.3048)


def test_the_demo_with_units_ft_fails_on_the_crs_its_scans_carry(tmp_path, capsys):
    """Issue 14's case, on the demo itself (its default 3.5 cm noise reads 2.9 mm in feet, plausible: only the
    CRS can tell there): the scans carry NAD83 / UTM 10N in metres, and the date fails before a point is read."""
    from progress_pipeline.simulate.demo import generate_demo_project

    root = generate_demo_project(tmp_path / "demo", dates=["2018-07-24"], points_per_epoch=20_000, passes=1)
    _set_units(root, "ft")
    code, errors, out = _run(root, tmp_path, capsys)
    assert code == 2 and len(errors) == 1, errors
    assert 'its CRS (NAD83 / UTM zone 10N, EPSG:26910) is in metres but project.toml says units = "ft"' in errors[0]
    assert not (out / "poc.csv").exists()


def test_metre_scans_without_crs_and_units_ft_fail_naming_metres(tmp_path, capsys):
    root = _demo(tmp_path / "demo", noise=0.005)  # a quiet scanner: 5 mm range noise
    _set_units(root, "ft")
    code, errors, out = _run(root, tmp_path, capsys)
    assert code == 2 and len(errors) == 1, errors
    assert errors[0].startswith("progress-pipeline: 2018-07-24: the scans' planar-fit noise is")
    assert 'the data look like metres, project.toml says units = "ft"' in errors[0]
    assert not (out / "poc.csv").exists()


def test_feet_scans_without_crs_and_units_m_fail_naming_feet(tmp_path, capsys):
    root = _demo(tmp_path / "demo", noise=0.05)
    _to_feet(root)
    code, errors, out = _run(root, tmp_path, capsys)
    assert code == 2 and len(errors) == 1, errors
    assert 'the data look like feet, project.toml says units = "m"' in errors[0]
    assert not (out / "poc.csv").exists()


def test_a_family_bridge_in_metres_is_not_taken_for_feet_and_its_feet_reading_is(tmp_path):
    """Family bridge 106 (development set; metres, no CRS; three passes at 2-5 cm range noise, terrain, clutter):
    one of its dates read 84 mm on the old grid cells, whose 4 m edges at this density held edges, slopes and
    foliage, so the date was refused as "feet". Nearest-neighbour planes read its scanner's ~13 mm: plausible in
    metres, so the right units pass; the same scan's numbers taken as feet read as metres (41 mm) still fail."""
    from progress_pipeline import stages
    from progress_pipeline.errors import InputError
    from progress_pipeline.io.project import load_project
    from progress_pipeline.simulate.family import generate_family_project

    root = generate_family_project(tmp_path / "b106", 106, points_per_epoch=200_000, dates=[2])
    project = load_project(root)
    config = project.config
    assert config.units == "m" and [e.key for e in project.epochs] == ["2023-02-13"]
    virtual = stages.virtual_cloud(project.elements, config)
    coarse = stages.coarse_registration(
        config, project.control_points, project.epochs, project.scan_origin, virtual, root / "scans"
    )
    scan = stages.ingest(project.epochs[0], config, project.scan_origin, stages.scan_box(virtual, coarse))
    noise = scan.units["scan_noise_m"]
    assert 0.008 < noise < 0.02 and scan.units["scan_noise_neighbourhoods"] >= 1000
    with pytest.raises(InputError, match='the data look like feet, project.toml says units = "m"'):
        stages.check_scan_units("2023-02-13", scan.points / 0.3048, config)
