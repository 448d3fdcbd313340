"""The coordinate reference system a LAS/LAZ file declares, and the units of its coordinates.

Two encodings exist (LAS 1.4 R15, section 2.5): an OGC WKT record (``LASF_Projection`` 2112; WKT1 ``UNIT[...]``
or WKT2 ``LENGTHUNIT[...]``), which LAS 1.4 files with the header's WKT bit (and every file of point format
6-10) use, and the GeoTIFF key directory (``LASF_Projection`` 34735, with its ASCII and double parameter
records 34737 / 34736) of LAS 1.0-1.3. Which one counts follows the specification: the WKT when the WKT bit
is set or the point format is 6 or above, the GeoTIFF keys otherwise; when only the other one is there, that
one. No CRS database is needed (nor installed): a unit is told from the record itself.

- WKT: the horizontal unit is the ``UNIT`` / ``LENGTHUNIT`` that is a direct child of the first projected CRS
  (``PROJCS`` / ``PROJCRS``; in WKT2 possibly inside its ``AXIS`` nodes), never the ellipsoid's or a
  parameter's; the vertical unit that of a ``VERT_CS`` / ``VERTCS`` / ``VERTCRS`` anywhere (a compound CRS, or
  the ``VERTCS`` some writers nest in the ``PROJCS``). A unit is known by its EPSG code (9001 metre, 9002
  foot, 9003 US survey foot), else its name, else its factor to metres. A geographic CRS has degrees.
- GeoTIFF: ``ProjLinearUnitsGeoKey`` (3076) and ``VerticalUnitsGeoKey`` (4099) with the same EPSG unit codes.
  Without 3076, ``ProjectedCSTypeGeoKey`` (3072) decides only for codes whose unit is metres by their EPSG
  range (UTM zones: WGS 84 32601-32660 / 32701-32760, NAD83 26901-26923, NAD27 26701-26722, ETRS89
  25828-25838; NAD83 state plane in metres 26929-26998 and 32100-32161; Lambert-93 2154; Web Mercator 3857);
  any other code leaves the unit unknown rather than guessed. 3076 wins over 3072's range (a state plane
  code in metres with ``3076 = 9003`` is in US survey feet, as its citation says).
"""

from __future__ import annotations

import re
import struct
from dataclasses import asdict, dataclass
from pathlib import Path

import laspy

from ..errors import InputError
from .scans import _open_las

METRE, FOOT, US_FOOT, DEGREE = "m", "ft", "us-ft", "degree"
EPSG_UNITS = {9001: METRE, 9002: FOOT, 9003: US_FOOT, 9102: DEGREE, 9122: DEGREE}
UNIT_FACTORS = {METRE: 1.0, FOOT: 0.3048, US_FOOT: 1200.0 / 3937.0}
UNIT_NAMES = {METRE: "metres", FOOT: "feet", US_FOOT: "US survey feet", DEGREE: "degrees"}

WKT_RECORD, GEOKEYS_RECORD, GEODOUBLES_RECORD, GEOASCII_RECORD = 2112, 34735, 34736, 34737
PROJECTION_USER = "LASF_Projection"

# Projected CRS codes whose unit is metres by their EPSG range (the only ones told without a database).
_METRE_PCS = (
    (32601, 32660),
    (32701, 32760),
    (26901, 26923),
    (26701, 26722),
    (25828, 25838),
    (26929, 26998),
    (32100, 32161),
    (2154, 2154),
    (3857, 3857),
)
_USER_DEFINED = 32767


@dataclass(frozen=True)
class ScanCRS:
    """What a scan file says of its coordinates. Units are ``m``, ``ft`` (international), ``us-ft``, ``degree``
    or another unit's description; None where the file does not say."""

    name: str | None = None
    epsg: int | None = None  # the horizontal (projected or geographic) CRS's code, when the file gives one
    horizontal_unit: str | None = None
    vertical_unit: str | None = None
    source: str | None = None  # "wkt" | "geotiff" | None (no CRS in the file)

    def describe(self) -> str:
        """``NAD83 / Oregon LCC (m), EPSG:2991``; ``EPSG:2903``; ``no CRS``."""
        parts = [p for p in (self.name, f"EPSG:{self.epsg}" if self.epsg else None) if p]
        return ", ".join(parts) if parts else ("a CRS without a name" if self.source else "no CRS")

    def to_dict(self) -> dict:
        return asdict(self)


