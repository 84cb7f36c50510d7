"""Device files: loading, validation, hashing, capacity versus Table 4."""

import math
from dataclasses import replace

import pytest
import tomli_w

from exoapp.errors import ConfigError
from exoapp.model.device import (
    DEFAULT_DEVICE_NAME, DEVICES_DIR, Device, device_from_dict, device_hash, device_to_dict,
    list_devices, load_device, save_device,
)
from exoapp.model.friction import KarnoppFriction, LuGreFriction
from exoapp.model.pneumatics import (
    R_AIR_J_kgK, chamber_volumes, piston_force,
)
from exoapp.model.valve import valve_mass_flow

INCH = 0.0254
# SEED-NOTES 8: largest |knee muscle torque| over Table 4 sets at each posture (N m),
# plus 10 N m for gravity / posture variations: the resisting actuator torque needed.
TABLE4_MAX_NM = {-math.pi / 2: 151.3, -3 * math.pi / 8: 168.4, -math.pi / 4: 237.2}
GRAVITY_ALLOWANCE_NM = 10.0
MARGIN = 1.25


def required_torque(knee):
    """Piecewise-linear envelope of the resisting torque Table 4 asks for."""
    pts = sorted(TABLE4_MAX_NM.items())
    for (q0, t0), (q1, t1) in zip(pts, pts[1:]):
        if q0 <= knee <= q1:
            return t0 + (t1 - t0) * (knee - q0) / (q1 - q0) + GRAVITY_ALLOWANCE_NM
    raise ValueError(knee)


EXERCISE_KNEES = [-math.pi / 2 + i * (math.pi / 4) / 20 for i in range(21)]


@pytest.fixture(scope="module")
def thesis():
    return load_device("thesis_rig")


@pytest.fixture(scope="module")
def sim():
    return load_device("sim_rig")


def test_shipped_devices_load(thesis, sim):
    assert set(list_devices()) >= {"thesis_rig", "sim_rig"}
    assert load_device().name == DEFAULT_DEVICE_NAME == "sim_rig"
    assert load_device(DEVICES_DIR / "thesis_rig.toml") == thesis
    assert thesis.name == "thesis_rig" and sim.name == "sim_rig"


def test_thesis_rig_is_the_bimba_097(thesis):
    c = thesis.cylinder
    assert c.bore_m == pytest.approx(1.0625 * INCH)
    assert c.rod_m == pytest.approx(5 / 16 * INCH)
    assert c.stroke_m == pytest.approx(7 * INCH)
    assert thesis.valve_a.model == thesis.valve_b.model == "Festo MPYE-5-M5-010-B"
    assert thesis.valve_a.nominal_flow_l_min == 100.0
    assert thesis.supply_pressure_Pa - thesis.supply.atmosphere_Pa == pytest.approx(6e5)
    assert thesis.sensors.load_cell.range_N == pytest.approx(50 * 4.44822, rel=1e-3)
    assert thesis.sensors.position.rate_Hz == 120.0
    assert thesis.sensors.pressure.range_Pa_gauge == 1e6
    # about 340 N push (SEED-NOTES 8)
    assert thesis.max_push_force_N() == pytest.approx(343, abs=2)


def test_push_pull_match_eq4(thesis, sim):
    for d in (thesis, sim):
        c, ps, pa = d.cylinder, d.supply.pressure_Pa, d.supply.atmosphere_Pa
        assert d.max_push_force_N() == pytest.approx(piston_force(c, ps, pa, pa))
        assert d.max_pull_force_N() == pytest.approx(-piston_force(c, pa, ps, pa))
        assert d.max_pull_force_N() < d.max_push_force_N()
        lo, hi = d.force_range_N()
        assert lo < 0 < hi and max(-lo, hi) <= d.limits.max_force_N


def test_knee_torque_capacity_through_the_linkage(sim):
    q = -1.0
    lo, hi = sim.knee_torque_capacity(q)
    f_lo, f_hi = sim.force_range_N()
    assert hi == pytest.approx(sim.linkage.torque_from_force(q, f_lo))  # pulling
    assert lo == pytest.approx(sim.linkage.torque_from_force(q, f_hi))  # pushing
    assert lo < 0 < hi


