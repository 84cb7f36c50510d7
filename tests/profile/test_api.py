"""The profile API: frozen state and parameters, the base class' public method and hook."""

import dataclasses
import math
import sys

import pytest

from exoapp.errors import ProfileError
from exoapp.profile.api import (DesiredForce, Profile, ProfileParam, ProfileState,
                                check_unit)


class Ramp(Profile):
    name = "ramp"
    muscles = ("rectus_femoris",)
    rom_rad = (-math.pi / 2, -math.pi / 4)
    params = (ProfileParam("start_N", "N", (0.0, 800.0), 200.0),
              ProfileParam("rise_N", "N", (0.0, 600.0), 300.0))

    def _force(self, state, p):
        return p["start_N"] + p["rise_N"] * self.position(state.knee_rad)


def test_state_is_frozen_and_derives_direction():
    s = ProfileState(-1.0, 0.3)
    assert s.direction == 1 and ProfileState(-1.0, -0.3).direction == -1
    assert ProfileState(-1.0).direction == 0
    assert ProfileState(-1.0, 0.0, direction=-1).direction == -1
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.knee_rad = 0.0


@pytest.mark.parametrize("kw, needle", [
    (dict(knee_rad=math.nan), "finite"),
    (dict(knee_rad=-1, knee_velocity_rad_s=math.inf), "finite"),
    (dict(knee_rad="a"), "number"),
    (dict(knee_rad=-1, repetition=-1), "integer >= 0"),
    (dict(knee_rad=-1, set_index=1.5), "integer >= 0"),
    (dict(knee_rad=-1, direction=2), "direction"),
])
def test_state_validation(kw, needle):
    with pytest.raises(ProfileError, match=needle):
        ProfileState(**kw)


def test_param_validation():
    p = ProfileParam("gain", "1", (0, 2), 1)
    assert p.default == 1.0 and p.range == (0.0, 2.0)
    assert p.validate(1.5) == 1.5
    with pytest.raises(ProfileError, match="outside its range"):
        p.validate(3)
    with pytest.raises(ProfileError, match="outside its range"):
        ProfileParam("gain", "1", (0, 2), 5)
    with pytest.raises(ProfileError, match="not an SI unit"):
        ProfileParam("load", "lbf", (0, 2), 1)
    with pytest.raises(ProfileError, match="name says 'N'"):
        ProfileParam("load_N", "rad", (0, 2), 1)
    with pytest.raises(ProfileError, match="not SI"):
        ProfileParam("angle_deg", "rad", (0, 2), 1)
    with pytest.raises(ProfileError, match="identifier"):
        ProfileParam("2x", "1", (0, 2), 1)
    with pytest.raises(ProfileError, match="finite"):
        ProfileParam("x", "1", (0, math.nan), 1)


@pytest.mark.parametrize("unit", ["N", "1", "N/rad", "N/(rad/s)", "N m", "N*m", "rad/s^2",
                                  "1/(rad/s)", "N/rep", "Pa"])
def test_units_accepted(unit):
    assert check_unit(unit) == unit


@pytest.mark.parametrize("unit, needle", [("kN", "use N"), ("deg", "use rad"),
                                          ("lbf", "4.448"), ("furlong", "unknown unit"),
                                          ("", "non-empty"), ("N$", "cannot read"),
                                          ("%", "fraction with unit '1'")])
def test_units_refused(unit, needle):
    with pytest.raises(ProfileError, match=needle.replace("(", r"\(")):
        check_unit(unit)


def test_desired_calls_hook_and_validates_params():
    r = Ramp()
    assert r.desired(ProfileState(-math.pi / 2)).force_N == pytest.approx(200.0)
    assert r.desired(ProfileState(-math.pi / 4)).force_N == pytest.approx(500.0)
    assert r.desired(ProfileState(-math.pi / 4), {"rise_N": 0}).force_N == 200.0
    with pytest.raises(ProfileError, match="unknown parameter 'rise'"):
        r.desired(ProfileState(-1.0), {"rise": 1})
    with pytest.raises(ProfileError, match="outside its range"):
        r.param_values({"rise_N": 1e6})
    with pytest.raises(TypeError):
        r.param_values()["start_N"] = 1.0  # read-only mapping
    i = r.info
    assert i.name == "ramp" and i.kind == "python" and i.muscles == ("rectus_femoris",)


def _profile(fn, muscles=("rectus_femoris",), **attrs):
    cls = type("P", (Profile,), dict(name="p", muscles=muscles, _force=fn, **attrs))
    return cls()


