"""Self-contained HTML pages: one report per scan date and a project index linking them.

Every page is a single file that opens from a USB stick, an e-mail attachment or a SharePoint folder: images
are embedded as base64 ``data:`` URIs, the CSS is inline, there is no script, no web font and no reference
to any external URL. Links between pages (and to the exported clouds) are relative file names.
"""

from __future__ import annotations

import base64
import datetime as dt
import html
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.colors import to_hex

from ..io._atomic import atomic_output
from ..method.transforms import parse_matrix
from ..model import COMPLETE, IN_PROGRESS
from .plots import BAND_COLOURS, CLOSE_ENOUGH, POC_CMAP, UNACCEPTABLE, date_labels, difference_band
from .status import STATUS_COLOURS, STATUS_LABELS

CSS = """
:root { --ink: #212121; --muted: #616161; --line: #e0e0e0; --head: #263238; }
* { box-sizing: border-box; }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, Helvetica, Arial, sans-serif; color: var(--ink);
       margin: 0; background: #fafafa; line-height: 1.4; }
header { background: var(--head); color: white; padding: 14px 28px; }
header h1 { margin: 0; font-size: 22px; font-weight: 600; }
header .sub { color: #cfd8dc; font-size: 14px; margin-top: 2px; }
nav { padding: 8px 28px; background: #eceff1; border-bottom: 1px solid var(--line); font-size: 14px; }
nav a { margin-right: 18px; color: #1565c0; text-decoration: none; }
nav a:hover { text-decoration: underline; }
main { padding: 18px 28px 40px; max-width: 1400px; }
h2 { font-size: 18px; margin: 28px 0 10px; border-bottom: 2px solid var(--line); padding-bottom: 4px; }
.tiles { display: flex; flex-wrap: wrap; gap: 12px; margin: 6px 0 8px; }
.tile { background: white; border: 1px solid var(--line); border-radius: 6px; padding: 10px 16px; min-width: 170px; }
.tile .v { font-size: 24px; font-weight: 600; }
.tile .k { font-size: 12px; color: var(--muted); text-transform: uppercase; letter-spacing: .04em; }
table { border-collapse: collapse; background: white; font-size: 14px; margin: 6px 0; }
th, td { border: 1px solid var(--line); padding: 5px 10px; text-align: right; white-space: nowrap; }
th { background: #f5f5f5; font-weight: 600; }
td.l, th.l { text-align: left; }
.badge { display: inline-block; padding: 1px 9px; border-radius: 10px; font-size: 12px; font-weight: 600; color: white; }
.badge.dark { color: #212121; }
.figs { display: flex; flex-wrap: wrap; gap: 16px; }
figure { margin: 0; background: white; border: 1px solid var(--line); border-radius: 6px; padding: 8px; }
figure img { display: block; max-width: 100%; height: auto; }
figcaption { font-size: 13px; color: var(--muted); padding: 4px 2px 0; max-width: 1100px; }
.note { font-size: 13px; color: var(--muted); max-width: 1100px; }
.matrix td { font-family: ui-monospace, "SFMono-Regular", Menlo, Consolas, monospace; font-size: 13px; }
@media print { nav { display: none; } body { background: white; } figure { break-inside: avoid; } }
"""


def _e(value) -> str:
    return html.escape(str(value), quote=True)


def data_uri(image: Path | bytes | str) -> str:
    """A PNG (file path or bytes) as a base64 data URI."""
    data = image if isinstance(image, bytes) else Path(image).read_bytes()
    return "data:image/png;base64," + base64.b64encode(data).decode("ascii")