NO_CRS = ScanCRS()


def unit_family(unit: str | None) -> str | None:
    """``metre`` or ``foot`` (international and US survey feet differ by 2 ppm: one family) or None."""
    if unit == METRE:
        return "metre"
    if unit in (FOOT, US_FOOT):
        return "foot"
    return None


def unit_name(unit: str | None) -> str:
    return UNIT_NAMES.get(unit, unit or "unknown units")


# ---------------------------------------------------------------------------------------------------- LAS


def las_crs(path: Path) -> ScanCRS:
    """The CRS a LAS/LAZ file declares (its header and (E)VLRs only: no point is read)."""
    with _open_las(Path(path)) as reader:
        return header_crs(reader.header)


def header_crs(header: laspy.LasHeader) -> ScanCRS:
    records = list(header.vlrs) + list(header.evlrs or [])

    def payload(record_id: int) -> bytes | None:
        found = [v for v in records if v.record_id == record_id]
        found.sort(key=lambda v: v.user_id != PROJECTION_USER)  # the standard's record first (liblas copies)
        return found[0].record_data_bytes() if found else None

    wkt, keys = payload(WKT_RECORD), payload(GEOKEYS_RECORD)
    wkt_first = bool(header.global_encoding.wkt) or header.point_format.id >= 6
    if wkt is not None and (wkt_first or keys is None):
        return crs_from_wkt(wkt.decode("utf-8", errors="replace"))
    if keys is not None:
        return crs_from_geokeys(keys, payload(GEOASCII_RECORD), payload(GEODOUBLES_RECORD))
    return NO_CRS


# ---------------------------------------------------------------------------------------------------- WKT


@dataclass
class _Node:
    keyword: str
    args: list  # str (quoted), float, bare words (str), _Node


_TOKEN = re.compile(
    r'\s*(?:"((?:[^"]|"")*)"|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|([A-Za-z_][\w.]*)|([\[\]()])|(,))'
)


def parse_wkt(text: str) -> _Node | None:
    """The WKT's tree (keyword, arguments), or None when it is not WKT."""
    text = text.replace("\x00", "").strip()
    pos, stack, root = 0, [], None
    pending: str | None = None  # a bare word: a keyword if a bracket follows, else a value (EAST)
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if not m:
            return None
        pos = m.end()
        quoted, number, word, bracket, _comma = m.groups()
        if word is not None:
            if pending is not None and stack:
                stack[-1].args.append(pending)
            pending = word
            continue
        if bracket in ("[", "("):
            if pending is None:
                return None
            node = _Node(pending.upper(), [])
            pending = None
            if stack:
                stack[-1].args.append(node)
            elif root is None:
                root = node
            else:
                return root  # trailing text after the first tree
            stack.append(node)
            continue
        if pending is not None and stack:
            stack[-1].args.append(pending)
        pending = None
        if bracket in ("]", ")"):
            if not stack:
                return None
            stack.pop()
            if not stack:
                return root
        elif quoted is not None and stack:
            stack[-1].args.append(quoted.replace('""', '"'))
        elif number is not None and stack:
            stack[-1].args.append(float(number))
    return root if root is not None and not stack else None


_PROJECTED = ("PROJCS", "PROJCRS", "PROJECTEDCRS")
_GEOGRAPHIC = ("GEOGCS", "GEOGCRS", "GEOGRAPHICCRS", "GEODCRS", "GEODETICCRS")
_VERTICAL = ("VERT_CS", "VERTCS", "VERTCRS", "VERTICALCRS")
_UNITS = ("UNIT", "LENGTHUNIT")
_BASES = ("BASEGEOGCRS", "BASEGEODCRS", "BASEPROJCRS")


def _children(node: _Node, keywords) -> list[_Node]:
    return [a for a in node.args if isinstance(a, _Node) and a.keyword in keywords]


def _find(node: _Node, keywords) -> _Node | None:
    """The first node (depth first, document order) with one of ``keywords``, not inside a base CRS."""
    if node.keyword in keywords:
        return node
    for a in node.args:
        if isinstance(a, _Node) and a.keyword not in _BASES:
            found = _find(a, keywords)
            if found is not None:
                return found
    return None


