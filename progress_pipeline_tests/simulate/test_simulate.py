"""The demo scenario generator and lidar simulator (progress_pipeline.simulate)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import json
from pathlib import Path

import laspy
import numpy as np
import pandas as pd
import pytest
import trimesh

from progress_pipeline.io import load_project, read_epoch, read_project_toml
from progress_pipeline.simulate import LAYOUTS, PRESETS, generate_demo_project
from progress_pipeline.simulate.bridge import ELEMENT_NAMES, design_elements, get_layout
from progress_pipeline.simulate.demo import date_trajectories
from progress_pipeline.simulate.georef import apply, invert
from progress_pipeline.simulate.lidar import CATEGORY_CODES, RayScene, ScannerConfig, simulate_pass
from progress_pipeline.simulate.scene import build_scene
from progress_pipeline.simulate.timeline import DATES, precedence_pairs, schedule_table, site_state, truth_table

D1, D2 = "2018-06-22", "2018-07-13"
SMALL = 150_000  # points per epoch in these tests

# Table 5.4 of the report, verbatim.
TABLE_5_4 = """\
'Abutment_N'	30	30	50	100	100	100	100	100	100
'Abutment_S'	30	30	50	100	100	100	100	100	100
'BridgeEndPanel_N'	30	30	30	30	100	100	100	100	100
'BridgeEndPanel_S'	30	30	30	30	100	100	100	100	100
'Deck'	30	30	30	100	100	100	100	100	100
'Parapet_E'	100	100	100	100	100	100	100	100	100
'Parapet_W'	0	0	0	0	0	50	50	100	100
'Sidewalk'	0	0	0	0	0	100	100	100	100
'Wingwall_NL'	0	0	0	100	100	100	100	100	100
'Wingwall_NR'	100	100	100	100	100	100	100	100	100
'Wingwall_SL'	0	0	0	100	100	100	100	100	100
'Wingwall_SR'	100	100	100	100	100	100	100	100	100
"""


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _hits(root: Path, date: str) -> np.ndarray:
    files = sorted((root / "truth" / "hits").glob(f"{date}_pass*.npy"))
    return np.concatenate([np.load(f) for f in files])


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    return generate_demo_project(
        tmp_path_factory.mktemp("demo") / "p", preset="test", dates=[D1, D2], points_per_epoch=SMALL
    )


# ------------------------------------------------------------------------------------------ design


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
def test_design_elements_are_closed_coarse_meshes(layout):
    elements = design_elements(layout)
    assert tuple(elements) == ELEMENT_NAMES
    for name, (v, f) in elements.items():
        mesh = trimesh.Trimesh(v, f, process=False)
        assert mesh.is_watertight and mesh.is_winding_consistent, name
        assert mesh.volume > 0, name  # outward normals
        assert len(f) <= 20, name  # coarse, like a BIM export
    L = get_layout(layout)
    deck = elements["Deck"][0]
    assert deck[:, 1].max() - deck[:, 1].min() == pytest.approx(L.width_m)


def test_truax_dimensions_match_the_report():
    L = get_layout("truax")
    assert L.length_m == pytest.approx(108 * 0.3048, abs=0.05)
    assert L.width_m == pytest.approx(42 * 0.3048, abs=0.05)
    other = get_layout("long-skewed")
    assert other.skew_deg != 0 and other.length_m != L.length_m


# ------------------------------------------------------------------------------------------ truth, schedule, precedence


def test_schedule_is_table_5_4():
    sched = schedule_table()
    expected = {}
    for line in TABLE_5_4.strip().splitlines():
        name, *values = line.split("\t")
        expected[name.strip("'")] = [float(v) for v in values]
    got = sched.pivot(index="element", columns="date", values="planned_poc")
    assert list(got.columns) == list(DATES)
    assert {e: list(got.loc[e]) for e in got.index} == expected


def test_truth_schedule_and_precedence_are_consistent():
    truth = truth_table()
    assert len(truth) == len(ELEMENT_NAMES) * len(DATES)
    assert set(zip(truth["element"], truth["date"])) == {(e, d) for e in ELEMENT_NAMES for d in DATES}
    assert truth["true_poc"].between(0, 100).all()
    pairs = precedence_pairs()
    names = set(ELEMENT_NAMES)
    assert all(a in names and b in names and a != b for a, b in pairs)
    # acyclic: Kahn's algorithm consumes every node
    indeg = dict.fromkeys(names, 0)
    for _, b in pairs:
        indeg[b] += 1
    ready = [n for n, k in indeg.items() if k == 0]
    seen = 0
    while ready:
        n = ready.pop()
        seen += 1
        for a, b in pairs:
            if a == n:
                indeg[b] -= 1
                if indeg[b] == 0:
                    ready.append(b)
    assert seen == len(names)
    t = truth.pivot(index="element", columns="date", values="true_poc")
    s = schedule_table().pivot(index="element", columns="date", values="planned_poc")
    for table in (t, s):
        for a, b in pairs:
            for d in DATES:
                if table.loc[b, d] > 80:  # the method's rule (b): successor > 80 % -> predecessors 100 %
                    assert table.loc[a, d] == 100, (a, b, d)
    # progress never goes backwards, and the first date matches the site notes
    assert (t.diff(axis=1).fillna(0) >= 0).all().all()
    first = t[DATES[0]]
    assert first["Wingwall_NR"] == first["Wingwall_SR"] == first["Parapet_E"] == 100
    assert 30 <= first["Abutment_N"] <= 36 and first["Sidewalk"] == first["Parapet_W"] == 0
    assert t.loc["Deck", dt.date(2018, 7, 24)] == 100 and t.loc["Sidewalk", dt.date(2018, 8, 14)] == 100
    assert 0 < t.loc["Parapet_W", dt.date(2018, 8, 22)] < 100


# ------------------------------------------------------------------------------------------ project folder


def test_project_folder_matches_spec(project):
    assert (project / "project.toml").is_file()
    cfg = read_project_toml(project / "project.toml")
    assert cfg.name == "truax-creek-demo" and cfg.units == "m" and cfg.registration.coarse == "control-points"
    assert sorted(p.stem for p in (project / "design").glob("*.stl")) == sorted(ELEMENT_NAMES)
    assert all((project / "design" / f"{n}.stl").read_bytes()[:5] != b"solid" for n in ELEMENT_NAMES)  # binary
    headers = {
        "schedule.csv": "element,date,planned_poc",
        "precedence.csv": "predecessor,successor",
        "control_points.csv": "design_x,design_y,design_z,scan_x,scan_y,scan_z",
        "truth/truth.csv": "element,date,true_poc",
    }
    for name, header in headers.items():
        first = (project / name).read_text().splitlines()[0]
        assert first == header or first.startswith(header + ","), name
    scans = sorted(p.name for p in (project / "scans").iterdir())
    assert scans == [f"{D1}_pass1.las", f"{D1}_pass2.laz", f"{D1}_pass3.las", f"{D2}_pass1.las", f"{D2}_pass2.laz"]
    for name in ("truth/drift.csv", "truth/trajectories.csv", "truth/scenario.json"):
        assert (project / name).is_file()
    p = load_project(project)
    assert sorted(p.element_names) == sorted(ELEMENT_NAMES)
    assert [e.key for e in p.epochs] == [D1, D2]
    assert len(p.control_points.design) >= 5
    truth = pd.read_csv(project / "truth" / "truth.csv")
    assert set(zip(truth["element"], truth["date"])) == {(e, d) for e in ELEMENT_NAMES for d in (D1, D2)}


def test_scans_have_the_requested_points_and_no_labels(project):
    p = load_project(project)
    for epoch in p.epochs:
        n = sum(laspy.open(f).header.point_count for f in epoch.files)
        assert n == SMALL
        assert len(_hits(project, epoch.key)) == n
    with laspy.open(project / "scans" / f"{D1}_pass1.las") as f:
        assert f.header.creation_date == dt.date(2018, 6, 22)
        las = f.read()
    assert not np.any(las.classification)
    assert 496_000 < np.mean(las.x) < 499_000 and 4_942_000 < np.mean(las.y) < 4_945_000


# ------------------------------------------------------------------------------------------ determinism


def test_same_seed_gives_identical_files_and_another_seed_differs(project, tmp_path):
    again = generate_demo_project(tmp_path / "again", preset="test", dates=[D1, D2], points_per_epoch=SMALL)
    assert _hashes(again) == _hashes(project)
    # a subset of dates reproduces the same files for those dates
    single = generate_demo_project(tmp_path / "single", preset="test", dates=[D1], points_per_epoch=SMALL)
    a, b = _hashes(single), _hashes(project)
    assert all(a[k] == b[k] for k in a if k.startswith(("scans/", "design/", "truth/hits/")))
    other = generate_demo_project(tmp_path / "other", preset="test", seed=812, dates=[D1], points_per_epoch=SMALL)
    c = _hashes(other)
    scans = [k for k in c if k.startswith("scans/")]
    assert scans and all(c[k] != a[k] for k in scans)
    assert c["design/Deck.stl"] == a["design/Deck.stl"] and c["schedule.csv"] == a["schedule.csv"]


# ------------------------------------------------------------------------------------------ occlusion


def _in_design_frame(root: Path, date: str) -> np.ndarray:
    """The date's scan points (all passes, file order) mapped back by the simulator's true transform."""
    p = load_project(root)
    epoch = next(e for e in p.epochs if e.key == date)
    drift = pd.read_csv(root / "truth" / "drift.csv").set_index("date").loc[date]
    S = drift[[f"scan_{i}{j}" for i in range(4) for j in range(4)]].to_numpy(float).reshape(4, 4)
    return apply(invert(S), read_epoch(epoch, 1.0, np.zeros(3)))


def test_first_stage_wingwalls_show_their_tops_not_their_faces(project):
    """Complete from the first date and "occluded from view" (Table 5.1): backfill behind them, their outer
    faces turned away from the road - but the report's top-face method read them 100 % on 6/22 (Table 5.5),
    so their tops are in the open."""
    truth = pd.read_csv(project / "truth" / "truth.csv").set_index(["element", "date"])["true_poc"]
    L = get_layout("truax")
    points, cats = _in_design_frame(project, D1), _hits(project, D1)
    for name in ("Wingwall_NR", "Wingwall_SR"):
        assert truth[(name, D1)] == 100
        mine = points[cats == CATEGORY_CODES[name]]
        assert len(mine) > 30, name
        assert np.mean(mine[:, 2] > L.wingwall_top_z - 0.12) > 0.9, name  # seen from above, on the top face
    after = _hits(project, D2)
    # on 7/13 the first lift of Wingwall_SL stands inside its formwork: built, unseen; the forms are seen
    assert truth[("Wingwall_SL", D2)] > 0 and np.count_nonzero(after == CATEGORY_CODES["Wingwall_SL"]) == 0
    assert np.count_nonzero(after == CATEGORY_CODES["formwork"]) > 1000


def test_abutment_tops_are_seen_at_grade_beside_the_end_panels(project):
    """The report's method read the abutments' built east halves 31-35 % on the first dates (Table 5.5) from
    their top face alone: the backwalls' tops lie at the road grade between the deck ends and the end panels."""
    L = get_layout("truax")
    points, cats = _in_design_frame(project, D1), _hits(project, D1)
    for name in ("Abutment_N", "Abutment_S"):
        mine = points[cats == CATEGORY_CODES[name]]
        top = mine[np.abs(mine[:, 2]) < 0.1]
        assert len(top) > 50, name
        assert top[:, 1].max() < 0.36 * L.width_m  # only the east half (the stage joint at 33-35 %)


