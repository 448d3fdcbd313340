"""Telling metres from feet in data that carry no CRS (the check of ``units``; thresholds in
``config.UnitsCheckConfig``, why each: ``docs/reliability.md``, "Units").

Geometry alone is scale-free: a project read 3.28x too large or too small is self-consistent (design, scans and
control points all scale together). Two kinds of evidence still tell:

- **Scanner noise** is a physical constant: a mobile lidar's planar-fit noise is millimetres to a couple of
  centimetres in metres. Measured over small neighbourhoods (the flattest quantile of them), a scan read in the
  wrong unit shows a noise no scanner has, while the other reading shows a plausible one. Only the tails decide: a
  scan whose noise is plausible in both readings passes (say so, don't guess).
- **Control points** pair design and scan coordinates: their spreads about the centroids agree under a rigid
  transform, whatever the unit. A ratio of 3.281 (or 0.3048) means the two sides are in different units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import UNIT_TO_METRES, UnitsCheckConfig
from .neighbours import Tree

FOOT = UNIT_TO_METRES["ft"]
METRE_UNITS, FOOT_UNITS = ("m",), ("ft", "us-ft")


def planar_noise(points: np.ndarray, cfg: UnitsCheckConfig) -> tuple[float, int]:
    """(noise, neighbourhoods judged): the ``noise_quantile`` of the plane-fit residual sigma
    (square root of the smallest eigenvalue of the covariance) of ``noise_neighbourhoods`` neighbourhoods of
    ``noise_neighbours`` points each, over at most ``noise_points`` points (every k-th: the scan pattern kept).

    Nearest-neighbour sets, not a grid: they are the same points in whatever unit the coordinates are read (so
    the noise scales exactly with the unit), and they shrink where the scan is dense, so the surfaces' own shape
    (edges, curvature, terrain roughness) stays out of the fits there. A neighbourhood counts when it spreads
    over a surface (the middle eigenvalue's sigma at least ``noise_min_spread`` times its radius: not one scan
    line) and is thin across it (the smallest sigma at most ``noise_flatness`` times the middle one: not foliage,
    a blob of noise or a corner). NaN and 0 when none qualifies."""
    neighbours = cfg.noise_neighbours
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[:: max(1, len(pts) // cfg.noise_points)]
    if len(pts) < 2 * neighbours:
        return float("nan"), 0
    pts = pts - pts.mean(axis=0)  # small numbers: exact second moments
    seeds = np.linspace(0, len(pts) - 1, min(cfg.noise_neighbourhoods, len(pts))).astype(np.intp)
    distance, index = Tree(pts).query(pts[seeds], k=neighbours)
    near = pts[index]
    near -= near.mean(axis=1, keepdims=True)
    cov = np.einsum("mki,mkj->mij", near, near) / neighbours
    sigma = np.sqrt(np.clip(np.linalg.eigvalsh(cov), 0.0, None))  # ascending: across, along, along
    radius = distance[:, -1]
    surface = (sigma[:, 1] >= cfg.noise_min_spread * radius) & (sigma[:, 0] <= cfg.noise_flatness * sigma[:, 1])
    if not surface.any():
        return float("nan"), 0
    return float(np.quantile(sigma[surface, 0], cfg.noise_quantile)), int(surface.sum())


@dataclass(frozen=True)
class UnitsEvidence:
    """What the scan's noise says: the noise (m) read in the project's units, the neighbourhoods it was judged on,
    and when the units look wrong, the likely unit ("m" or "ft") and the noise read in it."""

    noise: float
    neighbourhoods: int
    likely: str | None = None
    noise_as_likely: float | None = None

    @property
    def figures(self) -> dict:
        return {"scan_noise_m": self.noise, "scan_noise_neighbourhoods": self.neighbourhoods}


def noise_evidence(points: np.ndarray, units: str, cfg: UnitsCheckConfig) -> UnitsEvidence:
    """Judge ``points`` (metres as read with ``units``) by their planar-fit noise: ``likely`` is set only when the
    noise is implausible in ``units`` (outside [noise_min, noise_max]) and plausible read in the other family's
    unit (the same neighbourhoods: the noise times the ratio of the units)."""
    sigma, neighbourhoods = planar_noise(points, cfg)
    evidence = UnitsEvidence(sigma, neighbourhoods)
    if not cfg.evidence or neighbourhoods < cfg.noise_min_neighbourhoods or not np.isfinite(sigma):
        return evidence
    if units in METRE_UNITS and sigma > cfg.noise_max:
        other, alt = "ft", sigma * FOOT  # the file's numbers are feet: metres = numbers * 0.3048
    elif units in FOOT_UNITS and sigma < cfg.noise_min:
        other, alt = "m", sigma / UNIT_TO_METRES[units]
    else:
        return evidence
    if cfg.noise_min <= alt <= cfg.noise_max:
        return UnitsEvidence(sigma, neighbourhoods, other, alt)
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
