"""Subject file loading, validation and scaling (exoapp.model.subject)."""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import pytest
import tomli_w

from exoapp.errors import ConfigError, InputError
from exoapp.model.subject import (DEFAULT_SUBJECT_FILE, Foot, Segment, Subject, load_subject,
                                  save_subject, subject_from_dict)


def _default_dict() -> dict:
    with open(DEFAULT_SUBJECT_FILE, "rb") as fh:
        return tomllib.load(fh)


def test_default_is_thesis_table_2():
    s = load_subject()
    assert s.thigh == Segment(0.5, 0.244, 10.0, 0.2431)
    assert s.shank == Segment(0.45, 0.279, 3.5, 0.0476)
    assert (s.foot.com_m, s.foot.mass_kg, s.foot.inertia_kgm2) == (0.08, 0.99, 0.005)
    # documented default: COM 70 deg CCW from the distal shank axis (forward, below ankle)
    assert s.foot.com_angle_rad == pytest.approx(math.radians(70.0))
    assert s.body_mass_kg > s.leg_mass_kg and s.height_m > 0.95
    assert load_subject(DEFAULT_SUBJECT_FILE) == s


def test_joint_damping_is_optional_and_shipped():
    assert load_subject().joint_damping_Nms_rad == 0.3       # the shipped file's assumption
    d = _default_dict()
    del d["joints"]
    assert subject_from_dict(d).joint_damping_Nms_rad == 0.0   # absent: a pure rigid leg
    s = dataclasses.replace(load_subject(), joint_damping_Nms_rad=0.7)
    assert subject_from_dict(s.to_dict()) == s


def test_subject_is_frozen():
    s = load_subject()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "x"  # type: ignore[misc]


def test_save_load_round_trip(tmp_path: Path):
    s = load_subject().scaled(height_m=1.73, mass_kg=68.2)
    p = tmp_path / "s.toml"
    save_subject(s, p)
    assert load_subject(p) == s
    assert subject_from_dict(s.to_dict()) == s


def _set(d: dict, dotted: str, value) -> None:
    *tables, key = dotted.split(".")
    for t in tables:
        d = d[t]
    if value is _DELETE:
        del d[key]
    else:
        d[key] = value


class _Deleted:
    def __repr__(self) -> str:   # a stable test id (pytest-xdist compares them)
        return "<deleted>"


_DELETE = _Deleted()

# (dotted key to change, new value, text the message must contain besides file and key)
BAD = [
    ("thigh.mass_kg", _DELETE, "missing"),
    ("foot.com_angle_rad", _DELETE, "missing"),
    ("name", _DELETE, "missing"),
    ("body", _DELETE, "missing"),
    ("thigh.mass_kg", "ten", "'ten'"),
    ("thigh.mass_kg", True, "True"),
    ("thigh.mass_kg", float("nan"), "nan"),
    ("shank.inertia_kgm2", float("inf"), "inf"),
    ("shank.length_m", -0.45, "-0.45"),
    ("foot.mass_kg", 0, "0"),
    ("thigh.com_m", 0.6, "0.6"),
    ("shank.com_m", 0.45, "0.45"),
    ("thigh.inertia_kgm2", 5.0, "5.0"),
    ("foot.com_angle_rad", 70.0, "70.0"),
    ("body.mass_kg", 12.0, "12.0"),
    ("body.height_m", 0.9, "0.9"),
    ("name", 3, "3"),
    ("thigh", 5, "5"),
    ("thigh.colour", "red", "'red'"),
    ("age", 40, "40"),
    ("joints.damping_Nms_rad", -0.3, "-0.3"),
    ("joints.damping_Nms_rad", 1e9, "1000000000.0"),
    ("joints.damping_Nms_rad", "0.3", "'0.3'"),
    ("joints.stiffness", 1.0, "1.0"),
    ("body.height_m", 180.0, "not cm?"),          # unit slips: cm, g, cm
    ("body.mass_kg", 75000.0, "not grams"),
    ("thigh.length_m", 50.0, "not cm?"),
]


@pytest.mark.parametrize("key,value,text", BAD, ids=[f"{k}={v!r}" for k, v, _ in BAD])
def test_validation_errors_name_file_key_value(tmp_path: Path, key, value, text):
    d = _default_dict()
    _set(d, key, value)
    p = tmp_path / "bad_subject.toml"
    p.write_bytes(tomli_w.dumps(d).encode())
    with pytest.raises(ConfigError) as ei:
        load_subject(p)
    msg = str(ei.value)
    assert str(p) in msg
    assert f"'{key}'" in msg
    assert text in msg
    assert ei.value.file == str(p) and ei.value.key == key


def test_invalid_toml_and_missing_file(tmp_path: Path):
    p = tmp_path / "broken.toml"
    p.write_text("name = \n")
    with pytest.raises(ConfigError, match="invalid TOML") as ei:
        load_subject(p)
    assert str(p) in str(ei.value)
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match="not found") as ei:
        load_subject(missing)
    assert str(missing) in str(ei.value)


def test_int_values_accepted_as_floats(tmp_path: Path):
    d = _default_dict()
    d["thigh"]["mass_kg"] = 10
    p = tmp_path / "s.toml"
    p.write_bytes(tomli_w.dumps(d).encode())
    s = load_subject(p)
    assert s.thigh.mass_kg == 10.0 and isinstance(s.thigh.mass_kg, float)


def test_scaled_by_one_is_identity():
    s = load_subject()
    assert s.scaled() == s
    assert s.scaled(height_m=s.height_m, mass_kg=s.body_mass_kg) == s


def test_scaling_rule_geometric_similarity():
    s = load_subject()
    h, m = 1.1, 1.3
    t = s.scaled(height_m=s.height_m * h, mass_kg=s.body_mass_kg * m)
    for a, b in ((s.thigh, t.thigh), (s.shank, t.shank)):
        assert b.length_m == pytest.approx(a.length_m * h)
        assert b.com_m == pytest.approx(a.com_m * h)
        assert b.mass_kg == pytest.approx(a.mass_kg * m)
        assert b.inertia_kgm2 == pytest.approx(a.inertia_kgm2 * m * h * h)
    assert t.foot == Foot(pytest.approx(s.foot.com_m * h), s.foot.com_angle_rad,
                          pytest.approx(s.foot.mass_kg * m),
                          pytest.approx(s.foot.inertia_kgm2 * m * h * h))
    assert t.height_m == s.height_m * h and t.body_mass_kg == s.body_mass_kg * m
    assert t.name == s.name
    # only one of the two
    u = s.scaled(mass_kg=90.0)
    assert u.thigh.length_m == s.thigh.length_m and u.height_m == s.height_m
    assert u.thigh.mass_kg == pytest.approx(s.thigh.mass_kg * 90.0 / s.body_mass_kg)
    # the scaled subject is still valid
    assert subject_from_dict(t.to_dict()) == t


@pytest.mark.parametrize("kw", [{"height_m": 0.0}, {"mass_kg": -70.0},
                                {"height_m": float("nan")}, {"mass_kg": "80"}])
def test_scaled_rejects_bad_arguments(kw):
    with pytest.raises(InputError):
        load_subject().scaled(**kw)


def test_subject_is_hashable_value():
    s = load_subject()
    assert isinstance(s, Subject) and hash(s) == hash(s.scaled())