def test_sim_rig_covers_table4_with_margin(sim):
    for q in EXERCISE_KNEES:
        _, hi = sim.knee_torque_capacity(q)
        assert hi >= MARGIN * required_torque(q), q
    assert sim.knee_torque_capacity(-math.pi / 4)[1] >= MARGIN * 250.0
    lo, hi = sim.limits.knee_min_rad, sim.limits.knee_max_rad
    assert lo <= -math.pi / 2 and hi >= -math.pi / 4


def test_thesis_rig_cannot_deliver_table4(thesis):
    for q in EXERCISE_KNEES:
        _, hi = thesis.knee_torque_capacity(q)
        assert hi < required_torque(q), q
    assert thesis.knee_torque_capacity(-math.pi / 4)[1] < 0.2 * 237.2


@pytest.mark.parametrize("name", ["thesis_rig", "sim_rig"])
def test_valves_can_slew_a_1hz_force_sinusoid(name):
    """Sec. 5.3: 20%-80% of supply at 1 Hz, rod held mid-stroke, pulling chamber (B):
    the valves' full-open charge/vent rate exceeds the required dP/dt at every phase."""
    d = load_device(name)
    c, ps, pa = d.cylinder, d.supply.pressure_Pa, d.supply.atmosphere_Pa
    _, vb = chamber_volumes(c, c.stroke_m / 2)
    rt = R_AIR_J_kgK * c.temperature_K
    g, w = ps - pa, 2 * math.pi * 1.0
    for i in range(100):
        th = 2 * math.pi * i / 100
        pb = pa + g * (0.5 + 0.3 * math.sin(th))
        need = 0.3 * g * w * math.cos(th)
        volts = 10.0 if need > 0 else 0.0
        avail = rt * valve_mass_flow(d.valve_b, volts, pb, ps, pa, c.temperature_K) / vb
        assert abs(avail) >= 1.5 * abs(need)


def test_save_load_round_trip_and_hash(tmp_path, sim):
    p = tmp_path / "copy.toml"
    save_device(sim, p)
    back = load_device(p)
    assert back == sim
    assert device_hash(back) == device_hash(sim)
    assert len(device_hash(sim)) == 64
    other = replace(sim, supply=replace(sim.supply, pressure_Pa=601325.0))
    assert device_hash(other) != device_hash(sim)
    assert device_from_dict(device_to_dict(sim)) == sim


def test_lugre_friction_round_trip(tmp_path, thesis):
    d = replace(thesis, friction=LuGreFriction(stiction_N=15.0, coulomb_N=10.0,
                                               viscous_N_s_m=40.0))
    p = tmp_path / "lugre.toml"
    save_device(d, p)
    assert load_device(p) == d
    assert isinstance(load_device(p).friction, LuGreFriction)
    assert isinstance(thesis.friction, KarnoppFriction)


# ---------------------------------------------------------------- validation errors
def write(tmp_path, data, name="dev.toml"):
    p = tmp_path / name
    p.write_bytes(tomli_w.dumps(data).encode())
    return p


def mutate(device, section, key, value):
    d = device_to_dict(device)
    t = d
    for part in section.split("."):
        t = t[part]
    if value is None:
        del t[key]
    else:
        t[key] = value
    return d