def _page(title: str, header: str, subtitle: str, nav: Sequence[tuple[str, str]], body: str) -> str:
    links = "".join(f'<a href="{_e(href)}">{_e(text)}</a>' for text, href in nav)
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{_e(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        f'<header><h1>{_e(header)}</h1><div class="sub">{_e(subtitle)}</div></header>\n'
        + (f"<nav>{links}</nav>\n" if nav else "")
        + f"<main>\n{body}\n</main>\n</body>\n</html>\n"
    )


def _write(path: Path, text: str) -> Path:
    path = Path(path)
    with atomic_output(path) as f:
        f.write(text.encode("utf-8"))
    return path


def _num(v, fmt: str = "{:.0f}", missing: str = "\u2013") -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)) or (not isinstance(v, str) and pd.isna(v)):
        return missing
    return fmt.format(v)


def _badge(status: str) -> str:
    colour = STATUS_COLOURS.get(status, "#424242")
    dark = " dark" if status == IN_PROGRESS else ""
    return f'<span class="badge{dark}" style="background:{colour}">{_e(STATUS_LABELS.get(status, status))}</span>'


def _figures(images: Mapping[str, Path | bytes]) -> str:
    out = []
    for caption, image in images.items():
        out.append(
            f'<figure><img src="{data_uri(image)}" alt="{_e(caption)}"><figcaption>{_e(caption)}</figcaption></figure>'
        )
    return '<div class="figs">' + "".join(out) + "</div>"


def _tile(value: str, key: str) -> str:
    return f'<div class="tile"><div class="v">{_e(value)}</div><div class="k">{_e(key)}</div></div>'