def _epsg(node: _Node) -> int | None:
    for ident in _children(node, ("AUTHORITY", "ID")):
        if len(ident.args) >= 2 and str(ident.args[0]).upper() == "EPSG":
            try:
                return int(float(ident.args[1]))
            except ValueError:
                return None
    return None


def _unit_of(unit: _Node) -> str:
    code = _epsg(unit)
    if code in EPSG_UNITS:
        return EPSG_UNITS[code]
    name = str(unit.args[0]) if unit.args else ""
    by_name = unit_from_name(name)
    if by_name:
        return by_name
    factor = unit.args[1] if len(unit.args) > 1 and isinstance(unit.args[1], float) else None
    if factor is not None:
        for key, value in UNIT_FACTORS.items():
            if abs(factor - value) <= 1e-9 * value:
                return key
        return f"{name or 'unit'} ({factor:.10g} m)"
    return name or "unknown"


def unit_from_name(name: str) -> str | None:
    """``metre`` / ``Meter`` / ``m`` -> m; ``foot`` / ``international foot`` / ``ft`` -> ft; ``US survey foot``
    / ``Foot_US`` / ``ftUS`` / ``U.S. Foot`` -> us-ft; anything else None."""
    key = re.sub(r"[^a-z]", "", name.lower())
    if key in ("metre", "meter", "metres", "meters", "m"):
        return METRE
    if key in ("foot", "feet", "ft", "internationalfoot", "footinternational", "intlfoot", "footintl"):
        return FOOT
    if ("us" in key and ("foot" in key or "feet" in key or "ft" in key)) or key in ("surveyfoot", "surveyfeet"):
        return US_FOOT
    return None


def _direct_unit(node: _Node) -> str | None:
    units = _children(node, _UNITS)
    if not units:  # WKT2 may give each axis its unit
        for axis in _children(node, ("AXIS",)):
            units = _children(axis, _UNITS)
            if units:
                break
    if not units:
        cs = _children(node, ("CS",))
        units = _children(cs[0], _UNITS) if cs else []
    return _unit_of(units[0]) if units else None


def crs_from_wkt(text: str) -> ScanCRS:
    """A WKT1 or WKT2 CRS's name, EPSG code and units (``source`` is "wkt" even when it cannot be read)."""
    root = parse_wkt(text)
    if root is None:
        return ScanCRS(source="wkt")
    horizontal = _find(root, _PROJECTED)
    unit = _direct_unit(horizontal) if horizontal is not None else None
    if horizontal is None:
        horizontal = _find(root, _GEOGRAPHIC)
        unit = DEGREE if horizontal is not None else None
    vertical = _find(root, _VERTICAL)
    named = root if root.keyword not in _PROJECTED + _GEOGRAPHIC + _VERTICAL else horizontal or root
    name = named.args[0] if named.args and isinstance(named.args[0], str) else None
    epsg = (_epsg(horizontal) if horizontal is not None else None) or (_epsg(root) if root is not named else None)
    return ScanCRS(
        name=name or None,
        epsg=epsg,
        horizontal_unit=unit,
        vertical_unit=_direct_unit(vertical) if vertical is not None else None,
        source="wkt",
    )


# ------------------------------------------------------------------------------------------------- GeoTIFF

GT_MODEL_TYPE, GT_CITATION = 1024, 1026
GEOGRAPHIC_TYPE, GEOG_CITATION = 2048, 2049
PROJECTED_CS_TYPE, PCS_CITATION, PROJ_LINEAR_UNITS = 3072, 3073, 3076
VERTICAL_CS_TYPE, VERTICAL_CITATION, VERTICAL_UNITS = 4096, 4097, 4099
_MODEL_GEOGRAPHIC = 2


