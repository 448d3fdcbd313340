"""The demo bridge as an IFC 4.3 model: what an owner would hand over instead of STLs and a typed-in plan.

IfcProject / IfcSite / IfcBridge with three IfcBridgeParts (the two abutments with their wingwalls, the
superstructure), each of the 12 elements as a tessellated body (IfcTriangulatedFaceSet, the design meshes in the
design frame, metres), an IfcMapConversion from the design frame to the demo's projected CRS (Georef: bearing
and origin), and an IfcWorkSchedule whose tasks reproduce Table 5.4 on the scan dates and whose IfcRelSequences
are the demo's precedence.

Table 5.4 as tasks: every rise of an element's planned POC between two scan dates is one task finishing on the
later date, 10 % of the element per working day (its planned POC on a date is its share of task-days elapsed,
io.schedules); what is planned done by the first scan is one task finishing a week before it. A precedence
pair links the predecessor's last task to the successor's last task, finish-start where the dates allow,
finish-finish otherwise (the abutments and the deck are both planned complete on 07/24).
"""

from __future__ import annotations

import datetime as dt
import math
import uuid
from pathlib import Path

import numpy as np

from .bridge import ELEMENT_NAMES, BridgeLayout, design_elements
from .georef import SCAN_CRS_EPSG, Georef
from .timeline import DATES, PLANNED, PRECEDENCE

PERCENT_PER_DAY = 10
FIRST_STAGE_LEAD = dt.timedelta(days=7)
CRS_NAME = f"EPSG:{SCAN_CRS_EPSG}"  # NAD83 / UTM zone 10N: the demo's UTM-like metres, as its scans carry it
_NAMESPACE = uuid.UUID("0b7c5f0e-2d4a-4d8e-9a61-5e3f2a811811")

# IFC 4.3 class, predefined type (object type for USERDEFINED) and bridge part of each element.
ELEMENT_CLASSES = {
    "Abutment_N": ("IfcWall", "NOTDEFINED", None, "north"),
    "Abutment_S": ("IfcWall", "NOTDEFINED", None, "south"),
    "Wingwall_NL": ("IfcWall", "NOTDEFINED", None, "north"),
    "Wingwall_NR": ("IfcWall", "NOTDEFINED", None, "north"),
    "Wingwall_SL": ("IfcWall", "NOTDEFINED", None, "south"),
    "Wingwall_SR": ("IfcWall", "NOTDEFINED", None, "south"),
    "Deck": ("IfcSlab", "USERDEFINED", "DECK", "super"),
    "BridgeEndPanel_N": ("IfcSlab", "APPROACH_SLAB", None, "super"),
    "BridgeEndPanel_S": ("IfcSlab", "APPROACH_SLAB", None, "super"),
    "Sidewalk": ("IfcSlab", "SIDEWALK", None, "super"),
    "Parapet_E": ("IfcWall", "PARAPET", None, "super"),
    "Parapet_W": ("IfcWall", "PARAPET", None, "super"),
}
PARTS = {
    "north": ("North abutment", "ABUTMENT"),
    "south": ("South abutment", "ABUTMENT"),
    "super": ("Superstructure", "SUPERSTRUCTURE"),
}


def plan_tasks(
    plan: dict[str, tuple[int, ...]] = PLANNED, dates: tuple[dt.date, ...] = DATES
) -> list[tuple[str, str, dt.date, dt.date]]:
    """(element, task name, start, finish) of the tasks that reproduce ``plan`` on ``dates``."""
    tasks = []
    for element in ELEMENT_NAMES:
        values = plan[element]
        previous = 0
        for k, (date, value) in enumerate(zip(dates, values)):
            rise = value - previous
            if rise <= 0:
                continue
            if rise % PERCENT_PER_DAY:
                raise ValueError(f"{element}: a rise of {rise} % is not whole days at {PERCENT_PER_DAY} % a day")
            days = rise // PERCENT_PER_DAY
            finish = date - FIRST_STAGE_LEAD if k == 0 else date
            if k > 0 and days > (date - dates[k - 1]).days:
                raise ValueError(f"{element}: {rise} % between {dates[k - 1]} and {date} does not fit")
            tasks.append((element, f"{element} {previous}-{value} %", finish - dt.timedelta(days=days - 1), finish))
            previous = value
    return tasks


def _guid(key: str) -> str:
    import ifcopenshell.guid

    return ifcopenshell.guid.compress(uuid.uuid5(_NAMESPACE, key).hex)


