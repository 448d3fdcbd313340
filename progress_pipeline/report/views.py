"""Pictures of the as-built cloud: top-down (plan, north up) and oblique, coloured by element or by distance.

Points are not drawn with matplotlib's scatter (2-3 s per 300 k points); they are rasterised here with a
z-buffer (the point nearest the viewer wins each pixel; empty pixels take their nearest neighbour within one
pixel, so that sparse scans close up) and shaded at depth edges (a variant of the eye-dome lighting of Potree
and CloudCompare), so that edges and height steps read without colour. The image is then placed pixel for pixel into a matplotlib figure for the
axes, legend and colour bar. Clouds above ``max_points`` (300 k) are subsampled with a fixed seed first, so
the same input always gives the same picture.

Colours: elements use the tab20 palette by element index (the same element has the same colour on every
date and in both views); points on no element are light grey. Distance to the design is coloured from
0 (blue) to ``clip`` (0.10 m, red) with larger values shown at the top colour, for points within ``near``
(0.5 m) of the design; points farther away (ground, machines, trees) are light grey.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.cm import ScalarMappable
from matplotlib.colors import Normalize, to_rgb
from matplotlib.patches import Patch

from ._png import DPI, figure, write_png
from .labels import label_counts
from .plots import _short

VIEW_SIZE = (1100, 800)  # pixels of every view image
_AXES_PX = (740, 690)  # raster size (pixels) inside the figure
_AXES_AT = (75, 60)  # lower-left corner of the raster in the figure, pixels
MAX_POINTS = 300_000
OTHER_COLOUR = "#cfcfcf"
DISTANCE_CMAP = "turbo"
DISTANCE_CLIP = 0.10  # metres
NEAR = 0.5  # metres
OBLIQUE_ELEVATION = 30.0  # degrees above the horizon
OBLIQUE_AZIMUTH = 35.0  # degrees off the bridge's broadside
EDL_STRENGTH = 3.0  # per metre of depth step
EDL_CAP = 0.3  # metres: a step counts at most this much (a 5 m drop darkens as much as a 30 cm one)
EDL_NOISE = 0.08  # metres: smaller steps are scanner noise, not edges
EDL_FLOOR = 0.6  # darkest shading factor: edges darken, colours stay recognisable


def element_colours(n: int) -> np.ndarray:
    """(n, 3) RGB in 0..1: tab20 by element index, cycling after 20."""
    tab = np.asarray(colormaps["tab20"].colors)[:, :3]
    order = np.r_[np.arange(0, 20, 2), np.arange(1, 20, 2)]  # the saturated half first, then the light half
    return tab[order[np.arange(n) % 20]]


@functools.lru_cache(maxsize=8)
def subsample(n: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``max_points`` of ``n`` points, the same ones every time (sorted; read-only, drawn
    once per size: the four views of a date share them, 0.1 s each at 3 M points)."""
    keep = np.arange(n) if n <= max_points else np.sort(np.random.default_rng(0).choice(n, max_points, replace=False))
    keep.flags.writeable = False
    return keep


# --------------------------------------------------------------------------------------------- raster


def _shift(a: np.ndarray, dy: int, dx: int, fill) -> np.ndarray:
    """``a`` moved by (dy, dx) pixels: out[y, x] = a[y - dy, x - dx], ``fill`` where that falls outside."""
    out = np.full_like(a, fill)
    H, W = a.shape[:2]
    out[max(dy, 0) : H + min(dy, 0), max(dx, 0) : W + min(dx, 0)] = a[
        max(-dy, 0) : H + min(-dy, 0), max(-dx, 0) : W + min(-dx, 0)
    ]
    return out


def rasterise(
    u: np.ndarray, v: np.ndarray, depth: np.ndarray, rgb: np.ndarray, size: tuple[int, int], bounds, splat: int = 1
):
    """Z-buffer points at screen coordinates (u right, v up; metres) into a ``size`` (W, H) image coloured by
    ``rgb`` (``raster_sources``, then each pixel painted with its point's colour).

    Returns (image (H, W, 3) float 0..1, white where empty; depth (H, W), inf where empty; extent
    (left, right, bottom, top) in u, v units for imshow)."""
    source, zbuf, extent = raster_sources(u, v, depth, size, bounds, splat)
    return paint(source, rgb), zbuf, extent