def geokeys(data: bytes) -> dict[int, tuple[int, int, int]]:
    """A GeoKeyDirectory record's keys: id -> (TIFF tag location, count, value or offset)."""
    n = len(data) // 2
    shorts = struct.unpack(f"<{n}H", data[: 2 * n])
    if len(shorts) < 4:
        return {}
    count = min(shorts[3], (len(shorts) - 4) // 4)
    keys = {}
    for k in range(count):
        key, location, n_values, value = shorts[4 + 4 * k : 8 + 4 * k]
        if key:
            keys.setdefault(key, (location, n_values, value))
    return keys


def _ascii(keys: dict, key: int, strings: bytes | None) -> str | None:
    if key not in keys or strings is None:
        return None
    location, count, offset = keys[key]
    if location != GEOASCII_RECORD:
        return None
    text = strings[offset : offset + count].decode("latin-1").replace("\x00", "").strip().strip("|").strip()
    text = text.split("|")[0].strip()
    if text.lower().startswith(("pcs name =", "gcs name =")):
        text = text.split("=", 1)[1].strip()
    return None if text.lower() in ("", "unknown", "unnamed") else text


def _short(keys: dict, key: int) -> int | None:
    if key not in keys:
        return None
    location, _count, value = keys[key]
    return value if location == 0 else None


def _epsg_unit(code: int | None) -> str | None:
    if code is None:
        return None
    return EPSG_UNITS.get(code, f"EPSG unit {code}")


def crs_from_geokeys(data: bytes, strings: bytes | None = None, doubles: bytes | None = None) -> ScanCRS:
    """A GeoTIFF key directory's CRS (``doubles`` is accepted for symmetry; no unit is read from it)."""
    keys = geokeys(data)
    pcs, gcs = _short(keys, PROJECTED_CS_TYPE), _short(keys, GEOGRAPHIC_TYPE)
    pcs = None if pcs in (None, 0, _USER_DEFINED) else pcs
    gcs = None if gcs in (None, 0, _USER_DEFINED) else gcs
    unit = _epsg_unit(_short(keys, PROJ_LINEAR_UNITS))
    if unit is None and pcs is not None and any(lo <= pcs <= hi for lo, hi in _METRE_PCS):
        unit = METRE
    projected = pcs is not None or PROJ_LINEAR_UNITS in keys or _short(keys, GT_MODEL_TYPE) == 1
    if unit is None and not projected and (gcs is not None or _short(keys, GT_MODEL_TYPE) == _MODEL_GEOGRAPHIC):
        unit = DEGREE
    name = _ascii(keys, PCS_CITATION, strings) or _ascii(keys, GT_CITATION, strings)
    if name is None and not projected:
        name = _ascii(keys, GEOG_CITATION, strings)
    return ScanCRS(
        name=name,
        epsg=pcs if pcs is not None else (gcs if not projected else None),
        horizontal_unit=unit,
        vertical_unit=_epsg_unit(_short(keys, VERTICAL_UNITS)),
        source="geotiff",
    )


# --------------------------------------------------------------------------------------------- the check


def check_crs_units(files, units: str) -> tuple[ScanCRS, list[str]]:
    """The CRS of a date's scan files (the first that declares one; LAS/LAZ only, ASCII has none), checked against
    the project's ``units``: a file whose CRS is in another unit family (metres vs feet), or whose plan and heights
    are in different families, fails with one line naming the file. Feet and US survey feet differ by 2 ppm: one
    family, no error, but a note (returned with the CRS). Degrees and unknown units are reported, not judged."""
    wanted = unit_family(units)
    found, notes = NO_CRS, []
    for path in files:
        path = Path(path)
        if path.suffix.lower() not in (".las", ".laz"):
            continue
        crs = las_crs(path)
        if crs.source is None:
            continue
        if found.source is None:
            found = crs
        plan, height = crs.horizontal_unit, crs.vertical_unit
        fam_plan, fam_height = unit_family(plan), unit_family(height)
        if fam_plan and fam_height and fam_plan != fam_height:
            raise InputError(
                path,
                f"its CRS ({crs.describe()}) has plan coordinates in {unit_name(plan)} and heights in "
                f'{unit_name(height)}: project.toml\'s one units = "{units}" cannot read both; convert the heights',
            )
        for unit, fam, what in ((plan, fam_plan, "is"), (height, fam_height, "has heights")):
            if fam and fam != wanted:
                raise InputError(
                    path,
                    f'its CRS ({crs.describe()}) {what} in {unit_name(unit)} but project.toml says units = "{units}"',
                )
        exact = plan if fam_plan else height
        if exact and unit_family(exact) and exact != units:
            notes.append(
                f'{path}: its CRS ({crs.describe()}) is in {unit_name(exact)}, project.toml says units = "{units}" '
                "(2 ppm apart: read as the project says)"
            )
    return found, notes
