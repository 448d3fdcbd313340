"""The CRS a scan file declares: the real fixtures (each unit read off the file's own WKT or GeoTIFF keys,
see ../shared/fixtures/README.md) and small records with known answers."""

from __future__ import annotations

import struct

import laspy
import numpy as np
import pytest

from progress_pipeline.io.crs import (
    NO_CRS,
    crs_from_geokeys,
    crs_from_wkt,
    las_crs,
    parse_wkt,
    unit_family,
    unit_from_name,
)
from progress_pipeline.io.scans import write_las
from progress_pipeline_tests.conftest import FIXTURES, requires_fixtures

# file -> (source, horizontal unit, vertical unit, EPSG code, name), as the files' records state them.
FIXTURE_CRS = {
    # WKT PROJCS ... UNIT["US survey foot",0.3048006096012192,AUTHORITY["EPSG","9003"]] with a nested VERTCS
    # whose UNIT["US survey foot",1.0] has a wrong factor (the name decides).
    "1_4_w_evlr.laz": ("wkt", "us-ft", "us-ft", 2903, "NAD83(HARN) / New Mexico Central (ftUS)"),
    "4_6_crop.las": ("geotiff", "us-ft", "us-ft", 2903, None),  # 3072 = 2903, 3076 = 4099 = 9003
    # COMPD_CS: the PROJCS in metre, the VERT_CS in US survey feet.
    "autzen-bmx-2010.las": ("wkt", "m", "us-ft", 2991, "NAD83 / Oregon LCC (m) + NAVD88 height (ftUS)"),
    "autzen-bmx-2023.las": ("wkt", "m", "us-ft", 2991, "NAD83 / Oregon LCC (m) + NAVD88 height (ftUS)"),
    "simple.copc.laz": ("wkt", "m", "us-ft", 2991, "NAD83 / Oregon LCC (m) + NAVD88 height (ftUS)"),
    # LAS 1.2 with both: the GeoTIFF keys count (3076 = 9002, international foot; the WKT agrees, UNIT["foot",0.3048]).
    "autzen_trim.laz": ("geotiff", "ft", None, None, "NAD_1983_HARN_Lambert_Conformal_Conic"),
    # LAS 1.4 format 6 with both: the WKT counts (UNIT["Foot_US",0.3048006...]); its GeoTIFF 3076 also says 9003.
    "file_with_both_wkt_and_geotiff_vlrs.las": ("wkt", "us-ft", None, None, "NAD83_2011_Nebraska_ft"),
    "las_with_several_extra_byte_bloc.laz": ("wkt", "m", None, 2154, "RGF93 / Lambert-93"),  # WKT2 LENGTHUNIT
    "lone-star.laz": ("geotiff", "degree", None, 4326, None),  # keys: geographic 4326 only (the data are UTM)
    # 3072 = 26995 (a metre state plane code) but 3076 = 9003: the unit key wins, as the citation says (Feet).
    "mvk-thin.las": ("geotiff", "us-ft", "us-ft", 26995, "NAD_1983_StatePlane_Mississippi_West_FIPS_2302_Feet"),
    "plane.laz": ("geotiff", "m", None, None, None),  # user-defined projection, 3076 = 9001
    "simple1_4.las": ("wkt", "degree", None, None, "Geographic Coordinate System"),  # format 7: WKT (GEOGCS)
    "extrabytes.las": (None, None, None, None, None),
    "simple.las": (None, None, None, None, None),
    "simple.laz": (None, None, None, None, None),
    "vegetation_1_3.las": (None, None, None, None, None),
}


@requires_fixtures
@pytest.mark.parametrize("name", sorted(FIXTURE_CRS))
def test_real_fixtures_crs_units_read_off_their_wkt_or_geotiff_records(name):
    path = FIXTURES / "las" / name
    if not path.exists():
        pytest.skip(f"{path} not found")
    crs = las_crs(path)
    assert (crs.source, crs.horizontal_unit, crs.vertical_unit, crs.epsg, crs.name) == FIXTURE_CRS[name]


@requires_fixtures
def test_every_las_fixture_has_its_crs_listed():
    """A fixture added to the folder must be added here too (its units checked by hand)."""
    present = {p.name for p in (FIXTURES / "las").glob("*.la[sz]")}
    assert present <= set(FIXTURE_CRS), present - set(FIXTURE_CRS)