@pytest.mark.parametrize("fn, needle", [
    (lambda self, s, p: math.nan, "not a finite number"),
    (lambda self, s, p: math.inf, "not a finite number"),
    (lambda self, s, p: -5.0, "muscles only pull"),
    (lambda self, s, p: "200", "not a number"),
    (lambda self, s, p: 1 / 0, "ZeroDivisionError"),
    (lambda self, s, p: {"vasti": 1.0}, "declared muscles"),
    (lambda self, s, p: sys.exit(0), "SystemExit"),     # a copied CLI helper's exit
])
def test_bad_results_raise_profile_error(fn, needle):
    with pytest.raises(ProfileError, match=needle) as ei:
        _profile(fn).desired(ProfileState(-1.0))
    assert "'p'" in str(ei.value) and "\n" not in str(ei.value)


def test_two_muscle_result():
    p = _profile(lambda self, s, q: {"rectus_femoris": 1.0, "vasti": 2.0},
                 muscles=("rectus_femoris", "vasti"))
    d = p.desired(ProfileState(-1.0))
    assert d.as_dict() == {"rectus_femoris": 1.0, "vasti": 2.0} and d["vasti"] == 2.0
    with pytest.raises(ProfileError, match="targets 2 muscles"):
        d.force_N
    with pytest.raises(ProfileError, match="one number for 2 muscles"):
        _profile(lambda self, s, q: 1.0, muscles=("rectus_femoris", "vasti")).desired(
            ProfileState(-1.0))


@pytest.mark.parametrize("attrs, needle", [
    (dict(name=""), "profile name"),
    (dict(muscles=()), "non-empty list"),
    (dict(muscles=("vasti", "vasti")), "listed twice"),
    (dict(rom_rad=(-90, -45)), "looks like degrees"),
    (dict(rom_rad=(-0.5, -1.0)), "low < high"),
    (dict(rom_rad=(-1.0, 0.5)), "<= 0"),
    (dict(max_velocity_rad_s=45), "looks like deg/s"),
    (dict(max_velocity_rad_s=0), "must be in"),
    (dict(repetitions=0), "repetitions"),
    (dict(params=(ProfileParam("a", "1", (0, 1), 0), ProfileParam("a", "1", (0, 1), 0))),
     "declared twice"),
    (dict(params=("a",)), "ProfileParam instances"),
])
def test_declaration_validated(attrs, needle):
    attrs = dict(dict(name="p", muscles=("rectus_femoris",)), **attrs)
    cls = type("P", (Profile,), attrs)
    with pytest.raises(ProfileError, match=needle):
        cls()


def test_base_hook_not_implemented_is_reported():
    cls = type("P", (Profile,), dict(name="p", muscles=("rectus_femoris",)))
    with pytest.raises(ProfileError, match="NotImplementedError"):
        cls().desired(ProfileState(-1.0))


def test_desired_force_container():
    d = DesiredForce((("rectus_femoris", 3.0),))
    assert d.force_N == 3.0 and d.muscles == ("rectus_femoris",)
    with pytest.raises(KeyError):
        d["vasti"]


def test_layering_profile_imports_only_model_and_optimize():
    import ast
    import pathlib

    pkg = pathlib.Path(__file__).parents[2] / "exoapp" / "profile"
    forbidden = ("exoapp.io", "exoapp.sim", "exoapp.control", "exoapp.session",
                 "exoapp.cli", "exoapp.tui")
    for f in pkg.glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            for n in names:
                assert not n.startswith(forbidden), f"{f.name} imports {n}"


@pytest.mark.parametrize("unit, rng, default", [("rad", (-90, -45), -60),
                                                ("rad", (-1.6, -0.7), -60),
                                                ("rad/s", (0, 45), 30)])
def test_an_angle_parameter_in_degrees_is_refused_with_the_conversion(unit, rng, default):
    """A ``rad`` parameter declared as -90..-45 passed, and a formula comparing it with the
    knee angle (rad) silently lost its ramp."""
    with pytest.raises(ProfileError, match="looks like deg") as e:
        ProfileParam("plateau_knee", unit, rng, default)
    worst = max((*rng, default), key=abs)
    conv = f"({worst:g} deg = " if unit == "rad" else f"({worst:g} deg/s = "
    assert conv in str(e.value) and str(e.value).endswith(f" {unit})")


def test_angle_parameters_within_a_turn_pass():
    assert ProfileParam("plateau_knee", "rad", (-1.6, -0.7), -1.0).default == -1.0
    assert ProfileParam("speed", "rad/s", (0.0, 6.0), 1.0).range == (0.0, 6.0)
    # a fast knee speed is not degrees: the protocols' velocity limits go to 4 pi rad/s
    assert ProfileParam("speed", "rad/s", (0.0, 8.0), 4.0).default == 4.0


def test_a_plain_number_is_shown_without_a_unit_when_out_of_range():
    p = ProfileParam("ramp_end", "1", (0.2, 1.0), 0.6)
    with pytest.raises(ProfileError) as e:
        p.validate(60)
    assert str(e.value) == "parameter 'ramp_end' value 60 is outside its range [0.2, 1]"
    with pytest.raises(ProfileError, match=r"value 900 N is outside its range \[0, 800\] N"):
        ProfileParam("base", "N", (0.0, 800.0), 100.0).validate(900)
