"""Which nearest-neighbour library, measured on the method's own queries (docs/performance.md, "Library choice").

    .venv/bin/python benchmarks/nn_libraries.py [--points 6] [--workdir /tmp/progress_pipeline_bench]

On the demo epoch of N M points (the benchmark's workload), after cropping and the default method's
registration, three query shapes the pipeline runs:

    knn12    the scan's 12 nearest scan points of each scan point near the design (local normals)
    near1    each scan point's nearest design point within 7 cm (support, segmentation)
    icp1     each matched virtual point's nearest subsampled scan point, unbounded (spr811's ICP iteration)

for scipy cKDTree (workers=-1), pykdtree, small_gicp and open3d's core NearestNeighborSearch, each with the
queries in scan order and in Morton order. Build and query times, seconds; best of ``--repeat``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from progress_pipeline import stages as P
from progress_pipeline.io.project import load_project
from progress_pipeline.method import build_method
from progress_pipeline.method.neighbours import morton_order
from progress_pipeline.method.transforms import apply
from progress_pipeline.tools.bench import workload


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def libraries():
    from scipy.spatial import cKDTree

    libs = {
        "scipy cKDTree": (
            lambda pts: cKDTree(pts, balanced_tree=False, compact_nodes=False),
            lambda t, q, k, b: t.query(q, k=k, distance_upper_bound=np.inf if b is None else b, workers=-1),
        )
    }
    try:
        from pykdtree.kdtree import KDTree

        libs["pykdtree"] = (lambda pts: KDTree(pts), lambda t, q, k, b: t.query(q, k=k, distance_upper_bound=b))
    except ImportError:
        pass
    try:
        import small_gicp

        def sg_query(t, q, k, b):
            if k == 1:
                return t.batch_nearest_neighbor_search(q, num_threads=2)
            return t.batch_knn_search(q, k, num_threads=2)

        libs["small_gicp"] = (lambda pts: small_gicp.KdTree(pts, num_threads=2), sg_query)
    except ImportError:
        pass
    try:
        import open3d as o3d

        def o3d_build(pts):
            nns = o3d.core.nns.NearestNeighborSearch(o3d.core.Tensor(pts))
            nns.knn_index()
            return nns

        libs["open3d nns"] = (o3d_build, lambda t, q, k, b: t.knn_search(o3d.core.Tensor(q), k))
    except ImportError:
        pass
    return libs


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=float, default=6, help="million points per epoch (default 6)")
    parser.add_argument("--workdir", default="/tmp/progress_pipeline_bench")
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument(
        "--skip", default="small_gicp:near1", help="comma-separated 'library:shape' pairs to skip (slow ones)"
    )
    args = parser.parse_args(argv)
    project = load_project(workload(Path(args.workdir), args.points))
    virtual = P.virtual_cloud(project.elements, project.config)
    coarse = P.coarse_registration(
        project.config, project.control_points, project.epochs, project.scan_origin, virtual, project.root / "scans"
    )
    as_built = P.ingest(project.epochs[0], project.config, project.scan_origin, P.scan_box(virtual, coarse))
    scan = as_built.points
    reg = P.register(build_method(project.config), virtual, as_built, coarse)
    in_design = apply(np.linalg.inv(reg.transform), scan)
    # the three workloads
    from scipy.spatial import cKDTree

    d, _ = cKDTree(virtual.points).query(in_design, distance_upper_bound=0.07, workers=-1)
    near = in_design[np.isfinite(d)]
    moved = apply(coarse.transform, virtual.points)
    d, j = cKDTree(scan).query(moved, distance_upper_bound=0.07, workers=-1)
    hit = np.isfinite(d)
    icp_moving, icp_fixed = moved[hit], scan[np.unique(j[hit])]
    shapes = {
        "knn12": (in_design, near, 12, None),
        "near1": (virtual.points, in_design, 1, 0.07),
        "icp1": (icp_fixed, icp_moving, 1, None),
    }
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    print(f"{args.points:g} M epoch: {len(scan):,} cropped scan points, {len(virtual.points):,} virtual points")
    for shape, (data, queries, k, bound) in shapes.items():
        print(f"\n{shape}: tree over {len(data):,} points, {len(queries):,} queries, k={k}, bound={bound}")
        print(f"{'library':16}{'build':>8}{'scan order':>12}{'Morton':>9}")
        orders = {"scan order": queries, "Morton": queries[morton_order(queries)]}
        for name, (build, query) in libraries().items():
            if f"{name}:{shape}" in skip or (bound is not None and name == "open3d nns"):
                print(f"{name:16}{'skipped':>8}")
                continue
            tb, tree = best(lambda: build(data), 1)
            cells = [f"{tb:8.2f}"]
            for label, q in orders.items():
                tq, _ = best(lambda: query(tree, q, k, bound), args.repeat)
                cells.append(f"{tq:{12 if label == 'scan order' else 9}.2f}")
            print(f"{name:16}" + "".join(cells), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