def test_wkt2_compound_crs_gives_projected_and_vertical_units_not_the_ellipsoids():
    wkt = (
        'COMPOUNDCRS["NAD83(2011) / Oregon North (ft) + NAVD88 height (ft)",'
        'PROJCRS["NAD83(2011) / Oregon North (ft)",BASEGEOGCRS["NAD83(2011)",DATUM["NAD83 (National Spatial '
        'Reference System 2011)",ELLIPSOID["GRS 1980",6378137,298.257222101,LENGTHUNIT["metre",1]]]],'
        'CONVERSION["SPCS83 Oregon North zone (International feet)",METHOD["Lambert Conic Conformal (2SP)"],'
        'PARAMETER["Easting at false origin",8202099.738,LENGTHUNIT["foot",0.3048]]],'
        'CS[Cartesian,2],AXIS["easting (X)",east,ORDER[1],LENGTHUNIT["foot",0.3048,ID["EPSG",9002]]],'
        'AXIS["northing (Y)",north,ORDER[2],LENGTHUNIT["foot",0.3048,ID["EPSG",9002]]],ID["EPSG",6884]],'
        'VERTCRS["NAVD88 height (ft)",VDATUM["North American Vertical Datum 1988"],CS[vertical,1],'
        'AXIS["gravity-related height (H)",up,LENGTHUNIT["foot",0.3048,ID["EPSG",9002]]],ID["EPSG",8228]]]'
    )
    crs = crs_from_wkt(wkt)
    assert (crs.horizontal_unit, crs.vertical_unit, crs.epsg, crs.source) == ("ft", "ft", 6884, "wkt")
    assert crs.name == "NAD83(2011) / Oregon North (ft) + NAVD88 height (ft)"
    assert crs.describe() == "NAD83(2011) / Oregon North (ft) + NAVD88 height (ft), EPSG:6884"


def test_wkt1_unit_told_by_factor_when_its_name_is_unknown():
    wkt = 'PROJCS["x",GEOGCS["g",UNIT["degree",0.0174532925199433]],UNIT["Pied",0.30480060960121924]]'
    assert crs_from_wkt(wkt).horizontal_unit == "us-ft"
    other = crs_from_wkt('PROJCS["x",UNIT["Clarke foot",0.3047972654]]').horizontal_unit
    assert other == "Clarke foot (0.3047972654 m)" and unit_family(other) is None


@pytest.mark.parametrize("text", ["", "not wkt at all", 'PROJCS["x",UNIT["metre",1]', "]]["])
def test_unreadable_wkt_is_a_crs_of_unknown_units_not_an_error(text):
    crs = crs_from_wkt(text)
    assert (crs.source, crs.horizontal_unit, crs.vertical_unit) == ("wkt", None, None)


def test_wkt_parser_keeps_bare_words_and_quoted_quotes():
    root = parse_wkt('AXIS["a ""b""",EAST]')
    assert root.keyword == "AXIS" and root.args == ['a "b"', "EAST"]


@pytest.mark.parametrize(
    "name, unit",
    [("metre", "m"), ("Meter", "m"), ("foot", "ft"), ("Foot_US", "us-ft"), ("US survey foot", "us-ft"),
     ("ftUS", "us-ft"), ("U.S. Foot", "us-ft"), ("Degree", None)],
)  # fmt: skip
def test_unit_names(name, unit):
    assert unit_from_name(name) == unit


def _geokeys(*keys: tuple[int, int, int, int]) -> bytes:
    shorts = [1, 1, 0, len(keys)] + [v for key in keys for v in key]
    return struct.pack(f"<{len(shorts)}H", *shorts)


def test_geotiff_projected_code_alone_decides_only_for_metre_ranges():
    utm = crs_from_geokeys(_geokeys((1024, 0, 1, 1), (3072, 0, 1, 32610)))
    assert (utm.horizontal_unit, utm.epsg) == ("m", 32610)
    state_plane_ft = crs_from_geokeys(_geokeys((1024, 0, 1, 1), (3072, 0, 1, 2269)))  # Oregon North (ft)
    assert (state_plane_ft.horizontal_unit, state_plane_ft.epsg) == (None, 2269)  # not guessed
    keyed = crs_from_geokeys(_geokeys((3072, 0, 1, 32610), (3076, 0, 1, 9002), (4099, 0, 1, 9001)))
    assert (keyed.horizontal_unit, keyed.vertical_unit) == ("ft", "m")
    odd = crs_from_geokeys(_geokeys((3076, 0, 1, 9005)))
    assert odd.horizontal_unit == "EPSG unit 9005" and unit_family(odd.horizontal_unit) is None


def test_geotiff_citation_names_the_crs():
    text = b"NAD83 / Oregon North (ft)|\x00"
    crs = crs_from_geokeys(_geokeys((3072, 0, 1, 2269), (3073, 34737, len(text) - 1, 0), (3076, 0, 1, 9002)), text)
    assert crs.describe() == "NAD83 / Oregon North (ft), EPSG:2269"


def test_a_truncated_key_directory_reads_the_keys_it_holds():
    data = _geokeys((3076, 0, 1, 9003), (4099, 0, 1, 9003))[:-8]  # the second key cut off
    assert crs_from_geokeys(data).horizontal_unit == "us-ft"
    assert crs_from_geokeys(b"\x01").horizontal_unit is None


def test_written_las_carries_the_wkt_given_and_none_without(tmp_path):
    points = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    plain = tmp_path / "plain.las"
    write_las(plain, points, np.zeros(3))
    assert las_crs(plain) == NO_CRS
    wkt = 'PROJCS["NAD83 / Oregon North (ft)",UNIT["foot",0.3048,AUTHORITY["EPSG","9002"]],AUTHORITY["EPSG","2269"]]'
    tagged = tmp_path / "tagged.laz"
    vlr = laspy.vlrs.known.WktCoordinateSystemVlr(wkt)
    write_las(tagged, points, np.zeros(3), vlrs=[vlr])
    crs = las_crs(tagged)
    assert (crs.horizontal_unit, crs.epsg, crs.source) == ("ft", 2269, "wkt")
