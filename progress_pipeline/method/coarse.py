"""Step 2: coarse registration by absolute orientation from picked point pairs (Horn 1987; the appendix's absor).
Without control points (coarse = "auto"), ``auto_registration`` finds the transform from the scans.

As-built is fixed; the virtual cloud moves: the transform maps design coordinates onto scan coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import RegistrationError
from .transforms import apply, from_rotation_translation


@dataclass(frozen=True)
class CoarseRegistration:
    transform: np.ndarray  # 4x4, design -> scan
    residuals: np.ndarray  # (N,) metres, per control-point pair after the fit
    figures: dict = field(default_factory=dict)  # quality figures of an automatic registration (coarse = auto)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(np.mean(self.residuals**2)))


def absolute_orientation(design: np.ndarray, scan: np.ndarray) -> CoarseRegistration:
    """Rigid transform (no scale) minimising sum |R d + t - s|^2 by Horn's unit-quaternion method."""
    design, scan = np.asarray(design, float), np.asarray(scan, float)
    if design.shape != scan.shape or design.ndim != 2 or design.shape[1] != 3:
        raise RegistrationError("control points", "design and scan point lists must both be (N, 3)")
    if len(design) < 3:
        raise RegistrationError(
            "control points", f"coarse registration needs at least 3 point pairs, got {len(design)}"
        )
    cd, cs = design.mean(axis=0), scan.mean(axis=0)
    a, b = design - cd, scan - cs
    sv = np.linalg.svd(a, compute_uv=False)
    if sv[1] < 1e-6 * max(sv[0], 1e-12):
        raise RegistrationError(
            "control points", "the control points are collinear; pick at least 3 non-collinear pairs"
        )
    m = a.T @ b  # M[i, j] = sum a_i b_j
    sxx, sxy, sxz = m[0]
    syx, syy, syz = m[1]
    szx, szy, szz = m[2]
    n = np.array(
        [
            [sxx + syy + szz, syz - szy, szx - sxz, sxy - syx],
            [syz - szy, sxx - syy - szz, sxy + syx, szx + sxz],
            [szx - sxz, sxy + syx, -sxx + syy - szz, syz + szy],
            [sxy - syx, szx + sxz, syz + szy, -sxx - syy + szz],
        ]
    )
    eigvals, eigvecs = np.linalg.eigh(n)
    q0, qx, qy, qz = eigvecs[:, np.argmax(eigvals)]
    rotation = np.array(
        [
            [q0**2 + qx**2 - qy**2 - qz**2, 2 * (qx * qy - q0 * qz), 2 * (qx * qz + q0 * qy)],
            [2 * (qy * qx + q0 * qz), q0**2 - qx**2 + qy**2 - qz**2, 2 * (qy * qz - q0 * qx)],
            [2 * (qz * qx - q0 * qy), 2 * (qz * qy + q0 * qx), q0**2 - qx**2 - qy**2 + qz**2],
        ]
    )
    transform = from_rotation_translation(rotation, cs - rotation @ cd)
    residuals = np.linalg.norm(apply(transform, design) - scan, axis=1)
    return CoarseRegistration(transform=transform, residuals=residuals)


def identity(transform: np.ndarray | None = None) -> CoarseRegistration:
    """Design and scans already share a CRS (coarse = "none"): the identity, or the design model's own
    georeference (an IFC map conversion) when it has one."""
    return CoarseRegistration(
        transform=np.eye(4) if transform is None else np.asarray(transform, float), residuals=np.zeros(0)
    )
