"""``issues.bcf``: BCF 2.1 topics for the elements off plan (bcf-client, IfcOpenShell's BCF library).

One topic per element whose as-built POC differs from the as-planned POC by more than 10 points (the report's
"unacceptable") on the latest scan date: the issue is the element's state now; its history is in the
description (every scan date it has been off plan). An element whose POC or plan is unknown on that date gets no
topic. Each topic carries what Procore's BCF import reads: title, description, creation date (the scan date it
is about), author, type and status, labels, the model file in the header, and one viewpoint looking at the
element with its GlobalId as the selected component (in the IFC's engineering coordinates, metres, as BCF
wants). GUIDs are derived from the project, element and date, so the same result exports the same file.
"""

from __future__ import annotations

import datetime as dt
import uuid
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import InputError
from ..io._atomic import atomic_output
from ..model import Project

OFF_PLAN = 10.0  # points: beyond this the difference is "unacceptable" (report section 5.2)
AUTHOR = "progress-pipeline"
_NAMESPACE = uuid.UUID("6f1d7c2e-63a1-4b0e-9d3c-8f11a0b5c811")


def off_plan(poc: pd.DataFrame, threshold: float = OFF_PLAN) -> pd.DataFrame:
    """The rows of the latest scan date with |difference| > threshold (known POC and plan), by element."""
    if poc.empty:
        return poc.iloc[0:0]
    latest = poc[poc["scan_date"] == poc["scan_date"].max()]
    return latest[latest["difference"].abs() > threshold].sort_values("element")


def _description(element: str, rows: pd.DataFrame, threshold: float) -> str:
    history = rows.sort_values("scan_date")
    off = history[history["difference"].abs() > threshold]
    lines = [
        f"{element}: measured {r.poc:.0f} % against {r.planned_poc:.0f} % planned on {r.scan_date} ({r.difference:+.0f} points)"
        for r in history.tail(1).itertuples()
    ]
    lines.append(f"Off plan by more than {threshold:g} points on: {', '.join(off['scan_date'].astype(str))}.")
    lines.append(
        "History (scan date: as-built / as-planned %): "
        + "; ".join(
            f"{r.scan_date}: {'?' if pd.isna(r.poc) else f'{r.poc:.0f}'} / "
            f"{'?' if pd.isna(r.planned_poc) else f'{r.planned_poc:.0f}'}"
            for r in history.itertuples()
        )
    )
    return "\n".join(lines)


def write_issues_bcf(poc: pd.DataFrame, project: Project, path: Path, threshold: float = OFF_PLAN) -> int:
    """Write issues.bcf (atomically); returns the number of topics. The design must be an IFC model (the topics
    point at its elements by GlobalId)."""
    from bcf.v2 import model as mdl
    from bcf.v2.bcfxml import BcfXml
    from bcf.v2.topic import TopicHandler
    from bcf.v2.visinfo import (
        VisualizationInfoHandler,
        build_camera_from_vectors,
        build_components,
        camera_vectors_from_target_position,
    )
    from xsdata.models.datatype import XmlDateTime

    source = project.design_source
    if source is None or source.kind != "ifc":
        raise InputError(path, "issues.bcf needs an IFC design model (its elements' GlobalIds)")
    by_name = {e.name: e for e in project.elements}
    ifc_project = source.project_global_id or None
    bcf = BcfXml.create_new(project.config.name)
    topics = 0
    for row in off_plan(poc, threshold).itertuples():
        element = by_name.get(row.element)
        if element is None or not element.global_id:
            continue
        key = f"{project.config.name}/{element.global_id}/{row.scan_date}"
        guid = str(uuid.uuid5(_NAMESPACE, key))
        created = XmlDateTime.from_datetime(
            dt.datetime.combine(dt.date.fromisoformat(str(row.scan_date)), dt.time(12), tzinfo=dt.timezone.utc)
        )
        behind = row.difference < 0
        title = (
            f"{row.element} {'behind' if behind else 'ahead of'} plan by {abs(row.difference):.0f} points"
            f" ({row.poc:.0f} % built, {row.planned_poc:.0f} % planned, {row.scan_date})"
        )
        topic = mdl.Topic(
            guid=guid,
            title=title,
            description=_description(row.element, poc[poc["element"] == row.element], threshold),
            creation_author=AUTHOR,
            creation_date=created,
            topic_type="Issue",
            topic_status="Open",
            labels=["Schedule", "Behind plan" if behind else "Ahead of plan"],
        )
        handler = TopicHandler(topic_dir=Path(guid), xml_handler=bcf._xml_handler)
        handler.markup = mdl.Markup(
            header=mdl.Header(
                file=[
                    mdl.HeaderFile(
                        filename=source.path.name, ifc_project=ifc_project, is_external=True, reference=source.path.name
                    )
                ]
            ),
            topic=topic,
        )
        centre = (element.vertices.mean(axis=0) + project.design_origin) / np.asarray(source.scale)
        view = mdl.VisualizationInfo(
            guid=str(uuid.uuid5(_NAMESPACE, key + "/viewpoint")),
            components=build_components(element.global_id),
            perspective_camera=build_camera_from_vectors(*camera_vectors_from_target_position(centre)),
        )
        handler.add_visinfo_handler(VisualizationInfoHandler(visualization_info=view, xml_handler=bcf._xml_handler))
        bcf.topics[guid] = handler
        topics += 1
    path = Path(path)
    with atomic_output(path) as out:
        scratch = path.with_name(f".{path.name}.bcf-client")
        try:
            bcf.save(scratch)
            out.write(scratch.read_bytes())
        finally:
            scratch.unlink(missing_ok=True)
    return topics
