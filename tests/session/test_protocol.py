"""Protocol files (exoapp.session.protocol): the shipped ones load; every class of malformed
protocol is refused with one line naming the file, the dotted key and the value."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import tomllib
from pathlib import Path

import pytest
import tomli_w

from exoapp.errors import ConfigError, InputError
from exoapp.session.codes import Mode
from exoapp.session.protocol import PROTOCOLS_DIR, load_protocol, protocol_to_dict
from exoapp.session.states import SessionMachine, State

DEMO = PROTOCOLS_DIR / "quick_demo.toml"


@pytest.fixture(scope="module")
def demo_data() -> dict:
    return tomllib.loads(DEMO.read_text())


def _write(tmp_path: Path, data: dict, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(tomli_w.dumps(data))
    return path


def _refused(tmp_path: Path, data: dict, key: str, value: str | None, *words: str,
             feasibility: bool = False) -> str:
    path = _write(tmp_path, data)
    with pytest.raises(ConfigError) as ei:
        load_protocol(path, check_feasibility=feasibility)
    msg = str(ei.value)
    assert "\n" not in msg
    assert str(path) in msg and ei.value.file == str(path)
    assert f"key '{key}'" in msg, msg
    if value is not None:
        assert value in msg, msg
    for w in words:
        assert w in msg, msg
    return msg


def _with(data: dict, **changes) -> dict:
    d = copy.deepcopy(data)
    for dotted, v in changes.items():
        *parents, last = dotted.split("__")
        t = d
        for p in parents:
            t = t[int(p)] if p.isdigit() else t.setdefault(p, {})
        if v is _DEL:
            del t[last]
        else:
            t[last] = v
    return d


_DEL = object()


# ------------------------------------------------------------------------- shipped files
def test_thesis_table4_loads():
    p = load_protocol(PROTOCOLS_DIR / "thesis_table4.toml")
    assert p.device_name == "sim_rig_pfc" and p.backend == "sim"
    assert p.target_muscle == "rectus_femoris" and p.constrained_joints == ("knee",)
    assert p.range_rad == pytest.approx((-math.pi / 2, -math.pi / 4))
    assert [s.profile for s in p.sets[:9]] == [f"table4_set{i}" for i in range(1, 10)]
    assert all(s.mode is Mode.DIRECT and s.repetitions == 10 for s in p.sets[:9])
    rep = p.sets[9]
    assert rep.profile == "table4_set3" and rep.mode is Mode.INDIRECT
    assert rep.indirect_reference_rad == pytest.approx(-math.pi / 2)  # where direct starts
    assert p.rest_s == 2.0 and 0 < p.emg.threshold_frac_mvc <= 1
    assert p.knee_velocity_rad_s < math.radians(45)


def test_dither_from_calibration_unless_the_protocol_sets_it():
    from exoapp.session.run import controller_gains

    p = load_protocol(PROTOCOLS_DIR / "thesis_table4.toml")
    assert p.controller.name == "feedforward_pi"
    assert controller_gains(p, 60.0)["dither_amplitude_N"] == pytest.approx(15.0)
    assert controller_gains(p, None)["dither_amplitude_N"] == 0.0
    off = dataclasses.replace(p, controller=dataclasses.replace(
        p.controller, gains={**p.controller.gains, "dither_amplitude_N": 0.0}))
    assert controller_gains(off, 60.0)["dither_amplitude_N"] == 0.0   # 0 = off, kept


def test_the_dither_a_session_derives_passes_the_plugins_own_bound():
    """The dither cap refused a quarter of a calibrated stiction above 0.4 x the force
    limit, after the rig had moved: a stiction up to the force limit (what a protocol and
    a calibration may hold) gives a dither the controller takes."""
    from exoapp.control.controller import load_controller
    from exoapp.session.run import controller_gains

    for name in ("thesis_table4", "quick_demo"):
        p = load_protocol(PROTOCOLS_DIR / f"{name}.toml")
        gains = controller_gains(p, p.limits.max_force_N)
        assert load_controller(p.controller.name, **gains).params.dither_amplitude_N \
            == pytest.approx(0.25 * p.limits.max_force_N)


def test_quick_demo_loads_by_name():
    p = load_protocol("quick_demo")
    assert p.source == str(DEMO.resolve()) and len(p.digest) == 16
    assert [s.repetitions for s in p.sets] == [2, 2]
    assert p.sets[1].parameters["base_N"] == 300.0          # override
    assert p.sets[1].parameters["eccentric_gain"] == 1.3    # profile default
    assert p.sets[1].rest_s == 0.5 and p.sets[0].rest_s == p.rest_s
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.name = "x"  # type: ignore[misc]
    with pytest.raises(TypeError):
        p.sets[1].parameters["base_N"] = 1.0  # type: ignore[index]


def test_protocol_to_dict_is_json(tmp_path):
    p = load_protocol(DEMO)
    d = protocol_to_dict(p)
    text = json.dumps(d, allow_nan=False)
    assert "profile_impl" not in text
    assert d["sets"][1]["mode"] == "direct" and d["controller"]["name"] == "feedforward_pi"
    assert d["controller"]["params"]["kp_V_N"] > 0


def test_session_context_from_protocol(tmp_path, demo_data):
    cal = tmp_path / "cal.toml"
    cal.write_text('device = "sim_rig"\n[stiction]\nstiction_N = 55.0\n')
    p = load_protocol(_write(tmp_path, _with(demo_data, calibration="cal.toml")),
                      check_feasibility=False)
    ctx = p.session_context()
    assert ctx.reps_per_set == (2, 2) and ctx.rest_s == (1.0, 0.5)
    assert ctx.stiction_N == 55.0 and ctx.hold_s == p.emg.hold_s
    m = SessionMachine(ctx)
    assert m.fire("start") and m.state is State.DITHER     # calibrated from the file


# ------------------------------------------------------------------------- malformed
@pytest.mark.parametrize("key,change", [
    ("target_muscle", {"target_muscle": _DEL}),
    ("backend", {"backend": _DEL}),
    ("range_rad", {"range_rad": _DEL}),
    ("emg.hold_s", {"emg__hold_s": _DEL}),
    ("timing.rest_s", {"timing__rest_s": _DEL}),
    ("controller.name", {"controller__name": _DEL}),
    ("sets[0].profile", {"sets__0__profile": _DEL}),
    ("sets[1].mode", {"sets__1__mode": _DEL}),
])
def test_missing_key(tmp_path, demo_data, key, change):
    _refused(tmp_path, _with(demo_data, **change), key, None, "missing")


def test_missing_sets(tmp_path, demo_data):
    _refused(tmp_path, _with(demo_data, sets=_DEL), "sets", None, "[[sets]]")


@pytest.mark.parametrize("text", ["", "\n  \n", "# a protocol, some day\n\n# name = 'x'\n"])
def test_an_empty_protocol_file_says_it_is_empty(tmp_path, text):
    """A file with nothing in it (or only comments) was refused as "key 'name': missing
    key", as if only the name were missing."""
    path = tmp_path / "empty.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as ei:
        load_protocol(path)
    msg = str(ei.value)
    assert "\n" not in msg and ei.value.file == str(path) and ei.value.key is None
    assert msg.startswith(f"{path}: empty protocol: the file defines nothing"), msg
    assert "missing key" not in msg and "[[sets]]" in msg


