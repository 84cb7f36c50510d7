"""Feasibility check, preview data, plot and dry run; the thesis' Table 4 profiles."""

import math

import pytest

from exoapp.errors import InputError, ProfileError
from exoapp.optimize.inverse import InverseSolver
from exoapp.profile import ProfileState, check_profile, load_profile
from exoapp.profile.bridge import bank_source
from exoapp.profile.declarative import parse_toml_profile
from exoapp.profile.preview import dry_run, preview_data

KNEES = (-math.pi / 2, -3 * math.pi / 8, -math.pi / 4)          # s = 0, 0.5, 1
TABLE4 = {1: (200, 200, 200), 2: (287.5, 287.5, 287.5), 3: (375, 375, 375),
          4: (462.5, 462.5, 462.5), 5: (550, 550, 550), 6: (200, 350, 500),
          7: (200, 500, 800), 8: (650, 350, 50), 9: (650, 500, 350)}
# SEED-NOTES 8: knee muscle torque (N m) giving the Table 4 force, knee row only
TORQUES = {1: (-127.8, -149.9, -213.0), 3: (-143.4, -162.9, -220.1),
           5: (-148.5, -168.4, -227.1), 7: (-127.8, -166.8, -237.2),
           8: (-151.3, -162.1, -54.1)}


def prof(text, name="t"):
    return parse_toml_profile(text, f"{name}.toml", default_name=name)


def simple(formula, rom="[-90, -45]", extra=""):
    return prof(f'[profile]\nmuscle = "rectus_femoris"\nrom_deg = {rom}\n{extra}'
                f'[force]\nformula = "{formula}"\n')


@pytest.mark.parametrize("n", sorted(TABLE4))
def test_table4_values_at_s_0_half_1(n):
    p = load_profile(f"table4_set{n}")
    assert p.muscles == ("rectus_femoris",) and p.kind == "toml"
    assert p.rom_rad == pytest.approx((-math.pi / 2, -math.pi / 4))
    for knee, want in zip(KNEES, TABLE4[n]):
        assert p.position(knee) == pytest.approx((knee + math.pi / 2) / (math.pi / 4))
        assert p.desired(ProfileState(knee)).force_N == pytest.approx(want)


@pytest.mark.parametrize("n", sorted(TORQUES))
def test_table4_muscle_torques_match_seed_notes(n, model):
    p = load_profile(f"table4_set{n}")
    inv = InverseSolver(model)                       # massless leg
    for knee, want in zip(KNEES, TORQUES[n]):
        f = p.desired(ProfileState(knee)).force_N
        r = inv.solve("rectus_femoris", f, (0.0, knee, 0.0))
        assert r.status == "ok"
        assert r.muscle_torque_Nm[1] == pytest.approx(want, abs=0.1)
        assert r.actuator_torque_Nm == pytest.approx(-want, abs=0.1)   # flexing, > 0


def test_sign_convention_massless_set1():
    r = check_profile(load_profile("table4_set1"), subject=None, device=None, n_angles=2,
                      n_speeds=1)
    assert r.ok and r.subject is None and r.device is None
    assert r.peak_actuator_torque_Nm == pytest.approx(213.0, abs=0.1)


@pytest.mark.parametrize("n", sorted(TABLE4))
def test_table4_passes_on_sim_rig_and_fails_on_thesis_rig(n):
    p = load_profile(f"table4_set{n}")
    ok = check_profile(p)                            # thesis subject, sim_rig device
    assert ok.ok, ok.summary()
    assert ok.device == "sim_rig" and ok.subject is not None
    assert ok.peak_cylinder_force_N < 0               # resisting extension = pulling
    bad = check_profile(p, device="thesis_rig", n_angles=7, n_speeds=1)
    assert not bad.ok
    assert all(f.kind == "device" for f in bad.failures)
    assert len(bad.failures) == bad.points_checked    # every point, each reported
    f = bad.failures[0]
    assert "pull" in f.reason and "bar" in f.reason and f.cylinder_force_N < 0
    with pytest.raises(ProfileError, match="fails its check"):
        bad.raise_for_failure()
    ok.raise_for_failure()