@pytest.mark.parametrize("section, key, value, dotted, fragment", [
    ("cylinder", "bore_m", -0.02, "cylinder.bore_m", "must be > 0"),
    ("cylinder", "rod_m", 0.5, "cylinder.rod_m", "smaller than the bore"),
    ("cylinder", "bore_m", 80.0, "cylinder.bore_m", "not mm?"),      # unit slips
    ("cylinder", "temperature_K", 20.0, "cylinder.temperature_K", "not deg C?"),
    ("cylinder", "bore_mm", 27.0, "cylinder.bore_mm", "unknown key"),
    ("cylinder", "stroke_m", "7 in", "cylinder.stroke_m", "must be a number"),
    ("cylinder", "stroke_m", None, "cylinder.stroke_m", "missing key"),
    ("linkage", "l3_m", 0.9, "linkage.l3_m", "cannot be assembled"),
    ("linkage", "l3_m", 0.30, "limits.knee_min_rad", "X ="),
    ("limits", "knee_max_rad", -0.01, "limits.knee_max_rad", "stroke"),
    ("limits", "knee_max_rad", 0.5, "limits.knee_max_rad", "(-pi, 0)"),
    ("limits", "max_force_N", 300.0, "limits.max_force_N", "load cell"),
    ("limits", "max_pressure_Pa", 5e5, "limits.max_pressure_Pa", "supply"),
    ("supply", "pressure_Pa", 6e5 - 1e5 + 5e3, None, None),   # valid, below old limit
    ("supply", "pressure_Pa", 5e4, "supply.pressure_Pa", "absolute"),
    ("valve_b", "discharge_coefficient", 1.5, "valve_b.discharge_coefficient", "(0, 1]"),
    ("valve_a", "model", 7, "valve_a.model", "string"),
    ("friction", "model", "coulomb", "friction.model", "karnopp"),
    ("friction", "stiction_N", -5.0, "friction.stiction_N", "> 0"),
    ("friction", "bristle_stiffness_N_m", 1e5, "friction.bristle_stiffness_N_m",
     "unknown key"),
    ("sensors", "camera", {"rate_Hz": 30.0}, "sensors.camera", "unknown key"),
    ("sensors.position", "rate_Hz", 0.0, "sensors.position.rate_Hz", "> 0"),
    ("sensors.position", "measures", "ankle", "sensors.position.measures", "'knee' or 'rod'"),
    ("sensors.position", "measures", "rod", None, None),
    ("sensors.pressure", "range_Pa_gauge", 4e5, "sensors.pressure.range_Pa_gauge",
     "supply"),
])
def test_validation_errors_name_file_key_value(tmp_path, thesis, section, key, value,
                                               dotted, fragment):
    p = write(tmp_path, mutate(thesis, section, key, value))
    if dotted is None:
        load_device(p)
        return
    with pytest.raises(ConfigError) as ei:
        load_device(p)
    e = ei.value
    msg = str(e)
    assert str(p) in msg and e.file == str(p)
    assert e.key == dotted and f"'{dotted}'" in msg
    assert fragment in msg
    if value is not None and not isinstance(value, dict) and dotted.endswith(key):
        assert repr(value) in msg
        assert e.value == value


def test_top_level_errors(tmp_path, thesis):
    d = device_to_dict(thesis)
    d["colour"] = "red"
    with pytest.raises(ConfigError, match="'colour'.*unknown key"):
        load_device(write(tmp_path, d))
    d = device_to_dict(thesis)
    del d["limits"]
    with pytest.raises(ConfigError, match="'limits'.*missing table"):
        load_device(write(tmp_path, d))
    d = device_to_dict(thesis)
    del d["sensors"]["position"]
    with pytest.raises(ConfigError, match="'sensors.position'.*missing table"):
        load_device(write(tmp_path, d))
    d = device_to_dict(thesis)
    d["name"] = ""
    with pytest.raises(ConfigError, match="'name'"):
        load_device(write(tmp_path, d))


def test_bad_files(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("name = [unclosed\n")
    with pytest.raises(ConfigError, match="invalid TOML") as ei:
        load_device(p)
    assert ei.value.file == str(p)
    with pytest.raises(ConfigError, match="not found"):
        load_device(tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="not found"):
        load_device("no_such_device")


def test_programmatic_construction_validates(thesis):
    with pytest.raises(ConfigError) as ei:
        replace(thesis, limits=replace(thesis.limits, knee_max_rad=-0.05))
    assert ei.value.key == "limits.knee_max_rad"
    assert isinstance(thesis, Device)
