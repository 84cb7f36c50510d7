"""``inverse_method = "bank"``: a session really runs on the thesis' force bank
(exoapp/session/_bank.py), records which bank, and bad combinations are refused at
validation, before anything is opened or moved."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from exoapp.cli import main
from exoapp.errors import ConfigError
from exoapp.session.codes import State
from exoapp.session.protocol import load_protocol, protocol_to_dict
from exoapp.session.run import run_session
from exoapp.session.samples import read_session
from tests.session.quick import quick_head

PROTOCOL = quick_head("bank_quick") + """inverse_method = "{method}"
{extra}
[controller]
name = "feedforward_pi"
[controller.gains]
crossover_rad_s = 90.0
ki_kp_ratio = 10.0
dither_fade_speed_m_s = 0.02
velocity_lead_s = 0.02
[emg]
threshold_frac_mvc = 0.05
hold_s = 0.2
[timing]
dither_s = 0.5
rest_s = 0.5
[limits]
max_knee_velocity_rad_s = 3.0
[recording]
enabled = true
directory = "sessions"
"""
# a constant force (Table 4 set 1) and one rising 200 -> 800 N (set 7: the vasti saturate
# on the way, the bank's hardest fit)
SETS = """
[[sets]]
profile = "table4_set1"
mode = "direct"
repetitions = 2
[[sets]]
profile = "table4_set7"
mode = "direct"
repetitions = 2
"""
BLEND_S = 0.4     # the engine's bumpless hand-over into TRACK (not the planner's force)


def _write(tmp_path, method="bank", sets=SETS, extra="", name="p.toml"):
    path = tmp_path / name
    path.write_text(PROTOCOL.format(method=method, extra=extra) + sets)
    return path


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    """The same quick protocol, exact and bank, same seed, lockstep, recorded."""
    out = {}
    for method in ("exact", "bank"):
        d = tmp_path_factory.mktemp(method)
        p = load_protocol(_write(d, method))
        res = run_session(p, out_dir=d / "out", seed=3)
        assert res.outcome == "completed", res
        out[method] = (p, read_session(res.directory))
    return out


def _setup(p):
    from exoapp.model.device import load_device
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, load_model
    from exoapp.model.subject import load_subject
    from exoapp.optimize.bank import digest_of
    from exoapp.optimize.inverse import InverseSolver
    from exoapp.session._bank import session_banks
    from exoapp.session.engine import SEATED_HIP_RAD
    from exoapp.session.planner import ForcePlanner

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model(p.model)
    body = load_subject(p.subject)
    leg, dev = LegModel(body), load_device(p.device)
    inv = InverseSolver(model, leg, constrained_joints=p.constrained_joints)
    posture = (SEATED_HIP_RAD, 0.0)
    banks = session_banks(p, model=model, leg=leg, device=dev, inverse=inv, posture=posture,
                          subject_digest=digest_of(body.to_dict()))
    kw = dict(model=model, leg=leg, linkage=dev.linkage, inverse=inv, posture=posture,
              knee_limits_rad=(dev.limits.knee_min_rad, dev.limits.knee_max_rad))
    return banks, ForcePlanner(p, banks=banks, **kw), ForcePlanner(p, **kw)


def _replay(p, s):
    """Every TRACK tick of recording ``s`` through a bank planner and an exact one, at the
    recorded knee estimate, velocity and direction, as the engine calls them (one control
    period ahead, the rate limit on the session clock, restarted on entering TRACK)."""
    banks, bank_pl, exact_pl = _setup(p)
    c = s.column
    t, st, si = c("t_s"), c("state"), c("set_index")
    knee, kv, dr = c("knee_angle_rad"), c("knee_velocity_rad_s"), c("direction")
    lead = 1.0 / p.loop_rate_Hz
    rows, prev, t_in = [], None, -math.inf
    for i in range(len(t)):
        if st[i] != State.TRACK:
            prev = st[i]
            continue
        if prev != State.TRACK:
            bank_pl.restart()
            exact_pl.restart()
            if prev == State.WAIT_EMG:
                t_in = t[i]
        prev = st[i]
        cs = p.sets[int(si[i]) - 1]
        n0 = bank_pl.bank_limited_ticks
        b = bank_pl.plan(cs, knee[i], kv[i], direction=int(dr[i]), now_s=t[i], lead_s=lead)
        e = exact_pl.plan(cs, knee[i], kv[i], direction=int(dr[i]), now_s=t[i], lead_s=lead)
        ahead = knee[i] + kv[i] * lead
        rows.append((i, cs.index, b.force_N, e.force_N, b.muscle_predicted_N,
                     bank_pl.bank_limited_ticks > n0, t[i] - t_in >= BLEND_S,
                     cs.range_rad[0] <= ahead <= cs.range_rad[1]))
    return banks, bank_pl, np.array(rows, dtype=float)


def test_the_manifest_says_bank_and_records_each_bank(sessions):
    from exoapp.optimize.bank import digest_of
    from exoapp.session.engine import SEATED_HIP_RAD

    p, s = sessions["bank"]
    assert s.manifest["protocol"]["inverse_method"] == "bank"
    inv = s.manifest["inverse"]
    assert inv["method"] == "bank" and isinstance(inv["exact_ticks"], int)
    assert [b["set"] for b in inv["banks"]] == [1, 2]
    for b, cs in zip(inv["banks"], p.sets):
        assert b["digest"] == digest_of(b["bank"])
        assert b["knee_range_rad"] == pytest.approx(list(cs.range_rad))
        assert b["hip_rad"] == SEATED_HIP_RAD and b["ankle_rad"] == 0.0
        assert b["lookup"] == "nearest" and b["poly_order"] == 4
        v = b["velocities_rad_s"]        # multiples of half the set's speed, to the limit
        assert v[0] == pytest.approx(-3.0) and v[-1] == pytest.approx(3.0)
        assert 0.25 in [round(x, 12) for x in v] and len(v) == 25
        assert 0 < b["fit_error_N"] <= b["lookup_error_N"] < 25
        assert b["bank"]["profile_name"] == cs.profile
    assert sessions["exact"][1].manifest["inverse"] == {"method": "exact"}


def test_bank_file_in_the_manifest_loads(sessions, tmp_path):
    """The recorded bank is a bank file `exoapp bank show` reads, keyed to its setup."""
    from exoapp.optimize.bank import BankKey, load_bank

    b = sessions["bank"][1].manifest["inverse"]["banks"][0]
    path = tmp_path / "b.json"
    path.write_text(json.dumps(b["bank"]))
    bank = load_bank(path, expect=BankKey(**b["bank"]["key"]))
    assert bank.velocities_rad_s == tuple(b["velocities_rad_s"])
    assert main(["bank", "show", str(path)]) == 0


def test_bank_forces_differ_from_exact_within_the_documented_accuracy(sessions, capsys):
    """The old code ran the exact inverse under a manifest saying "bank": every recorded
    force equalled the exact one. Now the recorded cylinder force is the bank's lookup and
    differs from the exact inverse's at the same state, by at most the bank's
    ``lookup_error_N``."""
    p, s = sessions["bank"]
    banks, bank_pl, r = _replay(p, s)
    F = s.column("desired_actuator_force_N")
    idx = r[:, 0].astype(int)
    settled = r[:, 6] == 1
    # the session commanded what the bank planner gives (after the hand-over blend)
    assert np.array_equal(F[idx[settled]], r[settled, 2])
    # ... and the model's prediction is the one for the force commanded
    assert np.array_equal(s.column("predicted_muscle_force_N")[idx], r[:, 4])
    limited = r[:, 5] == 1
    _prediction_is_the_models(p, s, idx[~limited & (r[:, 7] == 1)])
    assert bank_pl.bank_limited_ticks == s.manifest["inverse"]["exact_ticks"]
    lines = []
    for k, sb in banks.items():
        m = (r[:, 1] == k) & ~limited & (r[:, 7] == 1)
        d = r[m, 2] - r[m, 3]
        assert m.sum() > 1000
        assert np.abs(d).max() <= sb.lookup_error_N + 1e-9, (k, np.abs(d).max())
        assert np.abs(d).max() > 0.5             # not the exact inverse under another name
        assert np.count_nonzero(d) > 0.99 * m.sum()
        lines.append(f"set {k + 1}: bank - exact cylinder force max {np.abs(d).max():.2f} N, "
                     f"RMS {np.sqrt(np.mean(d ** 2)):.2f} N (bound {sb.lookup_error_N:.2f} N) "
                     f"over {m.sum()} ticks")
    # a tick whose target the way back's limit lowered is solved exactly (no bank entry)
    assert np.array_equal(r[limited, 2], r[limited, 3])
    with capsys.disabled():
        print("\n" + "\n".join(lines))


def _prediction_is_the_models(p, s, rows):
    """Independently of the planner: the recorded prediction of the target muscle is the
    forward static optimization's for the recorded actuator torque (the engine plans one
    control period ahead), not the desired force copied; on the constant set it is not
    the profile's 200 N."""
    from exoapp.session.engine import SEATED_HIP_RAD

    _, pl, _ = _setup(p)
    c = s.column
    knee, kv = c("knee_angle_rad")[rows], c("knee_velocity_rad_s")[rows]
    tau, pred = c("desired_actuator_torque_Nm")[rows], c("predicted_muscle_force_N")[rows]
    j, lead = pl.j, 1.0 / p.loop_rate_Hz
    for k, v, t, f in list(zip(knee, kv, tau, pred))[::50]:
        q = (SEATED_HIP_RAD, k + v * lead, 0.0)
        p_act = pl.leg.passive_tuple(q, (0.0, v, 0.0))[1] + pl._damping * v
        assert pl.inv.forces_for_torque(q, -p_act - t)[j] == pytest.approx(f, abs=1e-9)
    const = c("set_index")[rows] == 1
    assert np.count_nonzero(pred[const] != 200.0) > 0.99 * const.sum()
    assert np.abs(pred[const] - 200.0).max() < 10.0