def test_muscle_side_failures():
    over = check_profile(simple("1200"), device=None, n_angles=5, n_speeds=1)
    assert not over.ok and all("exceeds f_max 1000 N" in f.reason for f in over.failures)
    # the soleus does not cross the knee: no knee torque gives it any force
    sol = prof('[profile]\nmuscle = "soleus"\nrom_deg = [-90, -45]\n[force]\nformula = "300"\n')
    r = check_profile(sol, device=None, n_angles=5, n_speeds=1)
    assert not r.ok and {f.kind for f in r.failures} == {"muscle"}
    assert all("unattainable" in f.reason and "at most 0.0 N" in f.reason
               for f in r.failures)


def test_evaluation_failures_are_points():
    r = check_profile(simple("200 / (knee + pi/2)"), device=None, n_angles=5, n_speeds=1)
    ev = [f for f in r.failures if f.kind == "evaluation"]
    assert ev and all(f.knee_rad == pytest.approx(-math.pi / 2) for f in ev)
    assert "division by zero" in ev[0].reason
    neg = check_profile(simple("200 - 600 * s"), device=None, n_angles=5, n_speeds=1)
    assert any("muscles only pull" in f.reason for f in neg.failures)


def test_smoothness():
    step = check_profile(simple("200 if s < 0.5 else 400"), device=None, n_speeds=1)
    assert any(f.kind == "smoothness" and "jumps by +200.0 N" in f.reason
               for f in step.failures)
    fast = check_profile(simple("200 + 300 * min(t / 0.1, 1)"), device=None, n_speeds=1)
    assert any(f.kind == "smoothness" and "N/s" in f.reason for f in fast.failures)


def test_declaration_failures():
    wide = check_profile(simple("200", rom="[-150, -45]"), device=None)
    assert not wide.ok and "outside the model's knee range" in wide.failures[0].reason
    assert wide.points_checked == 0
    dev = check_profile(simple("200", rom="[-105, -5]"), n_angles=3, n_speeds=1)
    assert any(f.kind == "device" and "outside device 'sim_rig'" in f.reason
               for f in dev.failures)
    two = load_profile("example_two_muscle")
    r = check_profile(two)
    assert not r.ok and r.failures[0].kind == "declaration"
    assert "inverse solver takes one target muscle" in r.summary()
    bad_param = check_profile(simple("200"), params={"nope": 1})
    assert not bad_param.ok and "unknown parameter" in bad_param.failures[0].reason


def test_repetitions_sampled_only_when_used():
    const = check_profile(load_profile("table4_set1"), n_angles=3, n_speeds=1)
    assert const.points_checked == 3 * 3
    pyr = load_profile("example_pyramid")                 # Python: unknown dependencies
    r = check_profile(pyr, n_angles=3, n_speeds=1)
    assert r.ok and r.points_checked == 3 * 3 * pyr.repetitions * pyr.sets


def test_examples_pass():
    for name in ("example_eccentric", "example_table", "example_pyramid"):
        r = check_profile(load_profile(name))
        assert r.ok, r.summary()