def test_nothing_stands_at_the_unbuilt_end_panels_top_level(project):
    """Table 5.5 reads the end panels 36 / 35 % on every date before they were cast, with the top-face method:
    nothing was at their top level beside their west halves - the southbound approach was being rebuilt, and
    the footprints were cut below (6/22) or graded to (7/13) the slabs' bottom face (the overlap of Fig. 6.2)."""
    L = get_layout("truax")
    truth = pd.read_csv(project / "truth" / "truth.csv").set_index(["element", "date"])["true_poc"]
    clutter = [CATEGORY_CODES[c] for c in ("road", "fill", "terrain", "formwork", "railing")]
    for date in (D1, D2):
        points, cats = _in_design_frame(project, date), _hits(project, date)
        xi = L.xi(points[:, 0], points[:, 1])
        for north, name in ((False, "BridgeEndPanel_S"), (True, "BridgeEndPanel_N")):
            lo, hi = L.end_panel_xi(north)
            joint = truth[(name, date)] / 100 * L.width_m
            beside = (xi > lo - 0.3) & (xi < hi + 0.3) & (points[:, 1] > joint + 0.3) & (points[:, 1] < L.width_m + 0.3)
            at_top = beside & (points[:, 2] > -0.12) & np.isin(cats, clutter)
            assert np.count_nonzero(beside) > 200, (date, name)
            assert np.count_nonzero(at_top) < 0.01 * np.count_nonzero(beside), (date, name)