@pytest.mark.parametrize("change,key,value,hint", [
    ({"knee_velocity_rad_s": _DEL, "knee_velocity_deg_s": 20}, "knee_velocity_deg_s", "20",
     "use 'knee_velocity_rad_s'"),
    ({"emg__threshold_frac_mvc": _DEL, "emg__threshold_pct_mvc": 10},
     "emg.threshold_pct_mvc", "10", "fraction of MVC"),
    ({"timing__rest_s": _DEL, "timing__rest_min": 2}, "timing.rest_min", "2", "60 s"),
    ({"range_rad": _DEL, "range_deg": [-90, -45]}, "range_deg", "-90", "radians"),
    ({"loop_rate_Hz": _DEL, "loop_rate_kHz": 1}, "loop_rate_kHz", "1", "'loop_rate_Hz'"),
    ({"emg__hold_s": _DEL, "emg__hold_ms": 200}, "emg.hold_ms", "200", "'hold_s'"),
    ({"emg__threshold_frac_mvc": 10}, "emg.threshold_frac_mvc", "10.0", "10 % is 0.10"),
    ({"range_rad": [-90, -45]}, "range_rad", "-90", "degrees"),
    ({"knee_velocity_rad_s": 20}, "knee_velocity_rad_s", "20.0", "deg/s"),
    ({"sets__0__threshold_frac_mvc": 5}, "sets[0].threshold_frac_mvc", "5.0", "0.10"),
    # a rest in ms (it ran: a 17-minute rest, said only by `protocol check`)
    ({"timing__rest_s": 1000}, "timing.rest_s", "1000.0", "looks like ms"),
    ({"sets__0__rest_s": 120000}, "sets[0].rest_s", "120000.0", "looks like ms"),
])
def test_wrong_unit(tmp_path, demo_data, change, key, value, hint):
    _refused(tmp_path, _with(demo_data, **change), key, value, hint)