def test_preview_data_and_plot(tmp_path):
    p = load_profile("table4_set7")
    d = preview_data(p, n=21)
    assert [c.label for c in d.curves] == ["static", "extending 45 deg/s", "flexing 45 deg/s"]
    c = d.curves[0]
    assert c.desired_N[0][1][0] == pytest.approx(200) and c.desired_N[0][1][-1] == \
        pytest.approx(800)
    assert all(c.attainable) and all(t > 0 for t in c.actuator_torque_Nm)
    assert all(f < 0 for f in c.cylinder_force_N)
    assert len(d.torque_capacity_Nm) == 21 and d.cylinder_range_N[0] < 0
    thesis = preview_data(p, n=5, device="thesis_rig")
    assert not any(thesis.curves[0].attainable)
    from exoapp.profile.plot import plot_preview
    out = plot_preview(d, tmp_path / "p.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    plot_preview(preview_data(load_profile("example_two_muscle"), n=5), tmp_path / "t.png")
    with pytest.raises(InputError, match="png"):
        plot_preview(d, tmp_path / "p.jpg")


def test_dry_run_gates_on_check():
    run = dry_run(load_profile("table4_set6"), dt_s=0.05, repetitions=2, sets=1)
    assert run.report.ok
    assert run.repetition[0] == 0 and run.repetition[-1] == 1
    assert min(run.desired_N) == pytest.approx(200) and max(run.desired_N) == \
        pytest.approx(500)
    assert all(f < 0 for f in run.cylinder_force_N)
    assert all(b > a for a, b in zip(run.time_s, run.time_s[1:]))
    with pytest.raises(ProfileError, match="fails its check"):
        dry_run(load_profile("table4_set1"), device="thesis_rig")
    with pytest.raises(InputError, match="velocity"):
        dry_run(load_profile("table4_set1"), velocity_rad_s=10.0)


def test_bank_source(model):
    fn, name, digest = bank_source("table4_set6", "rectus_femoris", model)
    assert name == "table4_set6" and len(digest) == 16
    assert fn(-math.pi / 2, 0.3) == pytest.approx(200) and fn(-math.pi / 4, -0.3) == \
        pytest.approx(500)
    with pytest.raises(ProfileError, match="not vasti"):
        bank_source("table4_set6", "vasti", model)
    with pytest.raises(ProfileError, match="repetitions or sets"):
        bank_source("example_table", "rectus_femoris", model)


def test_the_device_failure_names_the_lesser_of_capacity_and_force_limit():
    # thesis_rig: the cylinder could pull 314 N, its load cell caps it at 222 N: the check
    # said "pull capacity 314 N" and never named the 222 N limit (README: 35 N m = 222 N)
    bad = check_profile(load_profile("table4_set1"), device="thesis_rig", n_angles=3,
                        n_speeds=1)
    r = bad.failures[0].reason
    assert "usable pull 222 N" in r and "limits.max_force_N" in r, r
    assert "314 N" in r and "bar abs" in r, r
    # where the cylinder is the lesser, it is the one named
    import dataclasses

    from exoapp.model.device import load_device
    dev = load_device("thesis_rig")
    sen = dataclasses.replace(dev.sensors, load_cell=dataclasses.replace(
        dev.sensors.load_cell, range_N=1000.0))
    wide = dataclasses.replace(dev, sensors=sen,
                               limits=dataclasses.replace(dev.limits, max_force_N=900.0))
    r = check_profile(load_profile("table4_set1"), device=wide, n_angles=3,
                      n_speeds=1).failures[0].reason
    assert "usable pull 314 N" in r and "cylinder's pull capacity" in r, r
    assert "limits.max_force_N 900 N" in r, r


def test_a_two_muscle_check_reports_each_muscle_peak_not_zero():
    # it printed "peak desired force 0.0 N; peak actuator torque +0.0 N m": nothing is
    # solved for two target muscles, and the peaks came from the solved points only
    r = check_profile(load_profile("example_two_muscle"), n_angles=5, n_speeds=1)
    assert dict(r.peak_forces_N) == {"rectus_femoris": pytest.approx(300.0),
                                     "vasti": pytest.approx(3000.0)}
    assert r.peak_force_N == pytest.approx(3000.0) and r.peak_actuator_torque_Nm is None
    head = r.lines()[2]
    assert "rectus_femoris 300.0 N, vasti 3000.0 N" in head, head
    assert "actuator torque not solved" in head and "+0.0 N m" not in head, head
    one = check_profile(load_profile("table4_set1"), device=None, n_angles=3, n_speeds=1)
    assert one.peak_forces_N == (("rectus_femoris", pytest.approx(200.0)),)
    assert "peak desired force 200.0 N; peak actuator torque +" in one.lines()[2]


def test_the_summary_names_the_worst_problem_first():
    """A profile both rough and beyond the muscle's f_max was summarized by its
    roughness (the first found), the f_max violation out of sight."""
    from exoapp.profile.check import CheckPoint, CheckReport

    rep = CheckReport("p", "file", "thesis", None, "sim_rig", 10, (
        CheckPoint("smoothness", "jumps 900 N between samples"),
        CheckPoint("muscle", "desired 4500 N exceeds f_max 1000 N", knee_rad=-1.2,
                   knee_velocity_rad_s=0.5)))
    assert "first: [muscle]" in rep.summary() and "f_max" in rep.summary()
