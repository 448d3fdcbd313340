"""Natural ground of a family site: a valley under the spans with a channel in one span, a cross slope of
the hillside behind the abutments and a gentle undulation away from the structure. A pure function of the bridge's knobs (the design places pier
footings on it; terrain.py adds the earthwork of each date).

Plan coordinates: x along the axis, y across (0 .. width is the deck), xi = x - y tan(skew) the skew
coordinate along the axis (bearing lines are xi = constant).
"""

from __future__ import annotations

import numpy as np

from .params import P_TERRAIN, BridgeParams, stream


def bearings(p: BridgeParams) -> np.ndarray:
    """xi of the bearing lines: 0 (start abutment), the piers, the end abutment."""
    return np.concatenate([[0.0], np.cumsum(p.spans)])


def abutment_toe(p: BridgeParams) -> float:
    """Ground at the abutments' front faces (at y = width / 2)."""
    return -p.depth - p.abutment_exposed


def valley_floor(p: BridgeParams) -> float:
    return min(-p.depth - p.valley_below_soffit, abutment_toe(p) - 0.5)


def channel_centre(p: BridgeParams) -> float:
    """xi of the channel's centre line, kept 1.5 m clear of the piers and abutment fronts."""
    b = bearings(p)
    lo = b[p.channel_span] + (p.abutment_seat if p.channel_span == 0 else 1.5) + p.channel_half_width + 1.5
    hi = b[p.channel_span + 1] - (p.abutment_seat if p.channel_span == len(p.spans) - 1 else 1.5)
    hi -= p.channel_half_width + 1.5
    c = b[p.channel_span] + p.channel_position * p.spans[p.channel_span]
    return float(np.clip(c, lo, hi)) if lo <= hi else float((lo + hi) / 2)


def channel_bed(p: BridgeParams) -> float:
    return valley_floor(p) - p.channel_depth


def water_level(p: BridgeParams) -> float:
    """No lidar return from the ground below this (the water surface absorbs the beam)."""
    return channel_bed(p) + p.water_depth


def natural_ground(p: BridgeParams, xi: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Height (N,) of the natural ground at skew coordinates xi, y."""
    xi = np.asarray(xi, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    T = p.length
    toe, floor = abutment_toe(p), valley_floor(p)
    front = np.minimum(xi - p.abutment_seat, T - p.abutment_seat - xi)  # > 0 inside the valley
    h = np.maximum(floor, toe - np.maximum(front, 0.0) / p.bank_slope)
    behind = front < 0
    rise = np.clip(-front / (p.abutment_seat + p.abutment_back + 1.5), 0.0, 1.0)
    h = np.where(behind, toe + (p.approach_ground - toe) * rise, h)
    c = channel_centre(p)
    h = np.minimum(h, channel_bed(p) + np.maximum(0.0, np.abs(xi - c) - p.channel_half_width))
    # the hillside's cross slope behind the abutments; the valley floor and the channel are level across
    h = h + p.cross_slope * (y - p.width / 2) * np.clip(-front / 3.0, 0.0, 1.0)
    ph = stream(p.seed, P_TERRAIN, 1).uniform(0, 2 * np.pi, 3)
    outside = np.maximum(
        np.maximum(-p.abutment_back - 2.0 - xi, xi - T - p.abutment_back - 2.0),
        np.maximum(-3.0 - y, y - p.width - 3.0),
    )
    weight = np.clip(outside / 5.0, 0.0, 1.0)
    wobble = np.sin(xi / 7.3 + ph[0]) * np.cos(y / 5.9 + ph[1]) + 0.5 * np.sin(xi / 2.9 + y / 3.7 + ph[2])
    return h + p.wobble * weight * wobble