def test_stage_two_abutment_forms_stop_at_the_bearing_seat(project):
    """On 7/13 the abutments' west halves are formed to the bearing seat; their backwalls are formed and cast
    after the beams are set (7/24), so no forms stand at the grade, beside the deck ends and end panels."""
    L = get_layout("truax")
    points, cats = _in_design_frame(project, D2), _hits(project, D2)
    forms = points[cats == CATEGORY_CODES["formwork"]]
    xi, y = L.xi(forms[:, 0], forms[:, 1]), forms[:, 1]
    south = (xi > -L.abutment_back - 0.1) & (xi < L.abutment_seat + 0.1)
    north = (xi > L.length_m - L.abutment_seat - 0.1) & (xi < L.length_m + L.abutment_back + 0.1)
    near_abutments = (south | north) & (y < L.width_m)  # not the wingwalls' forms beyond the deck edge
    assert np.count_nonzero(near_abutments) > 50
    assert forms[near_abutments, 2].max() < -L.deck_thickness + 0.15


def test_parapet_forms_follow_the_report(tmp_path):
    """8/14: the first Parapet_W forms (read 3 % by the report); 8/22: forms beyond the cast 60 % on the next
    stretch only (read 70 %)."""
    L = get_layout("truax")
    for date, reach in (("2018-08-14", 0.04), ("2018-08-22", 0.72)):
        scene = build_scene(L, site_state(date))
        forms = next(m for m in scene.meshes if m.category == "formwork")
        assert forms.vertices[:, 0].max() < reach * L.length_m + 0.2, date
    assert site_state("2018-08-22").built["Parapet_W"] == pytest.approx(0.6)