def paint(source: np.ndarray, rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) image: each pixel the colour ``rgb`` of the point it shows (``source``), white where empty."""
    image = np.ones(source.shape + (3,))
    shown = source >= 0
    image[shown] = rgb[source[shown]]
    return image


def raster_sources(u: np.ndarray, v: np.ndarray, depth: np.ndarray, size: tuple[int, int], bounds, splat: int = 1):
    """Which point each pixel of a ``size`` (W, H) z-buffer of points at screen coordinates (u right, v up;
    metres) shows: colour-free, so one raster serves every colouring of the same view.

    Each pixel shows its nearest point (smallest ``depth``; ties to the lower index). Then a pixel takes the
    nearest of its neighbours within ``splat`` pixels when several neighbours are nearer by more than a
    tolerance: empty pixels fill (sparse surfaces close up) and far points seen through gaps of a near
    surface hide.

    Returns (source (H, W) intp, the index of the point shown, -1 where empty; depth (H, W), inf where empty;
    extent (left, right, bottom, top) in u, v units for imshow)."""
    W, H = size
    umin, umax, vmin, vmax = bounds
    res = max((umax - umin) / W, (vmax - vmin) / H, 1e-9)
    cu, cv = 0.5 * (umin + umax), 0.5 * (vmin + vmax)
    col = np.floor((u - cu) / res + W / 2).astype(np.int64)
    row = np.floor((v - cv) / res + H / 2).astype(np.int64)
    inside = np.flatnonzero((col >= 0) & (col < W) & (row >= 0) & (row < H))
    pix = (H - 1 - row[inside]) * W + col[inside]  # row 0 at the top, as imshow draws it
    order = np.lexsort((inside, depth[inside], pix))
    pix_sorted = pix[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = pix_sorted[1:] != pix_sorted[:-1]
    winners = order[first]
    source = np.full(H * W, -1, dtype=np.intp)
    zbuf = np.full(H * W, np.inf)
    source[pix[winners]] = inside[winners]
    zbuf[pix[winners]] = depth[inside[winners]]
    source, zbuf = source.reshape(H, W), zbuf.reshape(H, W)
    if splat > 0:
        # A pixel takes its nearest neighbour's point when enough neighbours are nearer by more than `tol`:
        # empty pixels with >= 2 such neighbours fill (sparse surfaces close up), occupied pixels with >= 3
        # are a far point seen through a gap of a near surface (a deck's underside through its top) and get
        # covered. A lone point (one neighbour) stays one pixel instead of growing into a square. `tol`
        # keeps scanner noise from counting as a step.
        tol = max(0.15, 4 * res)
        best_z, best_source = np.full_like(zbuf, np.inf), np.full_like(source, -1)
        nearer = np.zeros(zbuf.shape, dtype=np.int32)
        for dy in range(-splat, splat + 1):
            for dx in range(-splat, splat + 1):
                if dy == 0 and dx == 0:
                    continue
                nz = _shift(zbuf, dy, dx, np.inf)
                closer = nz + tol < zbuf
                nearer += closer
                take = closer & (nz < best_z)
                best_z[take] = nz[take]
                best_source[take] = _shift(source, dy, dx, -1)[take]
        empty = ~np.isfinite(zbuf)
        cover = (empty & (nearer >= 2)) | (~empty & (nearer >= 3))
        zbuf = np.where(cover, best_z, zbuf)
        source = np.where(cover, best_source, source)
    extent = (cu - W / 2 * res, cu + W / 2 * res, cv - H / 2 * res, cv + H / 2 * res)
    return source, zbuf, extent


def eye_dome_shade(zbuf: np.ndarray, strength: float = EDL_STRENGTH) -> np.ndarray:
    """Brightness factor (H, W) in [EDL_FLOOR, 1]: darkens pixels lying behind the mean of their two opposite
    neighbours (1 and 2 pixels away, along rows and columns), i.e. the far side of depth edges. Unlike plain
    eye-dome lighting this is zero on any plane, so a ground seen at a slant keeps its colour."""
    finite = np.isfinite(zbuf)
    z = np.where(finite, zbuf, 0.0)
    response = np.zeros_like(z)
    for k in (1, 2):
        for dy, dx in ((k, 0), (0, k)):
            a, b = _shift(zbuf, dy, dx, np.inf), _shift(zbuf, -dy, -dx, np.inf)
            a = np.where(np.isfinite(a), a, z)
            b = np.where(np.isfinite(b), b, z)
            response += np.clip(z - 0.5 * (a + b) - EDL_NOISE, 0.0, EDL_CAP)
    response[~finite] = 0.0
    return np.maximum(np.exp(-strength * response), EDL_FLOOR)


def _robust_bounds(u: np.ndarray, v: np.ndarray, pad: float = 0.03):
    """Bounds of the points (0.05-99.95 % quantiles) grown by ``pad`` of their extent."""
    lo_u, hi_u = np.quantile(u, [0.0005, 0.9995])
    lo_v, hi_v = np.quantile(v, [0.0005, 0.9995])
    du, dv = max(hi_u - lo_u, 1e-3), max(hi_v - lo_v, 1e-3)
    return lo_u - pad * du, hi_u + pad * du, lo_v - pad * dv, hi_v + pad * dv


# --------------------------------------------------------------------------------------------- colouring


def _colours(labels, distance, color_by: str, n_elements: int, clip: float, near: float) -> np.ndarray:
    if color_by == "element":
        palette = np.vstack([element_colours(max(n_elements, 1)), to_rgb(OTHER_COLOUR)])
        return palette[np.where(labels >= 0, labels, len(palette) - 1)]
    if color_by == "distance":
        if distance is None:
            raise ValueError("color_by='distance' needs the distance of every point")
        rgb = np.asarray(colormaps[DISTANCE_CMAP](np.clip(distance / clip, 0.0, 1.0)))[:, :3]
        rgb[~(distance <= near)] = to_rgb(OTHER_COLOUR)
        return rgb
    raise ValueError(f"unknown colouring {color_by!r}; expected 'element' or 'distance'")


def _legend(
    fig, labels_all: np.ndarray, names: Sequence[str], color_by: str, clip: float, near: float, distance_all=None
) -> None:
    x0 = (_AXES_AT[0] + _AXES_PX[0] + 25) / VIEW_SIZE[0]
    if color_by == "element":
        counts = label_counts(labels_all, len(names))
        colours = element_colours(max(len(names), 1))
        handles = [
            Patch(facecolor=colours[i], label=f"{_short(names[i])} ({counts[i]:,})")
            for i in range(len(names))
            if counts[i] > 0
        ]
        other = int(np.sum(labels_all < 0))
        if other:
            handles.append(Patch(facecolor=OTHER_COLOUR, label=f"not on an element ({other:,})"))
        fig.legend(
            handles=handles,
            loc="upper left",
            bbox_to_anchor=(x0, 0.92),
            fontsize=9,
            frameon=False,
            title="element (points)",
            title_fontsize=10,
            alignment="left",
        )
    else:
        cax = fig.add_axes([x0 + 0.01, 0.25, 0.025, 0.6])
        bar = fig.colorbar(ScalarMappable(Normalize(0, clip * 100), colormaps[DISTANCE_CMAP]), cax=cax, extend="max")
        bar.set_label("distance to design (cm)", fontsize=10)
        fig.text(x0, 0.17, f"grey: farther than {near:g} m\n(ground, equipment, ...)", fontsize=9, va="top")
        if distance_all is not None:
            d = distance_all[distance_all <= near]
            if len(d):
                fig.text(
                    x0,
                    0.1,
                    f"near the design: {len(d):,} pts\nmedian {np.median(d) * 100:.1f} cm",
                    fontsize=9,
                    va="top",
                )


def _draw(fig, image, extent, title: str, axes: bool, xlabel: str = "", ylabel: str = ""):
    w, h = VIEW_SIZE
    ax = fig.add_axes([_AXES_AT[0] / w, _AXES_AT[1] / h, _AXES_PX[0] / w, _AXES_PX[1] / h])
    ax.imshow(image, extent=extent, interpolation="nearest", origin="upper", aspect="equal")
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    if axes:
        ax.set_xlabel(xlabel, fontsize=10)
        ax.set_ylabel(ylabel, fontsize=10)
        ax.tick_params(labelsize=9)
    else:
        ax.set_xticks([])
        ax.set_yticks([])
        for spine in ax.spines.values():
            spine.set_color("#e0e0e0")
    fig.text(_AXES_AT[0] / w, 1 - 0.35 / (h / DPI), title, fontsize=13, weight="bold", va="center")
    return ax


def _prepare(points, labels, distance, max_points):
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    labels = np.asarray(labels, dtype=np.int64).reshape(-1)
    if len(labels) != len(points):
        raise ValueError(f"{len(labels)} labels for {len(points)} points")
    if distance is not None:
        distance = np.asarray(distance, dtype=np.float64).reshape(-1)
        if len(distance) != len(points):
            raise ValueError(f"{len(distance)} distances for {len(points)} points")
    keep = subsample(len(points), max_points)
    return points, labels, distance, keep


def _empty_figure(title: str, path: Path) -> Path:
    fig = figure(*VIEW_SIZE)
    fig.text(0.5, 0.5, f"{title}\n\nno points to show", ha="center", va="center", fontsize=14, color="#757575")
    return write_png(fig, path)


# --------------------------------------------------------------------------------------------- views


def _shaded_views(u, v, depth, labels, distance, colourings, n_names, clip, near):
    """Points projected to (u, v) with ``depth`` (smaller is nearer) -> one eye-dome-shaded image per colouring
    (``colourings``: "element", "distance"), all from one raster, and its extent; framed on the points on
    elements when there are enough of them."""
    focus = labels >= 0 if np.count_nonzero(labels >= 0) >= 100 else np.ones(len(labels), bool)
    source, zbuf, extent = raster_sources(u, v, depth, _AXES_PX, _robust_bounds(u[focus], v[focus], pad=0.08))
    shade = eye_dome_shade(zbuf)[..., None]
    images = {c: paint(source, _colours(labels, distance, c, n_names, clip, near)) * shade for c in colourings}
    return images, extent


def _check_colourings(paths, distance) -> None:
    for color_by in paths:
        if color_by not in ("element", "distance"):
            raise ValueError(f"unknown colouring {color_by!r}; expected 'element' or 'distance'")
        if color_by == "distance" and distance is None:
            raise ValueError("color_by='distance' needs the distance of every point")


def plan_view_png(
    points: np.ndarray,
    labels: np.ndarray,
    names: Sequence[str],
    path: Path,
    distance: np.ndarray | None = None,
    color_by: str = "element",
) -> Path:
    """Top-down view (x east, y north, metres in the scan frame), highest point per pixel, north up."""
    return plan_views(points, labels, names, {color_by: path}, distance)[color_by]


def plan_views(
    points: np.ndarray,
    labels: np.ndarray,
    names: Sequence[str],
    paths: Mapping[str, Path],
    distance: np.ndarray | None = None,
) -> dict[str, Path]:
    """``plan_view_png`` in each colouring of ``paths`` (colouring -> path: "element", "distance"), the points
    rasterised once for all of them."""
    titles = {"element": "Plan view by element", "distance": "Plan view: distance to design"}
    points, labels, distance, keep = _prepare(points, labels, distance, MAX_POINTS)
    if len(points) == 0:
        return {c: _empty_figure(titles["element" if c == "element" else "distance"], p) for c, p in paths.items()}
    _check_colourings(paths, distance)
    p = points[keep]
    images, extent = _shaded_views(
        p[:, 0],
        p[:, 1],
        -p[:, 2],
        labels[keep],
        None if distance is None else distance[keep],
        list(paths),
        len(names),
        DISTANCE_CLIP,
        NEAR,
    )
    out = {}
    for color_by, path in paths.items():
        fig = figure(*VIEW_SIZE)
        ax = _draw(
            fig,
            images[color_by],
            extent,
            titles[color_by],
            axes=True,
            xlabel="x, east (m, scan frame)",
            ylabel="y, north (m, scan frame)",
        )
        ax.annotate(
            "N",
            xy=(0.96, 0.95),
            xytext=(0.96, 0.83),
            xycoords="axes fraction",
            ha="center",
            va="center",
            fontsize=11,
            weight="bold",
            arrowprops=dict(arrowstyle="-|>", color="black", lw=1.5),
        )
        _legend(fig, labels, names, color_by, DISTANCE_CLIP, NEAR, distance)
        out[color_by] = write_png(fig, path)
    return out


def _long_axis_angle(xy: np.ndarray) -> float:
    """Angle (rad) of the principal axis of the points in plan, sign fixed (deterministic)."""
    c = xy - xy.mean(axis=0)
    cov = c.T @ c / max(len(c), 1)
    vals, vecs = np.linalg.eigh(cov)
    axis = vecs[:, np.argmax(vals)]
    if axis[0] < 0 or (axis[0] == 0 and axis[1] < 0):
        axis = -axis
    return float(np.arctan2(axis[1], axis[0]))


def oblique_view_png(
    points: np.ndarray,
    labels: np.ndarray,
    names: Sequence[str],
    path: Path,
    distance: np.ndarray | None = None,
    color_by: str = "element",
) -> Path:
    """Orthographic oblique view from OBLIQUE_ELEVATION degrees up, OBLIQUE_AZIMUTH degrees off the broadside of the
    cloud's long axis (of the points on elements when there are some), nearest point per pixel."""
    return oblique_views(points, labels, names, {color_by: path}, distance)[color_by]


