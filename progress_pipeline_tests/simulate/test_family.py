"""The bridge family generator (progress_pipeline.simulate.family): designs, sequences, truth, project folders."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import trimesh

from progress_pipeline.io import load_project, read_epoch
from progress_pipeline.simulate.family import CATEGORIES, DEV_SEEDS, HELDOUT_SEEDS, family_site, write_project
from progress_pipeline.simulate.family.design import design_bridge
from progress_pipeline.simulate.family.params import draw_params
from progress_pipeline.simulate.family.site import build_site_scene
from progress_pipeline.simulate.family.truth import category, precedence_table, schedule_table
from progress_pipeline.tools.evaluation import true_transforms

SMALL = 25_000  # points per epoch in these tests


def _hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


# ------------------------------------------------------------------------------------------ design


@pytest.mark.parametrize("seed", list(range(30)))
def test_design_meshes_are_closed_outward_and_named(seed):
    design = design_bridge(draw_params(seed))
    p = design.params
    names = set(design.elements)
    assert {f"Abutment_{e}" for e in design.end_letters} <= names
    assert {f"Deck_Span_{k}" for k in range(1, len(p.spans) + 1)} <= names
    assert {f"Pier_{k}" for k in range(1, len(p.spans))} <= names
    assert (p.superstructure == "girders") == any(n.startswith("Girders_Span_") for n in names)
    assert (p.wingwalls != "none") == any(n.startswith("Wingwall_") for n in names)
    assert {f"Parapet_{s}" for s in p.parapets} | {f"Sidewalk_{s}" for s in p.sidewalks} <= names
    for el in design.elements.values():
        mesh = trimesh.Trimesh(*el.mesh, process=True)
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, el.name
        parts = sum(trimesh.Trimesh(*part.mesh()).volume for part in el.parts)
        assert mesh.volume == pytest.approx(parts, rel=1e-6), el.name  # the export is the union of the pieces


def test_the_draw_spans_the_distribution():
    params = [draw_params(seed) for seed in range(60)]
    assert {len(p.spans) for p in params} == {1, 2, 3, 4}
    assert {p.superstructure for p in params} == {"slab", "girders"}
    assert {p.abutment for p in params} == {"seat", "cantilever", "stub"}
    assert {p.wingwalls for p in params} == {"flared", "parallel", "none"}
    assert {p.pier for p in params} == {"bent", "wall"}
    assert {p.units for p in params} == {"m", "ft", "us-ft"} and {p.coarse for p in params} == {
        "control-points",
        "none",
    }
    assert {p.crs for p in params} == {"local", "state-plane", "utm"} and {p.staged for p in params} == {True, False}
    assert all(0 <= p.skew_deg <= 45 and 0.02 <= p.noise <= 0.06 and 5 <= p.n_dates <= 8 for p in params)
    assert max(p.skew_deg for p in params) > 35 and max(p.length for p in params) <= 80.0 + 1e-9


# ------------------------------------------------------------------------------------------ sequence and truth


@pytest.mark.parametrize("seed", list(DEV_SEEDS[:6]))
def test_truth_schedule_and_precedence_agree_with_rule_b(seed):
    site = family_site(seed)
    seq = site.sequence
    pairs = list(precedence_table(seq).itertuples(index=False, name=None))
    assert pairs, "a bridge has precedence"
    built = pd.DataFrame({s.key: s.built for s in site.states})
    planned = schedule_table(site.design, seq).pivot(index="element", columns="date", values="planned_poc")
    assert ((built.diff(axis=1).fillna(0) >= 0).all()).all()  # never goes backwards
    for a, b in pairs:
        for d in built.columns:
            if built.loc[b, d] > 0.8:  # the method's rule (b): successor > 80 % -> predecessors 100 %
                assert built.loc[a, d] == 1.0, (a, b, d)
            if planned.loc[b, d] > 80:
                assert planned.loc[a, d] == 100, (a, b, d)
    # the schedule is plausibly off the truth by delays (over both sets: mean 10.8 points, 84 % of cells within 5)
    diff = (planned - 100 * built[planned.columns]).abs()
    assert float(diff.to_numpy().mean()) < 25


def test_every_category_occurs_and_each_cell_has_one(tmp_path):
    seen = set()
    for seed in (102,):
        site = family_site(seed)
        for state in site.states:
            for name in site.design.elements:
                seen.add(category(site.design, site.sequence, state, name, screened_share=0.5))
    assert seen == set(CATEGORIES) - {"complete"}  # a screened share of 0.5 makes every complete cell screened
    assert not set(DEV_SEEDS) & set(HELDOUT_SEEDS) and len(DEV_SEEDS) >= 12 and len(HELDOUT_SEEDS) >= 12


# ------------------------------------------------------------------------------------------ project folders


def test_same_seed_gives_identical_files_and_another_seed_differs(tmp_path):
    a = write_project(tmp_path / "a", family_site(103), points_per_epoch=SMALL, dates=[0, 2])
    b = write_project(tmp_path / "b", family_site(103), points_per_epoch=SMALL, dates=[0, 2])
    assert _hashes(a) == _hashes(b)
    # a subset of the dates reproduces those dates' files
    single = _hashes(write_project(tmp_path / "single", family_site(103), points_per_epoch=SMALL, dates=[2]))
    full = _hashes(a)
    assert all(full[k] == v for k, v in single.items() if k.startswith(("scans/", "design/", "truth/hits/")))
    c = _hashes(write_project(tmp_path / "c", family_site(104), points_per_epoch=SMALL, dates=[0]))
    assert not set(c.values()) & {v for k, v in full.items() if k.startswith("scans/")}


VARIANTS = [  # units, coordinates, coarse registration
    ("m", "utm", "control-points"),
    ("ft", "state-plane", "control-points"),
    ("us-ft", "state-plane", "none"),
    ("m", "local", "none"),
]
ORIGINS = {"utm": (512_345.6, 4_987_654.3, 250.0), "state-plane": (2_400_123.4, 210_987.6, 300.0)}
ORIGINS["local"] = (2_345.0, 6_789.0, 120.0)


def _variant_project(tmp_path: Path, units: str, crs: str, coarse: str):
    site = family_site(
        109, units=units, crs=crs, coarse=coarse, origin=ORIGINS[crs], noise=0.0, outlier_share=0.0, noisy_pass=False
    )
    return site, write_project(tmp_path / f"{units}-{coarse}", site, points_per_epoch=SMALL, dates=[1])


def _point_triangle_distance(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Exact distance (N,) from points to the nearest of triangles (M, 3, 3), float64."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    best = np.full(len(points), np.inf)
    for k in range(len(tri)):
        h = (points - a[k]) @ n[k]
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


@pytest.mark.parametrize(("units", "crs", "coarse"), VARIANTS)
def test_project_loads_and_the_true_transform_puts_the_design_on_the_scanned_concrete(tmp_path, units, crs, coarse):
    site, root = _variant_project(tmp_path, units, crs, coarse)
    project = load_project(root)
    assert project.config.units == units and project.config.registration.coarse == coarse
    assert sorted(project.element_names) == sorted(site.design.elements)
    assert (project.control_points is not None) == (coarse == "control-points")
    scenario = json.loads((root / "truth" / "scenario.json").read_text())
    files = sorted((root / "scans").iterdir())
    assert {f.suffix for f in files} <= {".las", ".laz"} and len(files) >= 1
    # the scan files hold the CRS's magnitudes, in the project's units
    scale = {"m": 1.0, "ft": 0.3048, "us-ft": 1200 / 3937}[units]
    scan = read_epoch(project.epochs[0], scale, np.zeros(3))
    assert np.allclose(np.median(scan[:, :2], axis=0), np.asarray(ORIGINS[crs][:2]), atol=200.0)
    # design files: local (control points) or in the scans' CRS (none), read back in metres
    lo = np.min([e.vertices.min(axis=0) for e in project.elements], axis=0) + project.design_origin
    assert (np.abs(lo[:2] - np.asarray(ORIGINS[crs][:2])) < 200).all() == (coarse == "none")

    # the points that hit concrete, moved by the inverse of the true transform, lie on the as-built solids
    date = project.epochs[0].key
    hits = np.concatenate([np.load(root / "truth" / "hits" / f"{f.stem}.npy") for f in files])
    codes = {int(k): v for k, v in scenario["categories"].items()}
    on = np.isin(hits, [c for c, name in codes.items() if name in site.design.elements])
    assert on.sum() > 500
    scan_local = read_epoch(project.epochs[0], scale, project.scan_origin)[on]
    T = true_transforms(project)[date]
    design_local = (scan_local - T[:3, 3]) @ T[:3, :3]  # inverse of a rigid transform
    state = site.states[1]
    scene = build_site_scene(site.design, site.sequence, state, site.plants)
    tri = np.vstack([m.vertices[m.faces] for m in scene.meshes if m.category in site.design.elements])
    # local design frame -> the loaded design frame (files' frame in metres, minus the design origin)
    M = np.array(scenario["georef"]["design_to_scan"]) if coarse == "none" else np.eye(4)
    M[:3, 3] -= project.design_origin
    tri = tri @ M[:3, :3].T + M[:3, 3]
    step = max(1, len(design_local) // 800)
    d = _point_triangle_distance(design_local[::step], tri)
    assert np.quantile(d, 0.99) < 0.004  # on the faces (1 mm LAS steps, float32 ray casting)
    # ... and had the date's drift been left out, they would not be
    drift = pd.read_csv(root / "truth" / "drift.csv")
    D = drift[[f"drift_{i}{j}" for i in range(4) for j in range(4)]].to_numpy(float).reshape(4, 4)
    T0 = T @ M @ np.linalg.inv(D) @ np.linalg.inv(M)
    undrifted = (scan_local - T0[:3, 3]) @ T0[:3, :3]
    assert np.median(_point_triangle_distance(undrifted[::step], tri)) > 0.004


def test_truth_files_hold_a_category_per_cell(tmp_path):
    root = write_project(tmp_path / "p", family_site(112), points_per_epoch=SMALL, dates=[0, 3])
    truth = pd.read_csv(root / "truth" / "truth.csv")
    assert list(truth.columns[:3]) == ["element", "date", "true_poc"]
    assert set(truth["category"]) <= set(CATEGORIES)
    assert len(truth) == 2 * len(family_site(112).design.elements)
    assert truth["screened_share"].dropna().between(0, 1).all()
    for name in ("schedule.csv", "precedence.csv", "project.toml", "truth/drift.csv", "truth/trajectories.csv"):
        assert (root / name).is_file(), name
    points = sum(int(p["points"]) for p in json.loads((root / "truth" / "scenario.json").read_text())["passes"])
    assert points == 2 * SMALL