@pytest.mark.parametrize("change,key,value", [
    ({"sets__0__repetitions": "ten"}, "sets[0].repetitions", "'ten'"),
    ({"sets__0__repetitions": 2.5}, "sets[0].repetitions", "2.5"),
    ({"sets__0__repetitions": 0}, "sets[0].repetitions", "0"),
    ({"loop_rate_Hz": "fast"}, "loop_rate_Hz", "'fast'"),
    ({"loop_rate_Hz": 20000}, "loop_rate_Hz", "20000"),
    ({"recording__enabled": "yes"}, "recording.enabled", "'yes'"),
    ({"emg__hold_s": True}, "emg.hold_s", "True"),
    ({"emg": "strong"}, "emg", "'strong'"),
    ({"sets": {"profile": "table4_set1"}}, "sets", "table4_set1"),
    ({"sets__0__mode": "sideways"}, "sets[0].mode", "'sideways'"),
    ({"inverse_method": "guess"}, "inverse_method", "'guess'"),
    ({"constrained_joints": ["elbow"]}, "constrained_joints", "elbow"),
    ({"constrained_joints": ["hip"]}, "constrained_joints", "hip"),
])
def test_wrong_type_or_value(tmp_path, demo_data, change, key, value):
    _refused(tmp_path, _with(demo_data, **change), key, value)


@pytest.mark.parametrize("change,key,value,words", [
    ({"sets__0__profile": "table4_set99"}, "sets[0].profile", "table4_set99",
     ("unknown profile",)),
    ({"sets__0__profile": "no/such/file.toml"}, "sets[0].profile", "file.toml", ()),
    ({"controller__name": "fuzzy"}, "controller.name", "fuzzy", ("unknown controller",)),
    ({"backend": "ethercat"}, "backend", "ethercat", ("unknown backend", "sim")),
    ({"model": "nonesuch"}, "model", "nonesuch", ("thesis",)),
    ({"device": "nonesuch"}, "device", "nonesuch", ("sim_rig",)),
    ({"device": "missing.toml"}, "device", "missing.toml", ("not found",)),
    ({"subject": "nobody"}, "subject", "nobody", ("thesis",)),
    ({"target_muscle": "biceps"}, "target_muscle", "biceps", ("vasti",)),
    ({"recording__emg_muscles": ["deltoid"]}, "recording.emg_muscles", "deltoid", ()),
    ({"sets__1__parameters__tension_N": 5}, "sets[1].parameters.tension_N", "5",
     ("base_N",)),
    ({"sets__1__parameters__base_N": 5000}, "sets[1].parameters.base_N", "5000",
     ("range",)),
    ({"sets__0__parameters__base_N": 200}, "sets[0].parameters.base_N", "200",
     ("declares no parameter",)),
    ({"controller__gains__kp": 0.01}, "controller.gains.kp", "0.01", ("kp_V_N",)),
    ({"controller__gains__kp_V_N": 0.01, "controller__gains__ki_V_Ns": 1.0},
     "controller.gains.ki_V_Ns", "1.0", ("unstable",)),
    ({"controller__gains__effort_limit_V": 9.0}, "controller.gains.effort_limit_V", "9.0",
     ()),
    # gains that passed the check and then threw the leg (the supervisor vented at 3 rad/s)
    ({"controller__gains__dither_amplitude_N": 1e6}, "controller.gains.dither_amplitude_N",
     "1000000.0", ("at most 750 N",)),
    ({"controller__gains__velocity_lead_s": 20}, "controller.gains.velocity_lead_s", "20",
     ("[0, 0.1] s",)),
    ({"controller__gains__crossover_rad_s": 1e12}, "controller.gains.crossover_rad_s",
     "1000000000000.0", ("too fast for loop_rate_Hz = 500", "250 rad/s")),
    ({"controller__gains__kp_V_N": 1.0}, "controller.gains.kp_V_N", "1.0",
     ("crossover", "too fast")),
    # the name names the session folders: a path in it wrote them elsewhere
    ({"name": "x/../../escaped"}, "name", "x/../../escaped", ("no '/'",)),
    ({"name": ".hidden"}, "name", ".hidden", ("leading '.'",)),
    ({"limits__max_knee_velocity_rad_s": 172}, "limits.max_knee_velocity_rad_s", "172",
     ("looks like deg/s",)),
    ({"sets__1__mode": "indirect", "sets__1__indirect_reference_rad": -70},
     "sets[1].indirect_reference_rad", "-70", ("-70 looks like degrees", "-1.222 rad")),
])
def test_unknown_names_and_bad_plugin_values(tmp_path, demo_data, change, key, value, words):
    _refused(tmp_path, _with(demo_data, **change), key, value, *words)


