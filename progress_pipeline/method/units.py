"""Telling metres from feet in data that carry no CRS (the check of ``units``; thresholds in
``config.UnitsCheckConfig``, why each: ``docs/reliability.md``, "Units").

Geometry alone is scale-free: a project read 3.28x too large or too small is self-consistent (design, scans and
control points all scale together). Two kinds of evidence still tell:

- **Scanner noise** is a physical constant: a mobile lidar's planar-fit noise is millimetres to a couple of
  centimetres in metres. Measured over small cells (the flattest quantile of them), a scan read in the wrong unit
  shows a noise no scanner has, while the other reading shows a plausible one. Only the tails decide: a scan whose
  noise is plausible in both readings passes (say so, don't guess).
- **Control points** pair design and scan coordinates: their spreads about the centroids agree under a rigid
  transform, whatever the unit. A ratio of 3.281 (or 0.3048) means the two sides are in different units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import UNIT_TO_METRES, UnitsCheckConfig

FOOT = UNIT_TO_METRES["ft"]
METRE_UNITS, FOOT_UNITS = ("m",), ("ft", "us-ft")


def _cells(pts: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(cell of each point, points per cell, each point's integer cell corner)."""
    ij = np.floor((pts - pts.min(axis=0)) / cell).astype(np.int64)
    dims = ij.max(axis=0) + 1
    keys = (ij[:, 0] * dims[1] + ij[:, 1]) * dims[2] + ij[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return inverse.ravel(), counts, ij


def planar_noise(points: np.ndarray, cell_points: int, quantile: float, max_points: int) -> tuple[float, int, float]:
    """(noise, cells, cell edge): the ``quantile`` of the cells' plane-fit residual sigma (square root of the
    smallest eigenvalue of each cell's covariance) over at most ``max_points`` points (every k-th: the scan
    pattern kept). The cell edge is sized from the data so that the median occupied cell holds ``cell_points``
    points: the same cells in whatever unit the coordinates are read, so the noise scales exactly with the unit.
    Cells with at least half that many points whose points spread over a surface (the middle eigenvalue's sigma
    at least cell / 6, not one scan line) count. NaN and 0 cells when none qualifies."""
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[:: max(1, len(pts) // max_points)]
    extent = np.sort(np.ptp(pts, axis=0))[::-1] if len(pts) else np.zeros(3)
    if len(pts) < 2 * cell_points or extent[1] <= 0:
        return float("nan"), 0, float("nan")
    cell = float(np.sqrt(extent[0] * extent[1] * cell_points / len(pts)))  # points spread over the plan box
    for _ in range(2):  # ... then sized on the occupied cells (a surface: points per cell ~ edge squared)
        _, counts, _ = _cells(pts, cell)
        cell *= float(np.sqrt(cell_points / max(np.median(counts), 1.0)))
    inverse, counts, ij = _cells(pts, cell)
    local = pts - pts.min(axis=0) - ij * cell  # within the cell: small numbers, exact second moments
    k = len(counts)
    keep = counts >= max(3, cell_points // 2)
    n = counts[keep][:, None]
    means = np.column_stack([np.bincount(inverse, local[:, a], k)[keep] for a in range(3)]) / n
    cov = np.empty((int(keep.sum()), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            m = np.bincount(inverse, local[:, a] * local[:, b], k)[keep] / n[:, 0]
            cov[:, a, b] = cov[:, b, a] = m - means[:, a] * means[:, b]
    eig = np.clip(np.linalg.eigvalsh(cov), 0.0, None) if len(cov) else np.zeros((0, 3))
    surface = np.sqrt(eig[:, 1]) >= cell / 6
    sigma = np.sqrt(eig[surface, 0])
    if len(sigma) == 0:
        return float("nan"), 0, cell
    return float(np.quantile(sigma, quantile)), int(len(sigma)), cell


@dataclass(frozen=True)
class UnitsEvidence:
    """What the scan's noise says: the noise (m) read in the project's units, the cells it was judged on, and when
    the units look wrong, the likely unit ("m" or "ft") and the noise read in it."""

    noise: float
    cells: int
    likely: str | None = None
    noise_as_likely: float | None = None

    @property
    def figures(self) -> dict:
        return {"scan_noise_m": self.noise, "scan_noise_cells": self.cells}


def noise_evidence(points: np.ndarray, units: str, cfg: UnitsCheckConfig) -> UnitsEvidence:
    """Judge ``points`` (metres as read with ``units``) by their planar-fit noise: ``likely`` is set only when the
    noise is implausible in ``units`` (outside [noise_min, noise_max]) and plausible read in the other family's
    unit (the same cells: the noise times the ratio of the units)."""
    sigma, cells, _ = planar_noise(points, cfg.noise_cell_points, cfg.noise_quantile, cfg.noise_points)
    evidence = UnitsEvidence(sigma, cells)
    if not cfg.evidence or cells < cfg.noise_min_cells or not np.isfinite(sigma):
        return evidence
    if units in METRE_UNITS and sigma > cfg.noise_max:
        other, alt = "ft", sigma * FOOT  # the file's numbers are feet: metres = numbers * 0.3048
    elif units in FOOT_UNITS and sigma < cfg.noise_min:
        other, alt = "m", sigma / UNIT_TO_METRES[units]
    else:
        return evidence
    if cfg.noise_min <= alt <= cfg.noise_max:
        return UnitsEvidence(sigma, cells, other, alt)
    return evidence


def control_point_scale(design: np.ndarray, scan: np.ndarray) -> float:
    """The scan points' RMS spread about their centroid over the design points' (1 under any rigid transform)."""
    design, scan = np.asarray(design, dtype=np.float64), np.asarray(scan, dtype=np.float64)
    spread_design = np.sqrt(np.mean(np.sum((design - design.mean(axis=0)) ** 2, axis=1)))
    spread_scan = np.sqrt(np.mean(np.sum((scan - scan.mean(axis=0)) ** 2, axis=1)))
    return float(spread_scan / spread_design) if spread_design > 0 else float("nan")


def mixed_units(ratio: float, tolerance: float) -> str | None:
    """ "scans-ft" when the scan side spreads 1/0.3048 times the design (scans in feet, design in metres),
    "scans-m" for the reverse, None when the ratio is neither (within ``tolerance``, relative)."""
    if abs(ratio * FOOT - 1.0) <= tolerance:
        return "scans-ft"
    if abs(ratio / FOOT - 1.0) <= tolerance:
        return "scans-m"
    return None
