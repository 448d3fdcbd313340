"""progress_pipeline.io.tables: project.toml, schedule, precedence and control points, with every error."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd
import pytest

from progress_pipeline import config
from progress_pipeline.config import ProjectConfig, RegistrationConfig, SamplingConfig, Thresholds
from progress_pipeline.errors import ConfigError, InputError
from progress_pipeline.io.tables import (
    read_control_points,
    read_precedence,
    read_project_toml,
    read_schedule,
    write_csv_atomic,
)

ELEMENTS = ["abutment-a", "abutment-b", "deck", "parapet"]


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------------------------------ project.toml


def test_toml_defaults(tmp_path):
    cfg = read_project_toml(_write(tmp_path, "project.toml", 'name = "truax-creek"\n'))
    assert cfg == ProjectConfig(name="truax-creek")
    assert cfg.method == config.DEFAULT_METHOD and cfg.units == "m" and cfg.unit_scale == 1.0


def test_toml_full(tmp_path):
    text = """
name = "truax-creek-2"
units = "us-ft"
method = "spr811"
[registration]
coarse = "none"
icp_tolerance = 1e-7
icp_max_iterations = 50
crop_margin = 0
[thresholds]
match = 0.05
cluster = 2          # an integer is a number too
top_slice = 0.1
successor_complete = 90
min_matches = 100
max_rmse = 0.04
[sampling]
spacing = 0.02
"""
    cfg = read_project_toml(_write(tmp_path, "project.toml", text))
    assert cfg == ProjectConfig(
        name="truax-creek-2",
        units="us-ft",
        method="spr811",
        registration=RegistrationConfig(coarse="none", icp_tolerance=1e-7, icp_max_iterations=50, crop_margin=0.0),
        thresholds=Thresholds(
            match=0.05, cluster=2.0, top_slice=0.1, successor_complete=90.0, min_matches=100, max_rmse=0.04
        ),
        sampling=SamplingConfig(spacing=0.02),
    )
    assert isinstance(cfg.thresholds.cluster, float) and isinstance(cfg.thresholds.min_matches, int)
    assert cfg.unit_scale == pytest.approx(1200 / 3937)


def test_method_names_are_listed_once_and_each_builds_its_method():
    from progress_pipeline.method import build_method

    for name in config.METHODS:
        assert build_method(ProjectConfig(name="p", method=name)).name == name


@pytest.mark.parametrize(
    "text, message",
    [
        ('name = "p"\nfoo = 1\n', "unknown key 'foo'"),
        ('name = "p"\n[thresholds]\nfoo = 1\n', "unknown key 'thresholds.foo'"),
        ('name = "p"\n[registration]\nicp = 1\n', "unknown key 'registration.icp'"),
        ('name = "p"\n[output]\nx = 1\n', "unknown key 'output'"),
        ('name = "p"\n[thresholds]\nmatch = -1\n', "thresholds.match must be a number > 0 and <= 0.5, got -1"),
        ('name = "p"\n[thresholds]\nmatch = "7cm"\n', "thresholds.match must be a number > 0 and <= 0.5, got '7cm'"),
        ('name = "p"\n[thresholds]\nmatch = true\n', "thresholds.match must be a number > 0 and <= 0.5, got True"),
        ('name = "p"\n[thresholds]\nmatch = nan\n', "thresholds.match must be a number > 0 and <= 0.5, got nan"),
        ('name = "p"\n[thresholds]\ncluster = 0\n', "thresholds.cluster must be a number > 0 and <= 20, got 0"),
        (
            'name = "p"\n[thresholds]\nsuccessor_complete = 101\n',
            "thresholds.successor_complete must be a number from 0 to 100",
        ),
        ('name = "p"\n[thresholds]\nmin_matches = 2.5\n', "thresholds.min_matches must be a positive integer, got 2.5"),
        ('name = "p"\n[thresholds]\nmin_matches = 0\n', "thresholds.min_matches must be a positive integer, got 0"),
        ('name = "p"\n[thresholds]\nmax_rmse = 0\n', "thresholds.max_rmse must be a number > 0 and <= 0.5"),
        (
            'name = "p"\n[registration]\ncoarse = "manual"\n',
            "registration.coarse must be one of control-points, none, auto",
        ),
        ('name = "p"\n[registration]\nicp_tolerance = 0\n', "registration.icp_tolerance must be a number > 0 and <= 1"),
        (
            'name = "p"\n[registration]\nicp_max_iterations = -3\n',
            "registration.icp_max_iterations must be an integer > 0 and <= 100000",
        ),
        (
            'name = "p"\n[registration]\ncrop_margin = -0.5\n',
            "registration.crop_margin must be a number from 0 to 100, got -0.5",
        ),
        ('name = "p"\n[sampling]\nspacing = 2\n', "sampling.spacing must be a number > 0 and <= 1"),
        ('name = "p"\n[sampling]\nspacing = 0\n', "sampling.spacing must be a number > 0 and <= 1"),
        ('name = "p"\nthresholds = 3\n', "thresholds must be a table"),
        ('name = "p"\nunits = "yards"\n', "units must be one of m, ft, us-ft, got 'yards'"),
        ('name = "p"\nmethod = "magic"\n', "method must be one of"),
        ('name = "Truax Creek"\n', "name must match [a-z0-9-]+"),
        ('name = "-"\n', "name must match [a-z0-9-]+"),
        ('name = "p"\n[thresholds]\nmatch = 1000\n', "thresholds.match must be a number > 0 and <= 0.5, got 1000"),
        ('name = "p"\n[coverage]\ncell = -1\n', "coverage.cell must be a number > 0 and <= 5, got -1"),
        (
            'name = "p"\n[coverage]\nregistration_stages = "x"\n',
            "coverage.registration_stages must be a list of positive numbers",
        ),
        ("name = 5\n", "name must match"),
        ('units = "m"\n', "missing required key 'name'"),
    ],
)
def test_toml_errors(tmp_path, text, message):
    path = _write(tmp_path, "project.toml", text)
    with pytest.raises(ConfigError) as err:
        read_project_toml(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_toml_invalid_syntax_is_one_line(tmp_path):
    path = _write(tmp_path, "project.toml", 'name = "p"\n[thresholds\nmatch = 0.07\n')
    with pytest.raises(ConfigError, match="invalid TOML") as err:
        read_project_toml(path)
    assert "\n" not in str(err.value) and "project.toml" in str(err.value)


def test_toml_missing(tmp_path):
    with pytest.raises(InputError, match="project.toml: file not found") as err:
        read_project_toml(tmp_path / "project.toml")
    assert not isinstance(err.value, ConfigError)


# ------------------------------------------------------------------------------------------- schedule


def test_schedule(tmp_path):
    path = _write(
        tmp_path,
        "schedule.csv",
        "\ufeffelement , date,planned_poc\n"  # BOM and stray spaces, as spreadsheets write them
        "deck,2018-07-06,50\n"
        "\n"
        "deck, 2018-06-22 ,0\n"
        "abutment-a,2018-06-22,100.0\n",
    )
    df = read_schedule(path, ELEMENTS)
    assert list(df.columns) == ["element", "date", "planned_poc"]
    assert df.to_dict("records") == [
        {"element": "abutment-a", "date": dt.date(2018, 6, 22), "planned_poc": 100.0},
        {"element": "deck", "date": dt.date(2018, 6, 22), "planned_poc": 0.0},
        {"element": "deck", "date": dt.date(2018, 7, 6), "planned_poc": 50.0},
    ]
    assert df["planned_poc"].dtype == np.float64
    assert all(type(d) is dt.date for d in df["date"])


def test_schedule_header_only_is_empty(tmp_path):
    df = read_schedule(_write(tmp_path, "schedule.csv", "element,date,planned_poc\n"), ELEMENTS)
    assert df.empty and list(df.columns) == ["element", "date", "planned_poc"]


@pytest.mark.parametrize(
    "body, message",
    [
        ("deck,2018-06-22,0\nFoo,2018-06-22,0\n", "line 3: unknown element 'Foo' (not in design/)"),
        ("deck,22/06/2018,0\n", "line 2: bad date '22/06/2018'; expected YYYY-MM-DD"),
        ("deck,2018-02-30,0\n", "line 2: bad date '2018-02-30'"),
        ("deck,20180622,0\n", "line 2: bad date '20180622'"),
        ("deck,2018-06-22,101\n", "line 2: planned_poc must be a number from 0 to 100, got '101'"),
        ("deck,2018-06-22,-1\n", "line 2: planned_poc must be a number from 0 to 100"),
        ("deck,2018-06-22,half\n", "line 2: planned_poc must be a number from 0 to 100, got 'half'"),
        ("deck,2018-06-22,nan\n", "line 2: planned_poc must be a number from 0 to 100, got 'nan'"),
        ("deck,2018-06-22,\n", "line 2: planned_poc must be a number from 0 to 100, got ''"),
        (
            "deck,2018-06-22,0\ndeck,2018-07-06,10\ndeck,2018-06-22,5\n",
            "line 4: duplicate row for 'deck' on 2018-06-22 (first on line 2)",
        ),
        ("deck,2018-06-22\n", "line 2: expected 3 fields, got 2"),
    ],
)
def test_schedule_errors(tmp_path, body, message):
    path = _write(tmp_path, "schedule.csv", "element,date,planned_poc\n" + body)
    with pytest.raises(InputError) as err:
        read_schedule(path, ELEMENTS)
    assert str(err.value).startswith(f"{path}: {message}")


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "empty file; expected the header element,date,planned_poc"),
        ("element,day,planned_poc\n", "line 1: header must be element,date,planned_poc, got element,day,planned_poc"),
        ("deck,2018-06-22,0\n", "line 1: header must be element,date,planned_poc"),
    ],
)
def test_schedule_header_errors(tmp_path, text, message):
    path = _write(tmp_path, "schedule.csv", text)
    with pytest.raises(InputError, match="schedule.csv") as err:
        read_schedule(path, ELEMENTS)
    assert message in str(err.value)


def test_schedule_missing(tmp_path):
    with pytest.raises(InputError, match="schedule.csv: file not found"):
        read_schedule(tmp_path / "schedule.csv", ELEMENTS)


# ----------------------------------------------------------------------------------------- precedence


def test_precedence(tmp_path):
    path = _write(
        tmp_path,
        "precedence.csv",
        "predecessor,successor\nabutment-a,deck\nabutment-b,deck\ndeck,parapet\nabutment-a,deck\n",
    )
    assert read_precedence(path, ELEMENTS) == (("abutment-a", "deck"), ("abutment-b", "deck"), ("deck", "parapet"))


@pytest.mark.parametrize(
    "body, message",
    [
        ("deck,Foo\n", "line 2: unknown element 'Foo' (not in design/)"),
        ("deck,deck\n", "line 2: element 'deck' cannot precede itself"),
        ("abutment-a,deck\ndeck,abutment-a\n", "precedence cycle: abutment-a -> deck -> abutment-a"),
        (
            "parapet,abutment-a\nabutment-a,deck\nabutment-b,deck\ndeck,parapet\n",
            "precedence cycle: parapet -> abutment-a -> deck -> parapet",
        ),
    ],
)
def test_precedence_errors(tmp_path, body, message):
    path = _write(tmp_path, "precedence.csv", "predecessor,successor\n" + body)
    with pytest.raises(InputError) as err:
        read_precedence(path, ELEMENTS)
    assert str(err.value) == f"{path}: {message}"


def test_precedence_bad_header(tmp_path):
    path = _write(tmp_path, "precedence.csv", "before,after\ndeck,parapet\n")
    with pytest.raises(InputError, match="precedence.csv: line 1: header must be predecessor,successor"):
        read_precedence(path, ELEMENTS)


# ------------------------------------------------------------------------------------- control points

CP_HEADER = "design_x,design_y,design_z,scan_x,scan_y,scan_z\n"


def test_control_points_scaled_to_metres(tmp_path):
    rows = [
        (7_612_345.125, 690_123.5, 250.0, 1000.0, 2000.0, 50.0),
        (7_612_445.125, 690_123.5, 251.0, 1100.0, 2000.0, 51.0),
        (7_612_345.125, 690_223.5, 252.0, 1000.0, 2100.0, 52.0),
        (7_612_395.125, 690_173.5, 260.0, 1050.0, 2050.0, 60.0),
    ]
    path = _write(tmp_path, "control_points.csv", CP_HEADER + "".join(",".join(map(str, r)) + "\n" for r in rows))
    cp = read_control_points(path, 0.3048)
    arr = np.array(rows) * 0.3048
    assert cp.design.dtype == np.float64 and cp.design.shape == (4, 3)
    np.testing.assert_allclose(cp.design, arr[:, :3], rtol=0, atol=1e-9)
    np.testing.assert_allclose(cp.scan, arr[:, 3:], rtol=0, atol=1e-9)
    assert cp.source == path


@pytest.mark.parametrize(
    "body, message",
    [
        ("0,0,0,0,0,0\n1,0,0,1,0,0\n", "needs at least 3 control point pairs, got 2"),
        ("0,0,0,0,0,0\n10,0,0,10,0,0\n20,0,0,20,0,0\n", "the design control points are (nearly) collinear"),
        # 1 cm off a 20 m line: still collinear for a rigid fit
        ("0,0,0,0,0,0\n10,0.01,0,10,0,0\n20,0,0,20,5,0\n", "the design control points are (nearly) collinear"),
        ("0,0,0,0,0,0\n10,0,0,10,0,0\n0,10,0,20,0,0\n", "the scan control points are (nearly) collinear"),
        ("0,0,0,0,0,0\n10,0,0,10,x,0\n0,10,0,0,10,0\n", "line 3: scan_y must be a number, got 'x'"),
        ("0,0,0,0,0,0\n10,0,0,10,0,inf\n0,10,0,0,10,0\n", "line 3: scan_z must be a number, got 'inf'"),
        ("0,0,0,0,0\n", "line 2: expected 6 fields, got 5"),
    ],
)
def test_control_point_errors(tmp_path, body, message):
    path = _write(tmp_path, "control_points.csv", CP_HEADER + body)
    with pytest.raises(InputError) as err:
        read_control_points(path, 1.0)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_write_csv_atomic(tmp_path):
    df = pd.DataFrame({"element": ["deck", "wing"], "poc": [50.0, None]})
    path = tmp_path / "export" / "poc.csv"
    write_csv_atomic(df, path)
    write_csv_atomic(df, path)  # replaces
    assert path.read_text() == "element,poc\ndeck,50.0\nwing,\n"
    assert [p.name for p in path.parent.iterdir()] == ["poc.csv"]