@pytest.mark.parametrize("change,key,value,words", [
    ({"sets__0__mode": "Direct "}, "sets[0].mode", "'Direct '",
     ("must be one of 'direct', 'indirect'", "did you mean 'direct'?")),
    ({"sets__1__mode": "INDIRECT"}, "sets[1].mode", "'INDIRECT'",
     ("'direct', 'indirect'", "did you mean 'indirect'?")),
    ({"sets__0__mode": " direct"}, "sets[0].mode", "' direct'", ("'direct', 'indirect'",)),
    ({"inverse_method": "Exact"}, "inverse_method", "'Exact'", ("'exact', 'bank'",)),
    ({"timing__rest_action": "hold "}, "timing.rest_action", "'hold '",
     ("'zero_force', 'hold'", "did you mean 'hold'?")),
    ({"backend": "Sim"}, "backend", "'Sim'", ("unknown backend", "did you mean 'sim'?",
                                              "known: ", "sim")),
    ({"backend": "sim "}, "backend", "'sim '", ("unknown backend", "known: ")),
    ({"controller__name": "PI"}, "controller.name", "'PI'", ("unknown controller",
                                                             "feedforward_pi, pi")),
])
def test_enumerated_values_must_match_exactly(tmp_path, demo_data, change, key, value,
                                              words):
    """``mode = "Direct "`` was accepted (Mode.parse strips and ignores case): a value of a
    fixed set is refused unless spelled exactly, naming file, key, value and the choices."""
    _refused(tmp_path, _with(demo_data, **change), key, value, *words)


def test_a_bad_subject_file_names_both_files_and_its_own_key(tmp_path, demo_data):
    """An error inside a file the protocol names (here the subject's) reads as one chain:
    protocol, its key, the subject file, the subject's key and value - the path is not
    repeated as a trailing "(value ...)"."""
    from exoapp.model.subject import DEFAULT_SUBJECT_FILE

    text = Path(DEFAULT_SUBJECT_FILE).read_text(encoding="utf-8")
    bad = tmp_path / "heavy_knee.toml"
    bad.write_text(text.replace("damping_Nms_rad = 0.3", "damping_Nms_rad = 50.0"))
    assert bad.read_text() != text
    msg = _refused(tmp_path, _with(demo_data, subject="heavy_knee.toml"), "subject", None,
                   f"key 'subject': {bad}: key 'joints.damping_Nms_rad'", "got 50.0")
    assert msg.endswith("got 50.0"), msg


@pytest.mark.parametrize("change,key,value,words", [
    ({"limits__max_force_N": 5000.0}, "limits.max_force_N", "5000", ("3000",)),
    ({"limits__max_pressure_Pa": 9.0e5}, "limits.max_pressure_Pa", "900000", ("801325",)),
    ({"limits__max_pressure_Pa": 6.5e5}, "limits.max_pressure_Pa", "650000",
     ("absolute",)),
    ({"limits__max_knee_velocity_rad_s": 0.1}, "limits.max_knee_velocity_rad_s", "0.1", ()),
    ({"limits__sensor_stale_s": 5.0}, "limits.sensor_stale_s", "5.0", ("5 ms = 0.005 s",)),
    ({"limits__sensor_stale_s": 0.0}, "limits.sensor_stale_s", "0.0", ()),
    ({"limits__force_mismatch_s": 10}, "limits.force_mismatch_s", "10.0",
     ("10 ms = 0.01 s",)),
    ({"limits__force_mismatch_N": 5000.0}, "limits.force_mismatch_N", "5000.0", ("3000",)),
    ({"limits__force_mismatch_N": 0.0}, "limits.force_mismatch_N", "0.0", ()),
    ({"range_rad": [-1.9, -0.8]}, "range_rad", "-1.9", ("device 'sim_rig'",)),
    ({"range_rad": [-0.5, -0.8]}, "range_rad", "-0.5", ("below high",)),
    ({"range_rad": [-1.6, -0.8]}, "range_rad", "-1.6", ("profile 'table4_set1'",)),
    ({"sets__1__range_rad": [-1.5, -0.5]}, "sets[1].range_rad", "-0.5", ("profile",)),
    ({"range_rad": [-1.5]}, "range_rad", "-1.5", ("[low, high]",)),
    ({"knee_velocity_rad_s": 1.0}, "knee_velocity_rad_s", "1.0", ("faster",)),
    ({"sets__0__indirect_reference_rad": -1.0}, "sets[0].indirect_reference_rad", "-1.0",
     ("indirect",)),
    ({"sets__0__mode": "indirect", "sets__0__indirect_reference_rad": -0.5},
     "sets[0].indirect_reference_rad", "-0.5", ("outside",)),
])
def test_limits_and_ranges(tmp_path, demo_data, change, key, value, words):
    _refused(tmp_path, _with(demo_data, **change), key, value, *words)