def test_parked_vehicle_hides_the_wingwall_behind_it():
    L = get_layout("truax")
    state = site_state("2018-07-24")
    assert state.vehicle is not None
    cfg = ScannerConfig(azimuth_steps=60)
    trajectories = date_trajectories(L, state, 2, cfg, np.random.default_rng(1))
    counts = []
    for s in (state, dataclasses.replace(state, vehicle=None)):
        rays = RayScene(build_scene(L, s))
        cats = np.concatenate([simulate_pass(rays, t, cfg, np.random.default_rng(5))[1] for t, _ in trajectories])
        counts.append(np.count_nonzero(cats == CATEGORY_CODES["Wingwall_SL"]))
    with_vehicle, without = counts
    assert without > 100 and with_vehicle < 0.6 * without


# ------------------------------------------------------------------------------------------ drift


def _point_triangle_distance(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Exact distance (N,) from points to the nearest of triangles (M, 3, 3): the plane where the point
    projects inside a triangle, else the nearest edge (float64; open3d's float32 query is too coarse on
    long thin triangles)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    best = np.full(len(points), np.inf)
    for k in range(len(tri)):
        rel = points - a[k]
        h = rel @ n[k]
        q = points - h[:, None] * n[k]
        inside = np.ones(len(points), dtype=bool)
        for u, v in ((a[k], b[k]), (b[k], c[k]), (c[k], a[k])):
            inside &= np.cross(v - u, q - u) @ n[k] >= -1e-12
        d = np.where(inside, np.abs(h), np.inf)
        for u, v in ((a[k], b[k]), (b[k], c[k]), (c[k], a[k])):
            e = v - u
            t = np.clip(((points - u) @ e) / (e @ e), 0, 1)
            d = np.minimum(d, np.linalg.norm(points - (u + t[:, None] * e), axis=1))
        best = np.minimum(best, d)
    return best


def _distance_to_built(date: str, points: np.ndarray) -> np.ndarray:
    scene = build_scene(get_layout("truax"), site_state(date))
    tri = np.vstack([m.vertices[m.faces] for m in scene.meshes if m.category in ELEMENT_NAMES])
    return _point_triangle_distance(points, tri)


def test_drift_is_applied_and_recoverable(tmp_path):
    root = generate_demo_project(tmp_path / "nonoise", preset="test", dates=[D2], points_per_epoch=60_000, noise=0.0)
    p = load_project(root)
    scan = read_epoch(p.epochs[0], 1.0, np.zeros(3))
    cats = _hits(root, D2)
    on_elements = np.isin(cats, [CATEGORY_CODES[n] for n in ELEMENT_NAMES])
    assert on_elements.sum() > 5000
    drift = pd.read_csv(root / "truth" / "drift.csv").iloc[0]
    S = drift[[f"scan_{i}{j}" for i in range(4) for j in range(4)]].to_numpy(float).reshape(4, 4)
    D = drift[[f"drift_{i}{j}" for i in range(4) for j in range(4)]].to_numpy(float).reshape(4, 4)
    G = np.array(json.loads((root / "truth" / "scenario.json").read_text())["georef"]["design_to_scan"])
    np.testing.assert_allclose(S, G @ D, atol=1e-9)
    assert np.linalg.norm(D[:3, 3]) > 0.01 and abs(drift["yaw_deg"]) > 0.01

    recovered = apply(invert(D) @ invert(G), scan[on_elements])
    ignored = apply(invert(G), scan[on_elements])
    d_rec = _distance_to_built(D2, recovered)
    d_ign = _distance_to_built(D2, ignored)
    assert np.quantile(d_rec, 0.99) < 0.003  # on the design faces (1 mm LAS precision, float32 ray casting)
    assert np.median(d_ign) > 0.008  # off by the drift
    # ... by the drift's own amount: the displacement D p - p, projected on the surface, predicts it
    shift = np.linalg.norm(apply(D, recovered) - recovered, axis=1)
    assert np.median(d_ign) <= np.median(shift) + 0.002
    assert np.quantile(d_ign, 0.9) > 0.3 * np.median(shift)

    # control points are true world coordinates (no drift): coarse registration leaves the drift
    cp = pd.read_csv(root / "control_points.csv")
    back = apply(invert(G), cp[["scan_x", "scan_y", "scan_z"]].to_numpy())
    err = np.linalg.norm(back - cp[["design_x", "design_y", "design_z"]].to_numpy(), axis=1)
    assert err.max() < 0.025


def test_trajectories_are_recorded(project):
    traj = pd.read_csv(project / "truth" / "trajectories.csv")
    assert set(traj["date"]) == {D1, D2}
    assert sorted(set(zip(traj["date"], traj["pass"]))) == [(D1, 1), (D1, 2), (D1, 3), (D2, 1), (D2, 2)]
    assert np.allclose(traj["z"], 2.0)  # sensor 2 m above the road
    L = get_layout("truax")
    assert traj["x"].min() < -L.end_panel_length - 10 and traj["x"].max() > L.length_m + L.end_panel_length + 10
    assert traj["y"].between(0.45, L.width_m / 2).all()  # the northbound lane, adjacent to the works
    assert traj["scan_x"].between(496_000, 499_000).all()


def test_presets_and_bad_arguments(tmp_path):
    assert PRESETS["test"] < PRESETS["report"] and 400_000 <= PRESETS["test"] <= 600_000
    assert 3_000_000 <= PRESETS["report"] <= 6_000_000
    with pytest.raises(ValueError, match="2018-06-23 is not a scan date"):
        generate_demo_project(tmp_path / "x", dates=["2018-06-23"])
    with pytest.raises(ValueError, match="unknown layout 'nope'"):
        generate_demo_project(tmp_path / "y", layout="nope")
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        generate_demo_project(tmp_path / "busy", dates=[D1], points_per_epoch=5000)
    assert (tmp_path / "busy" / "keep.txt").read_text() == "mine"


def test_other_layout_makes_a_loadable_project(tmp_path):
    root = generate_demo_project(
        tmp_path / "skewed", layout="long-skewed", dates=["2018-08-22"], points_per_epoch=40_000, passes=2
    )
    p = load_project(root)
    assert p.config.name == "long-skewed-demo"
    assert sorted(p.element_names) == sorted(ELEMENT_NAMES)
    cats = _hits(root, "2018-08-22")
    assert len(cats) == 40_000
    for name in ("Deck", "Parapet_W", "Sidewalk"):  # built (Parapet_W partly) and seen
        assert np.count_nonzero(cats == CATEGORY_CODES[name]) > 100, name
    assert np.count_nonzero(cats == CATEGORY_CODES["formwork"]) > 100  # forms on the rest of Parapet_W