def element_table_html(table: pd.DataFrame) -> str:
    """The element table of a date: element, status, POC, the day's measurement, plan, difference, variance."""
    has_variance = "variance_days" in table.columns
    head = ["element", "status", "as-built POC (%)", "measured today (%)", "planned POC (%)", "difference (points)"]
    head += ["schedule variance (days)"] if has_variance else []
    head += ["detected"]
    rows = []
    for _, r in table.iterrows():
        diff = r.get("difference", np.nan)
        band = difference_band(float(diff) if pd.notna(diff) else np.nan)
        diff_style = f' style="background:{BAND_COLOURS[band]};{"color:white;" if band == "unacceptable" else ""}"'
        cells = [
            f'<td class="l">{_e(r["element"])}</td>',
            f'<td class="l">{_badge(str(r.get("status", "")))}</td>',
            f"<td><b>{_num(r.get('poc'))}</b></td>",
            f"<td>{_num(r.get('poc_raw'))}</td>",
            f"<td>{_num(r.get('planned_poc'))}</td>",
            f"<td{diff_style}>{_num(diff, '{:+.0f}') if pd.notna(diff) and round(float(diff)) != 0 else _num(diff)}</td>",
        ]
        if has_variance:
            v = r.get("variance_days")
            note = r.get("note", "") if "note" in table.columns else ""
            text = _num(v, "{:+.0f}") if pd.notna(v) and round(float(v)) != 0 else _num(v)
            if not (pd.notna(v)) and note:
                text = f'<span title="{_e(note)}">{_e(note)}</span>'
            cells.append(f"<td>{text}</td>")
        cells.append(f'<td class="l">{"yes" if bool(r.get("detected")) else "no"}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    header = "".join(f'<th class="l">{h}</th>' if i < 2 else f"<th>{h}</th>" for i, h in enumerate(head))
    return f'<table class="elements"><thead><tr>{header}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _transform_html(value) -> str:
    try:
        m = parse_matrix(value)
    except (ValueError, TypeError):
        return ""
    rows = "".join("<tr>" + "".join(f"<td>{v: .6f}</td>" for v in row) + "</tr>" for row in m)
    return f'<table class="matrix">{rows}</table>'


def registration_html(row: Mapping) -> str:
    items = [
        ("points read (all passes)", _num(row.get("points_in"), "{:,.0f}")),
        ("points near the design (after cropping)", _num(row.get("points_near_design"), "{:,.0f}")),
        ("matched pairs (design \u2194 scan, within threshold)", _num(row.get("points_matched"), "{:,.0f}")),
        ("fine-registration RMSE", _num(row.get("rmse_m"), "{:.3f} m")),
        (
            "ICP iterations / converged",
            f"{_num(row.get('icp_iterations'))} / {'yes' if row.get('icp_converged') else 'no'}",
        ),
        ("fine correction: translation", _num(row.get("fine_translation_m"), "{:.3f} m")),
        ("fine correction: rotation", _num(row.get("fine_rotation_deg"), "{:.3f}\u00b0")),
        ("control-point RMSE (coarse)", _num(row.get("control_rmse_m"), "{:.3f} m")),
    ]
    rows = "".join(f'<tr><th class="l">{_e(k)}</th><td>{_e(v)}</td></tr>' for k, v in items)
    matrix = _transform_html(row.get("transform", ""))
    out = f'<table class="registration">{rows}</table>'
    if matrix:
        out += (
            '<p class="note">Composite design \u2192 scan transform (coarse, then fine; metres, local frames):</p>'
            + matrix
        )
    return out


def write_scan_report(
    path: Path,
    date: str,
    registration_row: Mapping,
    element_table: pd.DataFrame,
    images: Mapping[str, Path | bytes],
    project_name: str,
    nav: Sequence[tuple[str, str]] = (("project index", "index.html"),),
    downloads: Mapping[str, str] | None = None,
    summary: Mapping[str, str] | None = None,
    notes: Sequence[str] = (),
) -> Path:
    """One scan date as one self-contained HTML file.

    ``images``: caption -> PNG (path or bytes), shown in that order after the tables. ``nav``: (text,
    relative href) links at the top. ``downloads``: text -> relative file name (exported clouds, meshes).
    ``summary``: tile label -> value shown at the top; by default computed from the tables."""
    day = dt.date.fromisoformat(str(date)[:10])
    if summary is None:
        n = len(element_table)
        complete = int((element_table.get("status", pd.Series(dtype=str)) == COMPLETE).sum())
        diff = element_table["difference"] if "difference" in element_table else pd.Series(dtype=float)
        flagged = int((diff.abs() > UNACCEPTABLE).sum())
        summary = {
            "elements complete": f"{complete} / {n}",
            f"cells beyond \u00b1{UNACCEPTABLE:g} points": str(flagged),
            "registration RMSE": _num(registration_row.get("rmse_m"), "{:.3f} m"),
            "matched pairs": _num(registration_row.get("points_matched"), "{:,.0f}"),
        }
    body = ['<div class="tiles">' + "".join(_tile(v, k) for k, v in summary.items()) + "</div>"]
    body.append("<h2>Elements</h2>")
    body.append(element_table_html(element_table))
    body.append(
        f'<p class="note">As-built POC after the rules across dates (never decreasing; precedence); "measured today" '
        f"is the scan's own value (empty when the element was not detected). Difference = as-built \u2212 planned: "
        f'<span style="background:{BAND_COLOURS["close"]}">&nbsp;|d| \u2264 {CLOSE_ENOUGH:g} close enough&nbsp;</span> '
        f'<span style="background:{BAND_COLOURS["check"]}">&nbsp;{CLOSE_ENOUGH:g} &lt; |d| \u2264 {UNACCEPTABLE:g} check&nbsp;</span> '
        f'<span style="background:{BAND_COLOURS["unacceptable"]};color:white">&nbsp;|d| &gt; {UNACCEPTABLE:g} unacceptable&nbsp;</span>. '
        "Schedule variance: days the plan needs to reach today's as-built POC (+ ahead, \u2212 behind).</p>"
    )
    body.append("<h2>Registration</h2>")
    body.append(registration_html(registration_row))
    if images:
        body.append("<h2>Pictures</h2>")
        body.append(_figures(images))
    if downloads:
        body.append("<h2>Files for CloudCompare, Potree, GIS</h2><ul>")
        body += [
            f'<li><a href="{_e(href)}">{_e(text)}</a> <span class="note">({_e(href)})</span></li>'
            for text, href in downloads.items()
        ]
        body.append("</ul>")
    for note in notes:
        body.append(f'<p class="note">{_e(note)}</p>')
    return _write(
        path,
        _page(
            f"{project_name} \u2013 scan {day.isoformat()}",
            f"{project_name}: scan of {day:%B} {day.day}, {day.year}",
            "Progress report from the lidar scan against the 4D design model",
            nav,
            "\n".join(body),
        ),
    )


def summary_table_html(table: pd.DataFrame, links: Mapping[str, str] | None = None) -> str:
    """Element x date table of POC values (as in Table 5.5); date headers link to the date's report."""
    links = links or {}
    labels = date_labels(table.columns)
    head = '<th class="l">element</th>' + "".join(
        f'<th><a href="{_e(links[c])}">{_e(lab)}</a></th>' if c in links else f"<th>{_e(lab)}</th>"
        for c, lab in zip(table.columns, labels)
    )

    def cell(v) -> str:
        if v is None or pd.isna(v):
            return f"<td>{_num(v)}</td>"
        rgba = POC_CMAP(float(np.clip(v, 0, 100)) / 100.0)
        ink = "black" if 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2] > 0.55 else "white"
        return f'<td style="background:{to_hex(rgba)};color:{ink}">{_num(v)}</td>'

    rows = []
    for name, row in table.iterrows():
        cells = "".join(cell(v) for v in row)
        rows.append(f'<tr><td class="l">{_e(name)}</td>{cells}</tr>')
    return f'<table class="summary"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def write_index(
    path: Path,
    project_name: str,
    reports: Mapping[str, str],
    summary: pd.DataFrame,
    images: Mapping[str, Path | bytes] | None = None,
    registration: pd.DataFrame | None = None,
    downloads: Mapping[str, str] | None = None,
    tiles: Mapping[str, str] | None = None,
) -> Path:
    """The project page: links to every date's report (``reports``: date -> relative file name), the element x
    date POC table ``summary`` (``plots.element_by_date(poc, "poc")``), the pictures, the registration table."""
    dates = sorted(reports)
    body = []
    if tiles:
        body.append('<div class="tiles">' + "".join(_tile(v, k) for k, v in tiles.items()) + "</div>")
    body.append('<h2>Scan reports</h2><ul class="dates">')
    for d in dates:
        day = dt.date.fromisoformat(str(d)[:10])
        body.append(f'<li><a href="{_e(reports[d])}">{day:%A, %B} {day.day}, {day.year}</a></li>')
    body.append("</ul>")
    body.append("<h2>As-built POC (%) per element and scan date</h2>")
    body.append(summary_table_html(summary, reports))
    if images:
        body.append("<h2>Progress</h2>")
        body.append(_figures(images))
    if registration is not None and len(registration):
        body.append("<h2>Registration per scan date</h2>")
        head = "".join(
            f"<th>{h}</th>" for h in ("scan date", "points read", "matched pairs", "RMSE (m)", "ICP iterations")
        )
        rows = []
        for _, r in registration.iterrows():
            d = str(r["scan_date"])[:10]
            link = f'<a href="{_e(reports[d])}">{_e(d)}</a>' if d in reports else _e(d)
            rows.append(
                f'<tr><td class="l">{link}</td><td>{_num(r.get("points_in"), "{:,.0f}")}</td><td>{_num(r.get("points_matched"), "{:,.0f}")}</td>'
                f"<td>{_num(r.get('rmse_m'), '{:.3f}')}</td><td>{_num(r.get('icp_iterations'))}</td></tr>"
            )
        body.append(f'<table class="registration"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>')
    if downloads:
        body.append("<h2>Tables and files</h2><ul>")
        body += [f'<li><a href="{_e(href)}">{_e(text)}</a></li>' for text, href in downloads.items()]
        body.append("</ul>")
    span = f"{len(dates)} scan dates" + (f", {dates[0]} to {dates[-1]}" if dates else "")
    return _write(
        path,
        _page(f"{project_name} \u2013 progress", f"{project_name}: construction progress", span, (), "\n".join(body)),
    )