def test_infeasible_on_the_thesis_rig(tmp_path, demo_data):
    d = _with(demo_data, device="thesis_rig", range_rad=[-1.5707963267948966,
                                                         -0.7853981633974483])
    _refused(tmp_path, d, "sets[0].profile", "table4_set1", "not feasible",
             "thesis_rig", feasibility=True)


def test_protocol_force_limit_enters_feasibility(tmp_path, demo_data):
    _refused(tmp_path, _with(demo_data, limits__max_force_N=400.0), "sets[0].profile",
             "table4_set1", "force limit 400", feasibility=True)


@pytest.mark.parametrize("change,key,value", [
    ({"colour": "red"}, "colour", "'red'"),
    ({"emg__gain": 2}, "emg.gain", "2"),
    ({"sets__0__weight_N": 3}, "sets[0].weight_N", "3"),
    ({"timing__restt_s": 3}, "timing.restt_s", "3"),
    ({"limits__max_speed": 3}, "limits.max_speed", "3"),
    ({"controller__gains__device": "thesis_rig"}, "controller.gains.device", "thesis_rig"),
])
def test_unknown_key(tmp_path, demo_data, change, key, value):
    msg = _refused(tmp_path, _with(demo_data, **change), key, value, "unknown key")
    if key == "timing.restt_s":
        assert "did you mean 'rest_s'" in msg