def test_target_muscle_force_error_of_a_bank_session_is_reported(sessions, capsys):
    """The true rectus femoris force (the virtual subject's) against the profile, in the
    range of motion: the bank session's error, next to the exact session's."""
    out = {}
    for method, (p, s) in sessions.items():
        c = s.column
        st, si, knee = c("state"), c("set_index"), c("true_knee_angle_rad")
        fd, ft = c("desired_muscle_force_N"), c("f_true_rectus_femoris")
        for cs in p.sets:
            lo, hi = cs.range_rad
            m = (st == State.TRACK) & (si == cs.index + 1) & (knee >= lo) & (knee <= hi)
            e = ft[m] - fd[m]
            out[method, cs.index] = 100 * np.sqrt(np.mean(e ** 2)) / np.mean(fd[m])
    with capsys.disabled():
        print("\ntarget muscle force RMS error, % of the mean desired: " + "; ".join(
            f"set {k + 1} exact {out['exact', k]:.1f} %, bank {out['bank', k]:.1f} %"
            for k in (0, 1)))
    for k in (0, 1):
        # the bank's ~1 % fit error is small against the loop's own tracking error
        assert out["bank", k] < out["exact", k] + 5.0, out


# ------------------------------------------------------------------ refusals
@pytest.mark.parametrize("sets,extra,key,value,words", [
    (SETS.replace('"table4_set7"\nmode = "direct"', '"table4_set7"\nmode = "indirect"'),
     "", "sets[1].mode", "indirect", ("no indirect mode", "exact")),
    ('[[sets]]\nprofile = "example_pyramid"\nmode = "direct"\n', "", "sets[0].profile",
     "example_pyramid", ("does not declare", "uses()")),
    # the bank's states take the direction from the velocity's sign and t from the range:
    # not what the session gives such a profile
    ('[[sets]]\nprofile = "example_eccentric"\nmode = "direct"\n', "", "sets[0].profile",
     "example_eccentric", ("depends on direction", "exact")),
    (SETS, 'constrained_joints = ["hip", "knee"]', "constrained_joints", "hip",
     ("knee row only",)),
    (SETS, "[bank]\nvelocities_rad_s = [0.0, 0.3]", "bank.velocities_rad_s", "[0.0, 0.3]",
     ("does not cover set 1", "+-0.5 rad/s")),
    (SETS, "[bank]\nvelocities_rad_s = [-30.0, 0.0, 30.0]", "bank.velocities_rad_s",
     "30.0", ("beyond the knee velocity limit", "deg/s")),
    (SETS, "[bank]\nvelocities_rad_s = [-0.5, 0.5, 0.5]", "bank.velocities_rad_s", "0.5",
     ("twice",)),
    (SETS, "[bank]\nvelocities_rad_s = []", "bank.velocities_rad_s", "[]", ("non-empty",)),
    (SETS, '[bank]\nlookup = "linear"', "bank.lookup", "linear", ("'nearest', 'interp'",)),
    (SETS, "[bank]\npoints = 20", "bank.points", "20", ("unknown key",)),
])
def test_bad_bank_combinations_are_refused_at_validation(tmp_path, sets, extra, key, value,
                                                         words):
    path = _write(tmp_path, sets=sets, extra=extra)
    with pytest.raises(ConfigError) as ei:
        load_protocol(path, check_feasibility=False)
    msg = str(ei.value)
    assert "\n" not in msg and ei.value.file == str(path) and str(path) in msg
    assert f"key '{key}'" in msg and value in msg, msg
    for w in words:
        assert w in msg, msg