def oblique_views(
    points: np.ndarray,
    labels: np.ndarray,
    names: Sequence[str],
    paths: Mapping[str, Path],
    distance: np.ndarray | None = None,
) -> dict[str, Path]:
    """``oblique_view_png`` in each colouring of ``paths`` (colouring -> path), the points projected and
    rasterised once for all of them."""
    titles = {"element": "Oblique view by element", "distance": "Oblique view: distance to design"}
    points, labels, distance, keep = _prepare(points, labels, distance, MAX_POINTS)
    if len(points) == 0:
        return {c: _empty_figure(titles["element" if c == "element" else "distance"], p) for c, p in paths.items()}
    _check_colourings(paths, distance)
    on = points[labels >= 0] if np.any(labels >= 0) else points
    theta = _long_axis_angle(on[subsample(len(on), 100_000), :2])
    az = theta - np.pi / 2 + np.radians(OBLIQUE_AZIMUTH)  # direction from the scene towards the viewer, in plan
    el = np.radians(OBLIQUE_ELEVATION)
    to_viewer = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.array([-np.sin(az), np.cos(az), 0.0])
    up = np.cross(to_viewer, right)
    p = points[keep] - on.mean(axis=0)
    u, v, depth = p @ right, p @ up, -(p @ to_viewer)
    images, extent = _shaded_views(
        u,
        v,
        depth,
        labels[keep],
        None if distance is None else distance[keep],
        list(paths),
        len(names),
        DISTANCE_CLIP,
        NEAR,
    )
    w, h = VIEW_SIZE
    out = {}
    for color_by, path in paths.items():
        fig = figure(*VIEW_SIZE)
        _draw(fig, images[color_by], extent, titles[color_by], axes=False)
        fig.text(
            _AXES_AT[0] / w,
            (_AXES_AT[1] - 22) / h,
            f"orthographic view from {OBLIQUE_ELEVATION:.0f}\u00b0 above the horizon",
            fontsize=8,
            color="#757575",
        )
        _legend(fig, labels, names, color_by, DISTANCE_CLIP, NEAR, distance)
        out[color_by] = write_png(fig, path)
    return out