def test_invalid_toml(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n")
    with pytest.raises(ConfigError, match="invalid TOML") as ei:
        load_protocol(path)
    assert str(path) in str(ei.value)


def test_missing_file_lists_shipped(tmp_path):
    with pytest.raises(ConfigError, match="quick_demo"):
        load_protocol(tmp_path / "none.toml")


def test_calibration_checks(tmp_path, demo_data):
    (tmp_path / "other.toml").write_text('device = "thesis_rig"\n[stiction]\n'
                                         'stiction_N = 5.0\n')
    _refused(tmp_path, _with(demo_data, calibration="other.toml"), "calibration",
             "other.toml", "thesis_rig")
    (tmp_path / "big.toml").write_text('device = "sim_rig"\n[stiction]\nstiction_N = 4000\n')
    _refused(tmp_path, _with(demo_data, calibration="big.toml"), "calibration", "4000",
             "max_force_N")
    (tmp_path / "neg.toml").write_text('device = "sim_rig"\n[stiction]\nstiction_N = -3\n')
    path = _write(tmp_path, _with(demo_data, calibration="neg.toml"))
    with pytest.raises(ConfigError, match="stiction.stiction_N") as ei:
        load_protocol(path, check_feasibility=False)
    assert "neg.toml" in str(ei.value) and "-3" in str(ei.value)
    _refused(tmp_path, _with(demo_data, calibration="absent.toml"), "calibration",
             "absent.toml")
    # what a calibration file holds is checked too (check listed such files, then the
    # session ran its own stiction test instead)
    for name, text, where in (
            ("nodev.toml", '[stiction]\nstiction_N = 50.0\n', "device"),
            ("extra.toml", 'device = "sim_rig"\nrange_rad = 1\n[stiction]\n'
                           'stiction_N = 50.0\n', "range_rad"),
            ("empty.toml", 'device = "sim_rig"\n[stiction]\n', "stiction.stiction_N"),
            ("flat.toml", 'device = "sim_rig"\nstiction = 50.0\n', "stiction"),
            ("mvc.toml", 'device = "sim_rig"\n[emg]\nmvc_V = "abc"\n', "emg.mvc_V"),
            ("mvc0.toml", 'device = "sim_rig"\n[emg]\nmvc_V = -0.2\n', "emg.mvc_V"),
            ("emgx.toml", 'device = "sim_rig"\n[emg]\nmvc = 0.2\n', "emg.mvc")):
        (tmp_path / name).write_text(text)
        path = _write(tmp_path, _with(demo_data, calibration=name))
        with pytest.raises(ConfigError) as ei:
            load_protocol(path, check_feasibility=False)
        assert name in str(ei.value) and f"'{where}'" in str(ei.value), str(ei.value)


_VASTI = """[profile]
name = "my_vasti"
muscle = "vasti"
rom_deg = [-90, -45]
[force]
formula = "300"
"""
_RF = _VASTI.replace('"my_vasti"', '"my_rf"').replace('"vasti"', '"rectus_femoris"')


def test_profile_from_file_and_profile_dirs(tmp_path, demo_data):
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "my_rf.toml").write_text(_RF)
    (tmp_path / "vasti.toml").write_text(_VASTI)
    d = _with(demo_data, profile_dirs=["mine"], sets__0__profile="my_rf")
    p = load_protocol(_write(tmp_path, d), check_feasibility=False)
    assert p.sets[0].profile == "my_rf" and p.profile_dirs == (str(tmp_path / "mine"),)
    d = _with(demo_data, sets__0__profile="mine/my_rf.toml")
    assert load_protocol(_write(tmp_path, d), check_feasibility=False).sets[0].profile \
        == "my_rf"
    _refused(tmp_path, _with(demo_data, sets__0__profile="vasti.toml"), "sets[0].profile",
             "vasti.toml", "rectus_femoris")
    _refused(tmp_path, _with(demo_data, profile_dirs=["nowhere"]), "profile_dirs[0]",
             "nowhere")


def test_a_bad_profile_path_entry_is_refused_naming_the_variable(tmp_path, monkeypatch):
    from exoapp.profile.registry import ENV_VAR

    monkeypatch.setenv(ENV_VAR, str(tmp_path / "nowhere"))
    with pytest.raises(InputError, match=rf"{ENV_VAR} entry '{tmp_path / 'nowhere'}': no "
                                         "such directory"):
        load_protocol("quick_demo", check_feasibility=False)


def test_backend_option_errors_name_the_protocol_key():
    from exoapp.session.protocol import backend_option_error

    p = load_protocol("quick_demo", check_feasibility=False)
    p = dataclasses.replace(p, backend_options={"warp": 2.0, "mechanics": "x",
                                                "plant": {"clamp_rod_m": -1.0}})
    cases = [("backend.warp", "backend_options.warp"),
             ("sim.mechanics", "backend_options.mechanics"),
             ("sim.clamp_rod_m", "backend_options.plant.clamp_rod_m")]
    for key, want in cases:
        e = backend_option_error(ConfigError("bad", key=key, value=1.5), p)
        assert isinstance(e, ConfigError) and e.key == want and e.file == p.source
        assert str(e) == f"{p.source}: key '{want}': bad (value 1.5)"
    # keys the protocol did not give (set by the session itself) or with a file: unchanged
    for e in (ConfigError("bad", key="backend.subject"), ConfigError("bad", key="sim.seed"),
              ConfigError("bad", file="hw.toml", key="backend.warp"), InputError("x")):
        assert backend_option_error(e, p) is e


@pytest.mark.parametrize("options, key, words", [
    ({"bogus": 1}, "backend_options.bogus", ("a protocol may set: mechanics, plant",)),
    ({"plant": {"bogus": 1}}, "backend_options.plant.bogus", ("unknown plant option",)),
    ({"plant": {"daq_bits": "x"}}, "backend_options.plant.daq_bits", ("integer",)),
    ({"mechanics": "nope"}, "backend_options.mechanics", ("knee",)),
    ({"plant": 3}, "backend_options.plant", ("table",)),
    ({"seed": "abc"}, "backend_options.seed", ("exoapp run --seed",)),
    ({"device": "thesis_rig"}, "backend_options.device", ("'device' key",)),
    ({"subject": "default"}, "backend_options.subject", ("'subject' key",)),
    ({"plant": {"seed": 1}}, "backend_options.plant.seed", ("exoapp run --seed",)),
    ({"plant": {"control_period_s": 0.01}}, "backend_options.plant.control_period_s",
     ("loop_rate_Hz",)),
    ({"plant": {"emg_muscles": ["vasti"]}}, "backend_options.plant.emg_muscles",
     ("[recording] emg_muscles",))])
