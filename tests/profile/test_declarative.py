"""TOML profiles: schema, formulas and tables, error messages with file and line."""

import math

import pytest

from exoapp.errors import ProfileError
from exoapp.profile.api import ProfileState
from exoapp.profile.declarative import STATE_VARIABLES, load_toml_profile, parse_toml_profile

FULL = """
[profile]
name = "full"
title = "A full example"
description = "all the keys"
author = "me"
muscle = "rectus_femoris"
rom_deg = [-90, -45]
max_velocity_deg_s = 30
repetitions = 8
sets = 2

[parameters.base_N]
unit = "N"
range = [0, 600]
default = 200
description = "start"

[parameters.gain]
unit = "1"
range = [1, 2]
default = 1.5

[define]
phase = "gain if direction < 0 else 1"
ramp = "min(t / 2, 1)"

[force]
formula = "base_N * phase * (1 + 0.1 * rep + 0.2 * set) + 100 * s * ramp"
"""


def test_full_schema(write):
    p = load_toml_profile(write("full.toml", FULL))
    assert (p.name, p.title, p.author, p.muscles) == ("full", "A full example", "me",
                                                    ("rectus_femoris",))
    assert p.rom_rad == pytest.approx((-math.pi / 2, -math.pi / 4))
    assert p.max_velocity_rad_s == pytest.approx(math.radians(30))
    assert (p.repetitions, p.sets, p.kind) == (8, 2, "toml")
    assert p.uses() == {"direction", "t", "rep", "set", "s"}
    f = lambda **kw: p.desired(ProfileState(**kw)).force_N  # noqa: E731
    assert f(knee_rad=-math.pi / 2) == pytest.approx(200.0)
    assert f(knee_rad=-math.pi / 2, knee_velocity_rad_s=-0.1) == pytest.approx(300.0)
    assert f(knee_rad=-math.pi / 4, time_s=4.0) == pytest.approx(300.0)
    assert f(knee_rad=-math.pi / 2, repetition=2, set_index=1) == pytest.approx(200 * 1.4)
    assert p.desired(ProfileState(-math.pi / 2), {"base_N": 100}).force_N == \
        pytest.approx(100.0)


def test_name_defaults_to_file_stem_and_rad_keys(write):
    p = load_toml_profile(write("my_prof.toml", """
        [profile]
        muscles = ["vasti"]
        rom_rad = [-1.5, -0.5]
        max_velocity_rad_s = 0.5
        [force]
        formula = "1000"
        """))
    assert p.name == "my_prof" and p.rom_rad == (-1.5, -0.5) and p.max_velocity_rad_s == 0.5
    assert p.uses() == frozenset()


def test_table_linear_pchip_and_table_in_formula(write):
    base = """
        [profile]
        muscle = "rectus_femoris"
        rom_deg = [-90, -45]
        [force]
        knee_deg = [-90, -60, -45]
        force_N = [200, 500, 400]
        """
    lin = load_toml_profile(write("lin.toml", base))
    at = lambda p, deg: p.desired(ProfileState(math.radians(deg))).force_N  # noqa: E731
    assert at(lin, -90) == pytest.approx(200) and at(lin, -75) == pytest.approx(350)
    assert at(lin, -45) == pytest.approx(400)
    pch = load_toml_profile(write("pch.toml", base + 'interpolation = "pchip"\n'))
    assert at(pch, -60) == pytest.approx(500) and 200 < at(pch, -75) < 500
    assert max(at(pch, d) for d in range(-90, -44)) <= 500 + 1e-9   # pchip: no overshoot
    both = load_toml_profile(write("both.toml", base + 'formula = "table * (1 + set)"\n'))
    assert both.desired(ProfileState(math.radians(-60), set_index=1)).force_N == \
        pytest.approx(1000)
    rad = load_toml_profile(write("rad.toml", base.replace("knee_deg = [-90, -60, -45]",
                                                           "knee_rad = [-1.6, -1.0, -0.7]")))
    assert at(rad, -57.29577951308232) == pytest.approx(500)