def write_bridge_ifc(path: Path, layout: BridgeLayout, georef: Georef, name: str) -> Path:
    """Write the demo bridge model to ``path`` (same arguments -> the same file, bar IfcOpenShell's header)."""
    import ifcopenshell

    m = ifcopenshell.file(schema="IFC4X3_ADD2")
    m.header.file_name.name = Path(path).name
    m.header.file_name.time_stamp = "2018-06-01T00:00:00"
    m.header.file_name.author = ("progress_pipeline demo",)
    m.header.file_name.organization = ("progress_pipeline",)
    m.header.file_description.description = ("ViewDefinition [ReferenceView]",)

    def point(xyz):
        return m.createIfcCartesianPoint([float(v) for v in xyz])

    origin = m.createIfcAxis2Placement3D(point((0.0, 0.0, 0.0)))
    context = m.createIfcGeometricRepresentationContext(None, "Model", 3, 1.0e-5, origin, None)
    body = m.createIfcGeometricRepresentationSubContext(
        "Body", "Model", None, None, None, None, context, None, "MODEL_VIEW", None
    )
    metre = m.createIfcSIUnit(None, "LENGTHUNIT", None, "METRE")
    units = m.createIfcUnitAssignment(
        [
            metre,
            m.createIfcSIUnit(None, "PLANEANGLEUNIT", None, "RADIAN"),
            m.createIfcSIUnit(None, "TIMEUNIT", None, "SECOND"),
        ]
    )
    project = m.createIfcProject(_guid("project"), None, name, None, None, None, None, [context], units)

    # Design frame -> CRS: x axis along the bearing (design x points to grid (sin b, cos b)).
    b = math.radians(georef.bearing_deg)
    crs = m.createIfcProjectedCRS(CRS_NAME, "NAD83 / UTM zone 10N", "NAD83", None, "UTM", "10N", metre)
    m.createIfcMapConversion(
        context,
        crs,
        float(georef.origin[0]),
        float(georef.origin[1]),
        float(georef.origin[2]),
        math.sin(b),
        math.cos(b),
        1.0,
    )

    site_place = m.createIfcLocalPlacement(None, origin)
    site = m.createIfcSite(
        _guid("site"),
        None,
        "Truax Creek site",
        None,
        None,
        site_place,
        None,
        None,
        "ELEMENT",
        None,
        None,
        None,
        None,
        None,
    )
    bridge = m.createIfcBridge(
        _guid("bridge"),
        None,
        "Truax Creek bridge",
        None,
        None,
        m.createIfcLocalPlacement(site_place, origin),
        None,
        None,
        "ELEMENT",
        "GIRDER",
    )
    m.createIfcRelAggregates(_guid("aggregates/project"), None, None, None, project, [site])
    m.createIfcRelAggregates(_guid("aggregates/site"), None, None, None, site, [bridge])
    parts = {}
    for key, (part_name, kind) in PARTS.items():
        parts[key] = m.createIfcBridgePart(
            _guid(f"part/{key}"),
            None,
            part_name,
            None,
            None,
            m.createIfcLocalPlacement(site_place, origin),
            None,
            None,
            "ELEMENT",
            "LONGITUDINAL",
            kind,
        )
    m.createIfcRelAggregates(_guid("aggregates/bridge"), None, None, None, bridge, list(parts.values()))

    products, contained = {}, {k: [] for k in PARTS}
    for element, (vertices, faces) in design_elements(layout).items():
        cls, predefined, object_type, part = ELEMENT_CLASSES[element]
        coords = m.createIfcCartesianPointList3D([[float(v) for v in row] for row in np.asarray(vertices)])
        faceset = m.createIfcTriangulatedFaceSet(
            coords, None, True, [[int(i) + 1 for i in f] for f in np.asarray(faces)]
        )
        shape = m.createIfcShapeRepresentation(body, "Body", "Tessellation", [faceset])
        product = m.create_entity(
            cls,
            GlobalId=_guid(f"element/{element}"),
            Name=element,
            ObjectType=object_type,
            ObjectPlacement=m.createIfcLocalPlacement(site_place, origin),
            Representation=m.createIfcProductDefinitionShape(None, None, [shape]),
            PredefinedType=predefined,
        )
        products[element] = product
        contained[part].append(product)
    for key, items in contained.items():
        m.createIfcRelContainedInSpatialStructure(_guid(f"contained/{key}"), None, None, None, items, parts[key])

    schedule = m.createIfcWorkSchedule(
        _guid("schedule"),
        None,
        "Truax Creek construction (Table 5.4)",
        None,
        None,
        "WS-1",
        "2018-06-01T00:00:00",
        None,
        None,
        None,
        None,
        "2018-05-28T00:00:00",
        None,
        "PLANNED",
    )
    m.createIfcRelDeclares(_guid("declares/schedule"), None, None, None, project, [schedule])
    tasks, last = [], {}
    for k, (element, task_name, start, finish) in enumerate(plan_tasks()):
        days = (finish - start).days + 1
        time = m.createIfcTaskTime(None, None, None, "WORKTIME", f"P{days}D", f"{start}T08:00:00", f"{finish}T17:00:00")
        task = m.createIfcTask(
            _guid(f"task/{task_name}"),
            None,
            task_name,
            None,
            None,
            f"T{k + 1:03d}",
            None,
            None,
            None,
            False,
            None,
            time,
            "CONSTRUCTION",
        )
        m.createIfcRelAssignsToProduct(_guid(f"output/{task_name}"), None, None, None, [task], None, products[element])
        tasks.append(task)
        last[element] = (task, start, finish)
    m.createIfcRelAssignsToControl(_guid("schedule/tasks"), None, None, None, tasks, None, schedule)
    for pred, succ in PRECEDENCE:
        a, _a_start, a_finish = last[pred]
        c, c_start, c_finish = last[succ]
        if a_finish < c_start:
            kind = "FINISH_START"
        elif a_finish <= c_finish:
            kind = "FINISH_FINISH"
        else:
            raise ValueError(f"the plan has {pred} finish after {succ}")
        lag = m.createIfcLagTime(None, None, None, m.createIfcDuration("P0D"), "WORKTIME")
        m.createIfcRelSequence(_guid(f"sequence/{pred}/{succ}"), None, None, None, a, c, lag, kind, None)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    m.write(str(tmp))
    tmp.replace(path)
    return path