def test_sim_backend_options_are_checked_with_the_protocol(tmp_path, demo_data, options,
                                                           key, words):
    """protocol check said 'ok' to options the simulator then refused at run (the console
    at its session's start); the session's own settings given there were silently
    replaced. All are refused when the protocol loads."""
    _refused(tmp_path, _with(demo_data, backend_options=options), key, None, *words)


def test_sim_backend_options_a_protocol_may_set(tmp_path, demo_data):
    opts = {"mechanics": "knee", "plant": {"sensor_noise": False, "daq_bits": 14}}
    p = load_protocol(_write(tmp_path, _with(demo_data, backend_options=opts)),
                      check_feasibility=False)
    assert p.backend_options["plant"]["daq_bits"] == 14


def test_flush_interval_is_at_most_the_100_ms_the_recording_promises(tmp_path, demo_data):
    """10 s was accepted: a kill -9 could then lose seconds of samples."""
    data = _with(demo_data, recording={"enabled": True, "flush_interval_s": 0.5})
    _refused(tmp_path, data, "recording.flush_interval_s", "0.5")
    data = _with(demo_data, recording={"enabled": True, "flush_interval_s": 0.05})
    p = load_protocol(_write(tmp_path, data), check_feasibility=False)
    assert p.recording.flush_interval_s == 0.05


@pytest.mark.parametrize("stale_s, rate_Hz, ticks", [(None, 1000.0, 5), (None, 500.0, 3),
                                                     (0.001, 500.0, 1), (0.02, 1000.0, 20)])
def test_the_supervisor_allows_sensor_stale_s_without_a_new_sample(tmp_path, demo_data,
                                                                   stale_s, rate_Hz, ticks):
    # stale_ticks was 1 whatever the protocol: over CAN in real time one tick without a
    # new frame (jitter) faulted a session within a second
    from exoapp.io.channels import Command, Sample
    from exoapp.model.device import load_device
    from exoapp.session.assemble import session_supervisor
    change = {"loop_rate_Hz": rate_Hz}
    if stale_s is not None:
        change["limits__sensor_stale_s"] = stale_s
    f = tmp_path / "p.toml"
    f.write_bytes(tomli_w.dumps(_with(demo_data, **change)).encode())
    p = load_protocol(f)
    sup = session_supervisor(p, load_device(p.device))
    assert sup.limits.stale_ticks == ticks
    s = Sample(0.0, 101325.0, 101325.0, 0.0, 0.05, seq=1)
    cmd = Command(5.0, 5.0)
    sup.filter(s, cmd)
    for k in range(ticks - 1):            # the same sample again: tolerated ...
        assert not sup.filter(s, cmd).is_safe() and sup.fault is None, k
    assert sup.filter(s, cmd).is_safe() and sup.fault.cause == "sensor_stale"   # ... then not


def test_the_force_mismatch_bound_is_the_devices_unless_the_protocol_widens_it(
        tmp_path, demo_data):
    """A rig's commissioning sets the load-cell-vs-pressures bound from its sensors' data
    sheets ([limits] force_mismatch_N, force_mismatch_s); it could not be set at all."""
    from exoapp.control.safety import SafetyLimits
    from exoapp.model.device import load_device
    from exoapp.session.assemble import session_supervisor

    p = load_protocol(_write(tmp_path, demo_data), check_feasibility=False)
    dev = load_device(p.device)
    sup = session_supervisor(p, dev)
    assert sup.limits.force_mismatch_N == SafetyLimits.for_device(dev).force_mismatch_N
    assert sup.limits.force_mismatch_s == 0.01
    f = tmp_path / "wide.toml"
    f.write_bytes(tomli_w.dumps(_with(demo_data, limits__force_mismatch_N=400.0,
                                      limits__force_mismatch_s=0.05)).encode())
    p = load_protocol(f, check_feasibility=False)
    sup = session_supervisor(p, dev)
    assert (sup.limits.force_mismatch_N, sup.limits.force_mismatch_s) == (400.0, 0.05)