def test_two_muscle_profile_loads_and_evaluates(write):
    p = load_toml_profile(write("two.toml", """
        [profile]
        muscles = ["rectus_femoris", "vasti"]
        rom_deg = [-90, -45]
        [force.rectus_femoris]
        formula = "300"
        [force.vasti]
        knee_deg = [-90, -45]
        force_N = [2000, 3000]
        """))
    assert p.desired(ProfileState(-math.pi / 2)).as_dict() == {"rectus_femoris": 300.0,
                                                              "vasti": 2000.0}


def test_multiline_formula_reports_inner_line(write):
    path = write("ml.toml", '''
        [profile]
        muscle = "rectus_femoris"
        rom_deg = [-90, -45]

        [force]
        formula = """
        200 +
          300 * s +
          knee.imag
        """
        ''')
    with pytest.raises(ProfileError) as ei:
        load_toml_profile(path)
    assert f"{path}:9:" in str(ei.value) and "'.imag'" in str(ei.value)
    assert ei.value.line == 9


@pytest.mark.parametrize("text, line, needles", [
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\nformula = "kne"\n',
     5, ["force.formula", "unknown name", "'kne'"]),
    ('[profile]\nmuscle = "rectus_femoris\n', 2, ["not valid TOML"]),
    ('[profile]\nmuscle = "rectus"\nrom_deg = [-90, -45]\n[force]\nformula = "1"\n',
     2, ["unknown muscle 'rectus'", "did you mean 'rectus_femoris'"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\ncolour = 1\n'
     '[force]\nformula = "1"\n', 4, ["unknown key", "profile.colour"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_degs = [-90, -45]\n[force]\nformula = "1"\n',
     3, ["did you mean 'rom_deg'"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_rad = [-90, -45]\n[force]\nformula = "1"\n',
     3, ["looks like degrees", "rom_deg"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-1.57, -0.78]\n[force]\nformula = "1"\n',
     3, ["looks like radians"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-45, -90]\n[force]\nformula = "1"\n',
     3, ["low < high"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, 45]\n[force]\nformula = "1"\n',
     3, ["range of motion"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\nmax_velocity_rad_s = 45\n'
     '[force]\nformula = "1"\n', 4, ["looks like deg/s"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\nrepetitions = 2.5\n'
     '[force]\nformula = "1"\n', 4, ["must be an integer"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[parameters.f]\n'
     'unit = "kN"\nrange = [0, 1]\ndefault = 0.2\n[force]\nformula = "f"\n', 5,
     ["not an SI unit", "use N"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[parameters.f]\n'
     'unit = "N"\nrange = [0, 1]\ndefault = 2\n[force]\nformula = "f"\n', 7,
     ["outside its range"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[parameters.f]\n'
     'unit = "N"\nrange = [0, 1]\ndefault = nan\n[force]\nformula = "f"\n', 7,
     ["finite"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[parameters.knee]\n'
     'unit = "N"\nrange = [0, 1]\ndefault = 0\n[force]\nformula = "1"\n', 4,
     ["already taken"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\nformula = "1"\n'
     'unit = "kN"\n', 6, ["in N"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'knee_deg = [-90, -45]\nforce_N = [200, nan]\n', 6, ["finite"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'knee_deg = [-80, -45]\nforce_N = [200, 300]\n', 5, ["covers", "range of motion"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'knee_deg = [-45, -90]\nforce_N = [200, 300]\n', 5, ["strictly increasing"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'knee_rad = [-90, -45]\nforce_N = [200, 300]\n', 5, ["looks like degrees"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'knee_deg = [-90, -45]\nforce_N = [200, -1]\n', 6, ["muscles only pull"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'knee_deg = [-90, -45]\nforce_N = [200]\n', 6, ["as many points"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'formula = "200"\ninterpolation = "cubic"\n', 6, ["interpolation"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\nformula = 200\n',
     5, ["formula in quotes"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\nforce_kN = 1\n',
     5, ["unknown key"]),
    ('[profile]\nmuscles = ["rectus_femoris", "vasti"]\nrom_deg = [-90, -45]\n[force]\n'
     'formula = "1"\n', 4, ["one [force.<muscle>] table"]),
    ('[profile]\nmuscles = ["rectus_femoris", "vasti"]\nrom_deg = [-90, -45]\n'
     '[force.rectus_femoris]\nformula = "1"\n[force.soleus]\nformula = "1"\n', 6,
     ["not a target muscle"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[define]\n'
     'a = "b + 1"\nb = "1"\n[force]\nformula = "a"\n', 5, ["unknown name", "'b'"]),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[define]\n'
     'sin = "1"\n[force]\nformula = "1"\n', 5, ["already taken"]),
])
def test_errors_name_file_line_and_token(text, line, needles):
    with pytest.raises(ProfileError) as ei:
        parse_toml_profile(text, "bad.toml", default_name="bad")
    msg = str(ei.value)
    assert msg.startswith(f"bad.toml:{line}:"), msg
    assert "\n" not in msg
    for n in needles:
        assert n in msg, msg


@pytest.mark.parametrize("text, needle", [
    ('muscle = "x"\n', "unknown key"),
    ('[force]\nformula = "1"\n', "missing [profile]"),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n', "missing [force]"),
    ('[profile]\nrom_deg = [-90, -45]\n[force]\nformula = "1"\n', "exactly one of"),
    ('[profile]\nmuscle = "rectus_femoris"\n[force]\nformula = "1"\n', "rom_deg"),
    ('[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n',
     "give a formula"),
    ('[profile]\nname = "a b"\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n[force]\n'
     'formula = "1"\n', "name must start"),
])
def test_structure_errors(text, needle):
    with pytest.raises(ProfileError, match=needle.replace("[", r"\[")):
        parse_toml_profile(text, "bad.toml")


@pytest.mark.parametrize("text", ["", "\n\n", "# my profile\n# [profile]\n"])
def test_an_empty_profile_file_says_it_is_empty(tmp_path, text):
    """An empty (or comments-only) file said "missing [profile] table", as if only that
    table were missing."""
    path = tmp_path / "blank.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ProfileError) as ei:
        load_toml_profile(path)
    msg = str(ei.value)
    assert msg.startswith(f"{path}: empty profile: the file defines nothing"), msg
    assert "\n" not in msg and "missing" not in msg and "[force]" in msg


@pytest.mark.parametrize("line, value, words", [
    ("repetitions = 0", "0", "key 'profile.repetitions': must be an integer in [1, 1000]"),
    ("repetitions = 1001", "1001", "key 'profile.repetitions': must be an integer in [1, "),
    ("repetitions = -3", "-3", "key 'profile.repetitions'"),
    ("sets = 0", "0", "key 'profile.sets': must be an integer in [1, 100]"),
    ("sets = 101", "101", "key 'profile.sets': must be an integer in [1, 100]"),
])
def test_repetitions_and_sets_out_of_range_name_their_key_line_and_value(line, value,
                                                                        words):
    """``repetitions = 0`` was reported at the [profile] header as "key 'profile': ..."."""
    text = (f'[profile]\nmuscle = "rectus_femoris"\nrom_deg = [-90, -45]\n{line}\n'
            '[force]\nformula = "100"\n')
    with pytest.raises(ProfileError) as ei:
        parse_toml_profile(text, "bad.toml")
    msg = str(ei.value)
    assert msg.startswith(f"bad.toml:4: {words}"), msg
    assert msg.endswith(f"got {value}") and ei.value.key == f"profile.{line.split()[0]}"
    assert ei.value.line == 4 and ei.value.value == int(value)


def test_unreadable_and_non_utf8_files(tmp_path):
    with pytest.raises(ProfileError, match="cannot read"):
        load_toml_profile(tmp_path / "missing.toml")
    p = tmp_path / "latin.toml"
    p.write_bytes(b"[profile]\nname = \"\xe9\"\n")
    with pytest.raises(ProfileError, match="not UTF-8"):
        load_toml_profile(p)


def test_runtime_error_names_key_and_angle(write):
    p = load_toml_profile(write("d.toml", """
        [profile]
        muscle = "rectus_femoris"
        rom_deg = [-90, -45]
        [force]
        formula = "200 / (knee + pi/2)"
        """))
    with pytest.raises(ProfileError) as ei:
        p.desired(ProfileState(-math.pi / 2))
    assert "division by zero" in str(ei.value) and "force.formula" in str(ei.value)
    assert "-90.0 deg" in str(ei.value)


def test_state_variables_documented():
    import pathlib
    guide = (pathlib.Path(__file__).parents[2] / "docs" / "profiles.md").read_text()
    for name in STATE_VARIABLES:
        assert f"| `{name}` |" in guide