def test_a_bank_table_needs_the_bank_method(tmp_path):
    path = _write(tmp_path, method="exact", extra='[bank]\nlookup = "nearest"')
    with pytest.raises(ConfigError, match="key 'bank'.*only for inverse_method = 'bank'"):
        load_protocol(path, check_feasibility=False)


def test_a_refused_bank_protocol_runs_nothing(tmp_path, capsys):
    path = _write(tmp_path, sets=SETS.replace('"table4_set7"\nmode = "direct"',
                                              '"table4_set7"\nmode = "indirect"'))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "sets[1].mode" in err and str(path) in err
    assert not out.exists()


def test_protocol_check_shows_the_bank(tmp_path, capsys):
    path = _write(tmp_path, extra="[bank]\nvelocities_rad_s = [-0.6, 0.0, 0.6]\n"
                                  'lookup = "interp"')
    assert main(["protocol", "check", str(path)]) == 0
    out = capsys.readouterr().out
    assert "inverse bank" in out and "force bank: each set's range, velocities -0.6, 0, 0.6 " \
        "rad/s; lookup interpolated" in out
    p = load_protocol(path)
    assert protocol_to_dict(p)["bank"] == {"velocities_rad_s": [-0.6, 0.0, 0.6],
                                           "lookup": "interp"}


def test_an_explicit_grid_and_interp_are_used(tmp_path):
    path = _write(tmp_path, sets='[[sets]]\nprofile = "table4_set1"\nmode = "direct"\n',
                  extra="[bank]\nvelocities_rad_s = [-0.6, 0.0, 0.6]\nlookup = \"interp\"")
    banks, bank_pl, _ = _setup(load_protocol(path))
    sb = banks[0]
    assert sb.bank.velocities_rad_s == (-0.6, 0.0, 0.6) and sb.lookup == "interp"
    # interpolated between the neighbours
    mid = 0.5 * (sb.bank.lookup(-1.2, 0.0) + sb.bank.lookup(-1.2, 0.6))
    assert sb.force(-1.2, 0.3) == pytest.approx(mid)
    # outside the set's range the bank holds nothing: the planner solves exactly there (its
    # end value was up to ~100 N off the physics a few degrees past the end)
    assert sb.covers(-1.2) and not sb.covers(-2.0) and not sb.covers(-0.7)
    _, exact_pl = _setup(load_protocol(path))[1:]
    cs = bank_pl.p.sets[0]
    for knee in (-2.0, -0.7):
        n0 = bank_pl.bank_limited_ticks
        assert bank_pl.plan(cs, knee, 0.3).force_N == exact_pl.plan(cs, knee, 0.3).force_N
        assert bank_pl.bank_limited_ticks == n0 + 1
    assert bank_pl.plan(cs, -1.2, 0.3).force_N == pytest.approx(sb.force(-1.2, 0.3))
