"""Whole sessions on the simulator: the engine, the runner, recording, faults, the CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exoapp.cli import main
from exoapp.session.codes import State
from exoapp.session.protocol import load_protocol
from exoapp.session.run import run_session
from exoapp.session.samples import read_session
from tests.session.quick import quick_head, run_with_emg_lost

REPO = Path(__file__).resolve().parents[2]

MINI = quick_head("mini") + """[controller]
name = "pi"
[emg]
threshold_frac_mvc = 0.08
hold_s = 0.2
[timing]
dither_s = 0.3
rest_s = 0.5
[recording]
enabled = true
directory = "sessions"
"""


def _protocol(tmp_path, sets: str, extra: str = "") -> Path:
    p = tmp_path / "mini.toml"
    p.write_text(MINI + extra + sets)
    return p


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    res = run_session(load_protocol("quick_demo"), out_dir=out, seed=3)
    return res, read_session(res.directory)


def test_quick_demo_runs_through_every_state(demo):
    res, s = demo
    assert res.outcome == "completed" and not res.faults
    assert s.complete and s.manifest["outcome"] == "completed"
    path = [(e["source"], e["dest"]) for e in s.events if e["kind"] == "transition"]
    dests = [d for _, d in path]
    for st in ("calibrate_stiction", "dither", "wait_emg", "track", "rest", "done"):
        assert st in dests, (st, dests)
    # every repetition of both sets counted (2 + 2); a transition's rep counts those
    # done (the one into REST said 1 after the second), the samples' rep_index is 0, 1
    reps = [e["rep"] for e in s.events if e.get("trigger") == "rep_done"]
    assert reps == [1, 2, 1, 2]
    assert set(np.unique(s.column("rep_index"))) == {0.0, 1.0}
    # stiction recovered by the in-session saw-tooth (sim_rig: 60 N)
    assert s.manifest["calibration"]["stiction_N"] == pytest.approx(60, rel=0.1)


def test_the_last_set_unloads_before_done_vents(demo):
    """REST -> DONE had no time guard after the last set: DONE vented 2 ms into the REST
    at the set's full load (-538 N), kicking the knee. Now the force fades out first."""
    _, s = demo
    st, t = s.column("state"), s.column("t_s")
    done = np.flatnonzero(st == State.DONE)
    assert len(done)
    k = int(done[0])
    rest = np.flatnonzero(st[:k] != State.REST)[-1] + 1      # the last REST's first row
    assert t[k] - t[rest] >= 1.0 - 1e-9                     # 2 x unload_s (0.5 s)
    f_des, f = s.column("desired_actuator_force_N"), s.column("force_N")
    assert abs(f[rest]) > 300.0                             # it began loaded (~520 N)
    # and vented with a fraction of that (the hold's damping as the leg lets go, ~70 N)
    assert abs(f_des[k - 1]) < 0.25 * abs(f[rest]) and abs(f[k - 1]) < 0.25 * abs(f[rest])
    assert np.max(np.abs(s.column("knee_velocity_rad_s")[rest:k + 1])) < 1.0


def test_a_held_rest_still_unloads_after_the_last_set(tmp_path):
    """rest_action = "hold" holds a set's force through the rests between sets; after the
    last one the force fades out before DONE vents all the same."""
    path = tmp_path / "hold.toml"
    path.write_text(MINI.replace("rest_s = 0.5", 'rest_s = 0.5\nrest_action = "hold"')
                    + '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\n'
                      'repetitions = 1\n')
    p = load_protocol(path)
    assert p.rest_action == "hold"
    s = read_session(run_session(p, out_dir=tmp_path / "out", seed=1).directory)
    st, f = s.column("state"), s.column("force_N")
    k = int(np.flatnonzero(st == State.DONE)[0])
    rest = np.flatnonzero(st[:k] != State.REST)[-1] + 1
    assert abs(f[k - 1]) < 0.25 * abs(f[rest])


def test_emg_wait_holds_the_leg_and_tracking_follows_the_profile(demo):
    _, s = demo
    st, knee = s.column("state"), s.column("true_knee_angle_rad")
    first_set = s.column("set_index") == 1
    wait = (st == State.WAIT_EMG) & first_set
    assert wait.any()
    # the machine holds: the knee stays near where the wait began (stick-slip of the 60 N
    # seals and the start load ramping in give a few degrees)
    assert np.ptp(knee[wait]) < 0.25
    assert np.median(np.abs(knee[wait] - knee[wait][0])) < 0.06
    track = (st == State.TRACK) & (s.column("set_index") == 1)
    assert np.allclose(s.column("desired_muscle_force_N")[track], 200.0)   # table4_set1
    # direct mode: the controller's model predicts exactly the desired force
    np.testing.assert_allclose(s.column("predicted_muscle_force_N")[track], 200.0, atol=1e-6)
    # the measured actuator force follows the desired one (PI, moving leg)
    fd, fm = s.column("desired_actuator_force_N")[track], s.column("force_N")[track]
    assert np.sqrt(np.mean((fm - fd) ** 2)) < 0.06 * np.mean(np.abs(fd))
    # the virtual subject's true rectus femoris force is near the desired one on average
    ft = s.column("f_true_rectus_femoris")[track & (s.column("direction") > 0)]
    assert abs(np.mean(ft) - 200.0) < 30.0
    # EMG envelope of the target muscle is above the threshold when tracking starts
    env = s.column("emg_env_rectus_femoris")
    first = int(np.flatnonzero(track)[0])
    assert env[first] > 0.05


def test_safe_outside_actuating_states_and_vented_at_the_end(demo):
    _, s = demo
    st = s.column("state")
    va, vb = s.column("valve_a_V"), s.column("valve_b_V")
    for code in (State.IDLE, State.DONE, State.FAULT, State.ABORTED):
        sel = st == code
        assert np.all(va[sel] == 0.0) and np.all(vb[sel] == 0.0)
    assert va[-1] == 0.0 and vb[-1] == 0.0 or st[-1] in (State.REST,)


def test_missing_emg_is_a_fault_not_a_trigger(tmp_path):
    p = load_protocol(_protocol(tmp_path, '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\n'
                                          'repetitions = 1\n'))
    res = run_with_emg_lost(p, tmp_path)
    assert res.outcome == "fault"
    assert res.faults and res.faults[0]["cause"] == "emg"
    s = read_session(res.directory)
    assert "TRACK" not in {e.get("dest", "").upper() for e in s.events}
    assert s.manifest["faults"][0]["cause"] == "emg"
    assert s.column("valve_a_V")[-1] == 0.0 and s.column("valve_b_V")[-1] == 0.0


def test_indirect_mode_holds_the_knee_muscle_torque(tmp_path):
    sets = ('[[sets]]\nprofile = "table4_set3"\nmode = "indirect"\nrepetitions = 1\n')
    res = run_session(load_protocol(_protocol(tmp_path, sets)), out_dir=tmp_path, seed=1)
    assert res.outcome == "completed"
    s = read_session(res.directory)
    track = s.column("state") == State.TRACK
    f_pred = s.column("predicted_muscle_force_N")[track]
    knee = s.column("knee_angle_rad")[track]
    # constant muscle torque: the predicted rectus femoris force falls as the knee extends
    assert f_pred[knee < -1.5].mean() > f_pred[knee > -0.9].mean() + 50
    assert np.all(s.column("mode")[track] == 1)


def test_operator_pause_mid_repetition_then_resume_completes_the_set(tmp_path):
    # a pause vents at once and the loaded leg kicks out (README "Known limits"): give the
    # supervisor Table 4's velocity limit, not MINI's default 1 rad/s
    sets = '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\nrepetitions = 3\n'
    p = load_protocol(_protocol(tmp_path, sets, "[limits]\nmax_knee_velocity_rad_s = 3.0\n"))
    plan = {"paused_at": None, "resumed": False}

    def progress(engine):
        t, st = engine.ctx.now_s, engine.state
        if plan["paused_at"] is None and st is State.TRACK and engine.ctx.rep == 1 \
                and engine.knee > -1.2:
            engine.request("pause")
            plan["paused_at"] = t
        elif plan["paused_at"] is not None and not plan["resumed"] \
                and st is State.PAUSED and t - plan["paused_at"] > 3.0:
            engine.request("resume")
            plan["resumed"] = True

    res = run_session(p, out_dir=tmp_path, seed=2, progress=progress, max_duration_s=120)
    assert plan["resumed"] and res.outcome == "completed", res.faults
    s = read_session(res.directory)
    moves = [(e.get("trigger"), e.get("dest")) for e in s.events if e.get("kind") == "transition"]
    assert ("resume", "wait_emg") in moves                # re-engages, not straight to TRACK
    after = moves[moves.index(("resume", "wait_emg")):]
    assert after[1] == ("emg_ok", "track")
    # three repetitions counted in all: the interrupted one was done again
    assert sum(1 for m in moves if m[0] == "rep_done") == 3
    paused = s.column("state") == State.PAUSED
    assert paused.sum() > 1000
    assert np.all(s.column("valve_a_V")[paused] == 0.0) and np.all(
        s.column("valve_b_V")[paused] == 0.0)


def test_physiologists_profile_from_the_guide_runs_in_a_session(tmp_path):
    guide = (REPO / "docs" / "profiles.md").read_text()
    toml = guide.split("```toml", 1)[1].split("```", 1)[0]
    prof = tmp_path / "rf_late_extension.toml"
    prof.write_text(toml)
    sets = (f'[[sets]]\nprofile = "{prof}"\nmode = "direct"\nrepetitions = 2\n')
    p = load_protocol(_protocol(tmp_path, sets))
    res = run_session(p, out_dir=tmp_path, seed=2)
    assert res.outcome == "completed"
    s = read_session(res.directory)
    track = s.column("state") == State.TRACK
    fd = s.column("desired_muscle_force_N")[track]
    assert fd.min() == pytest.approx(250, abs=1) and fd.max() == pytest.approx(450, abs=1)


def test_bad_protocol_is_refused_before_anything_runs(tmp_path, capsys):
    bad = _protocol(tmp_path, '[[sets]]\nprofile = "no_such_profile"\nmode = "direct"\n')
    out = tmp_path / "out"
    rc = main(["run", str(bad), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "no_such_profile" in err and str(bad) in err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    bad.write_text(MINI.replace("loop_rate_Hz = 500", "loop_rate_kHz = 0.5"))
    rc = main(["run", str(bad), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "loop_rate_kHz" in err and not out.exists()


def test_sigkill_mid_set_leaves_readable_data(tmp_path):
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "exoapp.cli", "run", "quick_demo",
                             "--out", str(out), "--quiet", "--no-report"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.time() + 60
        samples = None
        while time.time() < deadline:
            found = list(out.glob("*/samples.bin"))
            if found and found[0].stat().st_size > 1_200_000:   # into the first set
                samples = found[0]
                break
            time.sleep(0.2)
        assert samples is not None, "the session never wrote samples"
        os.killpg(proc.pid, signal.SIGKILL)   # the runner and its worker, mid-set
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    s = read_session(samples.parent)
    assert not s.complete and s.manifest["ended_cleanly"] is False
    assert s.manifest["outcome"] == "running"
    assert len(s.data) > 3000
    assert (s.column("state") == State.TRACK).any()   # killed mid-set
    t = s.column("t_s")
    assert np.all(np.diff(t) > 0)           # every row read back is whole and in order
    assert np.isfinite(s.column("force_N")).all()


def test_nominal_twins_differ_from_the_perturbed_subjects_only_in_the_muscle_model():
    import dataclasses

    from exoapp.session.batch import _cohort

    cohort = _cohort(2, 3, 0.15, None, with_nominal=True)
    assert [(s.name, k) for s, k in cohort] == [("P01", 0), ("S01", 0), ("P02", 1), ("S02", 1)]
    for (p, k), (n, k2) in zip(cohort[::2], cohort[1::2]):
        assert k == k2                               # the same noise seeds
        assert not p.perturbations.is_identity and n.perturbations.is_identity
        assert dataclasses.replace(p, name=n.name, perturbations=n.perturbations) == n
    assert [s.name for s, _ in _cohort(2, 3, 0.15, None, with_nominal=False)] == ["P01", "P02"]


def test_with_nominal_needs_a_perturbation(tmp_path, capsys):
    assert main(["run", "quick_demo", "--with-nominal", "--out", str(tmp_path / "o"),
                 "--quiet"]) == 2
    assert "--with-nominal needs --perturb" in capsys.readouterr().err


def test_a_virtual_subject_without_a_body_gets_the_protocols_subject_file(tmp_path):
    """The plant's leg (anthropometrics, passive viscosity) is the one the controller's leg
    model is built from (the console and the SessionProcess child pass no body)."""
    import dataclasses

    from exoapp.model.subject import load_subject, save_subject
    from exoapp.session.protocol import load_protocol
    from exoapp.session.run import build_subject
    from exoapp.sim.subject import VirtualSubject

    own = dataclasses.replace(load_subject().scaled(height_m=1.65), name="short",
                              joint_damping_Nms_rad=0.8)
    save_subject(own, tmp_path / "short.toml")
    p = dataclasses.replace(load_protocol("quick_demo"), subject=str(tmp_path / "short.toml"))
    assert build_subject(p).body == own
    assert build_subject(p, VirtualSubject()).body == own
    body = load_subject()
    assert build_subject(p, VirtualSubject(body=body)).body == body   # an own body is kept


def test_a_seeded_batch_repeats_bit_for_bit(tmp_path):
    """The same protocol, subjects and seed give the same samples in every run, through
    the batch's worker processes, here and in another interpreter (the loop's
    wall-clock-free lockstep time has its own test in tests/control/test_loop.py: this run
    is too short to show that bug)."""
    proto = _protocol(tmp_path, """
[[sets]]
profile = "table4_set3"
mode = "direct"
repetitions = 2
""")
    runs = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        args = ["run", str(proto), "--subjects", "2", "--seed", "5", "--out", str(out),
                "--quiet", "--no-report"]
        if k == 0:
            assert main(args) == 0
        else:       # a fresh interpreter (its own forkserver, hash seed, clock)
            env = dict(os.environ, PYTHONHASHSEED="12345")
            assert subprocess.run([sys.executable, "-m", "exoapp.cli", *args], env=env,
                                  capture_output=True).returncode == 0
        # in subject order: a folder's name starts with the second its session started,
        # and under load S02's can start a second before S01's (the test compared S01
        # with S02)
        runs.append(sorted((read_session(d) for d in out.iterdir() if d.is_dir()),
                           key=lambda s: s.manifest["subject"]["name"]))
    assert [len(r) for r in runs] == [2, 2]
    for a, b in zip(*runs):
        assert a.manifest["outcome"] == b.manifest["outcome"] == "completed"
        assert a.data.shape == b.data.shape and len(a.data) > 1000
        assert np.array_equal(a.data, b.data, equal_nan=True)


def test_batch_workers_take_the_parents_environment_of_the_moment(tmp_path, monkeypatch):
    """The workers fork from a server started once per process: they must still see the
    parent's environment at the time of the batch (the profile search path here), as the
    parent that validated the protocol did."""
    for name, force in (("a", 150.0), ("b", 250.0)):
        d = tmp_path / name
        d.mkdir()
        (d / "mine.toml").write_text(f"""[profile]
name = "mine"
muscle = "rectus_femoris"
rom_deg = [-90, -45]
[force]
formula = "{force}"
""")
    proto = _protocol(tmp_path, """
[[sets]]
profile = "mine"
mode = "direct"
repetitions = 1
""")
    for name, force in (("a", 150.0), ("b", 250.0)):
        monkeypatch.setenv("EXOAPP_PROFILE_PATH", str(tmp_path / name))
        out = tmp_path / f"out_{name}"
        assert main(["run", str(proto), "--out", str(out), "--quiet", "--no-report"]) == 0
        d = read_session(next(p for p in out.iterdir() if p.is_dir()))
        f = d.column("desired_muscle_force_N")[d.column("state") == State.TRACK]
        assert len(f) > 100 and np.allclose(f, force)


def test_a_folder_named_exoapp_where_the_user_stands_is_not_what_the_workers_import(tmp_path):
    """The batch's forkserver is a `python -c` (the current directory first on its path):
    it must import this installation, not ./exoapp."""
    script = Path(sys.executable).with_name("exoapp")
    if not script.exists():
        pytest.skip("no exoapp console script beside this interpreter")
    fake = tmp_path / "exoapp"
    fake.mkdir()
    (fake / "__init__.py").write_text('raise SystemExit("the fake exoapp was imported")\n')
    out = tmp_path / "out"
    proc = subprocess.run([str(script), "run", "quick_demo", "--out", str(out), "--quiet",
                           "--no-report"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "fake" not in proc.stdout + proc.stderr
    assert [read_session(d).manifest["outcome"] for d in out.iterdir()] == ["completed"]


def test_one_failed_session_of_a_batch_keeps_the_others_results():
    # a session that failed outside its loop (a plugin's error, its sys.exit()) is an
    # 'error' row naming it; the other subjects' results and the report are kept. All
    # failed (a backend that cannot open): that one error for the batch.
    from concurrent.futures import Future

    from exoapp.session.batch import _collect

    def fut(result=None, exc=None):
        f = Future()
        f.set_exception(exc) if exc is not None else f.set_result(result)
        return f

    ok = {"subject": "S01", "outcome": "completed", "directory": "d1", "faults": ()}
    rows = _collect([fut(ok), fut(exc=SystemExit(0)), fut(exc=ValueError("bad table"))],
                    ["S01", "S02", "S03"])
    assert rows[0] == ok
    assert [r["outcome"] for r in rows] == ["completed", "error", "error"]
    assert rows[1]["subject"] == "S02" and rows[1]["faults"][0]["reason"] == "SystemExit: 0"
    assert rows[2]["faults"][0]["reason"] == "ValueError: bad table"
    with pytest.raises(ValueError, match="first"):
        _collect([fut(exc=ValueError("first")), fut(exc=KeyError("second"))], ["a", "b"])
    # workers that died (SIGKILL of the forkserver: the pool broke) are their sessions'
    # failures, even all of them, not an internal error of the batch
    from concurrent.futures.process import BrokenProcessPool
    rows = _collect([fut(exc=BrokenProcessPool("gone")), fut(exc=BrokenProcessPool("gone"))],
                    ["S01", "S02"])
    assert [r["outcome"] for r in rows] == ["error", "error"]
    assert "worker pool broke" in rows[1]["faults"][0]["reason"]


def test_an_operator_trigger_the_table_refuses_is_on_record(tmp_path):
    # abort in FAULT is refused (reset first): the operator's press is recorded anyway
    sets = '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\nrepetitions = 3\n'
    p = load_protocol(_protocol(tmp_path, sets))
    plan = []

    def progress(engine):
        st = engine.state
        engine.stop_at_end = st is State.ABORTED   # as the console: FAULT waits for it
        if not plan and st is State.TRACK:
            engine.supervisor.trip("external", "test stop")
            plan.append("tripped")
        elif plan == ["tripped"] and st is State.FAULT:
            engine.request("abort", reason="operator (console)")
            plan.append("abort")
        elif plan == ["tripped", "abort"]:
            engine.request("reset")
            engine.request("abort", reason="operator (console)")
            plan.append("reset")

    res = run_session(p, out_dir=tmp_path, seed=2, progress=progress, max_duration_s=120)
    assert res.outcome == "aborted", res
    ev = read_session(res.directory).events
    refused = [e for e in ev if e.get("kind") == "refused"]
    assert len(refused) == 1 and refused[0]["trigger"] == "abort"
    assert refused[0]["state"] == "fault" and refused[0]["reason"] == "operator (console)"
    moves = [(e.get("trigger"), e.get("dest")) for e in ev if e.get("kind") == "transition"]
    assert moves[-2:] == [("reset", "idle"), ("abort", "aborted")]


def test_a_safety_fault_that_stops_the_stiction_test_is_on_the_sessions_record(
        tmp_path, monkeypatch):
    # calibration_failed by the supervisor (e.g. an overrun on a busy machine): the fault
    # is in the result and the manifest (faults was empty: the console showed "OK")
    from exoapp.control import calibration
    from exoapp.control.safety import Fault

    def faulted(*a, **kw):
        err = calibration.CalibrationError("calibration stopped by a safety fault: ...")
        err.fault = Fault("overrun", "tick started 160.949 ms late > 5.000 ms", 0.012, 12)
        raise err
    monkeypatch.setattr(calibration, "calibrate_stiction", faulted)
    sets = '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\nrepetitions = 1\n'
    res = run_session(load_protocol(_protocol(tmp_path, sets)), out_dir=tmp_path, seed=2)
    assert res.outcome == "calibration_failed"
    assert [f["cause"] for f in res.faults] == ["overrun"]
    assert "160.949 ms late" in res.faults[0]["reason"]
    m = read_session(res.directory).manifest
    assert m["outcome"] == "calibration_failed" and m["faults"][0]["cause"] == "overrun"


def test_a_session_on_a_calibration_file_records_what_it_used(tmp_path):
    # no stiction test: the manifest's calibration names the file, its hash and its
    # content then (a later 'w' in the console rewrites that file in place)
    cal = tmp_path / "cal.toml"
    cal.write_text('device = "sim_rig"\nbackend = "sim"\n[stiction]\nstiction_N = 61.5\n'
                   'date = 2026-12-18T23:48:21Z\n')
    sets = '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\nrepetitions = 1\n'
    f = tmp_path / "mini_cal.toml"
    f.write_text(f'calibration = "{cal}"\n' + MINI + sets)
    res = run_session(load_protocol(f), out_dir=tmp_path / "out", seed=2)
    assert res.outcome == "completed", res
    s = read_session(res.directory)
    c = s.manifest["calibration"]
    assert c["source"] == "file" and c["stiction_N"] == 61.5 and c["file"] == str(cal)
    assert len(c["file_sha256"]) == 16
    assert c["file_content"]["stiction"]["stiction_N"] == 61.5
    assert c["file_content"]["stiction"]["date"].startswith("2026-12-18")  # a TOML date
    moves = [e.get("trigger") for e in s.events if e.get("kind") == "transition"]
    assert "calibrate" not in moves


def test_a_repetition_that_never_finished_is_left_out_of_the_statistics(tmp_path):
    # aborted (or faulted, killed) mid-repetition: that fragment is not a repetition of
    # the set's statistics and t-tests; the report says how many were left out
    from exoapp.session.analysis import extract_sets, set_stats

    sets = '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\nrepetitions = 3\n'
    p = load_protocol(_protocol(tmp_path, sets))

    def progress(engine):
        if engine.state is State.TRACK and engine.ctx.rep == 1 and engine.knee > -1.2:
            engine.request("abort")

    res = run_session(p, out_dir=tmp_path, seed=2, progress=progress, max_duration_s=120)
    assert res.outcome == "aborted", res
    s = read_session(res.directory)
    (d,) = extract_sets(s)
    assert d.unfinished_reps == 1 and np.unique(d.rep).size == 1
    st = set_stats(d)
    assert st["n_reps"] == 1 and st["unfinished_reps_left_out"] == 1
    track = (s.column("state") == State.TRACK) & (s.column("rep_index") == 1)
    assert track.any()                  # the fragment is recorded, only not counted
    from exoapp.session.report import write_report

    write_report(res.directory, tmp_path / "rep", figures=False)
    text = (tmp_path / "rep" / "report.md").read_text()
    assert "Left out: set 1: 1 unfinished repetition(s)" in text


def test_a_failure_nobody_anticipated_is_on_record_as_an_error_not_an_abort(tmp_path):
    """An exception out of the tick hook (a bug, a front end's wrapper) closed the
    manifest as outcome "aborted" with no fault: the report then said "stopped by the
    operator". It is "error", with what was raised."""
    class Boom:
        def __init__(self, inner):
            self.inner, self.k = inner, 0

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def after(self, *a):
            self.k += 1
            if self.k == 2000:
                raise ZeroDivisionError("tick hook bug")
            return self.inner.after(*a)

    seen = {}

    def wrap(hook, engine, supervisor):
        seen["backend"] = engine.backend
        return Boom(hook)
    with pytest.raises(ZeroDivisionError):
        run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1, wrap_hook=wrap)
    d = next(p for p in tmp_path.iterdir() if p.is_dir())
    s = read_session(d)
    assert s.manifest["outcome"] == "error"
    assert any("ZeroDivisionError: tick hook bug" in str(f) for f in s.manifest["faults"])
    assert len(s.column("t_s")) >= 1990                       # the ticks before it kept
    last = seen["backend"].last_command                       # and the valves vented
    assert (last.valve_a_V, last.valve_b_V) == (0.0, 0.0)


def test_a_reset_asked_before_a_fault_does_not_clear_it(tmp_path):
    """Operator triggers were handled before a newly latched fault took the machine to
    FAULT, and a reset reset the supervisor in any state: a reset queued as a fault
    latched (a second press while the console still showed the previous fault) wiped
    the fault out and the session "completed" with no fault on record."""
    class Hook:
        def __init__(self, inner, engine, sup):
            self.inner, self.e, self.sup, self.done = inner, engine, sup, False

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def before(self, t, s, v):
            if not self.done and self.e.state is State.TRACK:
                self.done = True
                self.e.request("reset", reason="a stale press")
                self.sup.trip("external", "fault under test", s.t_s, s.seq, loop_t_s=t)
            return self.inner.before(t, s, v)

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      wrap_hook=lambda h, e, sup: Hook(h, e, sup))
    assert res.outcome == "fault"
    s = read_session(res.directory)
    assert [f["cause"] for f in s.manifest["faults"]] == ["external"]
    refused = [e for e in s.events if e.get("kind") == "refused"]
    assert refused and refused[0]["trigger"] == "reset" and refused[0]["state"] == "fault"


def test_recording_emg_muscles_are_the_channels_recorded(tmp_path):
    """[recording] emg_muscles was checked, then ignored: only the target's EMG was
    recorded."""
    path = tmp_path / "emg.toml"
    path.write_text(MINI.replace('[recording]\n', '[recording]\n'
                                 'emg_muscles = ["vasti", "rectus_femoris"]\n', 1)
                    + '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\n'
                      'repetitions = 1\n')
    p = load_protocol(path)
    assert p.recording.emg_muscles == ("vasti", "rectus_femoris")
    s = read_session(run_session(p, out_dir=tmp_path / "out", seed=1).directory)
    for m in ("rectus_femoris", "vasti"):
        env = s.column(f"emg_env_{m}")
        assert np.isfinite(env).any() and np.nanmax(env) > 0


def test_a_sets_own_range_and_speed_reach_the_virtual_subject(tmp_path):
    """The virtual subject moved over the protocol's range at its speed: a set with its
    own range (here the protocol's is narrower) stalled ('no repetition completed')."""
    text = MINI.replace("range_rad = [-1.5707963267948966, -0.7853981633974483]",
                        "range_rad = [-1.4, -1.0]")
    path = tmp_path / "own.toml"
    path.write_text(text + '[[sets]]\nprofile = "table4_set1"\nmode = "direct"\n'
                           'repetitions = 2\nrange_rad = [-1.5707963267948966, '
                           '-0.7853981633974483]\nknee_velocity_rad_s = 0.6\n')
    p = load_protocol(path)
    assert p.range_rad == (-1.4, -1.0) and p.sets[0].range_rad[0] < -1.5
    res = run_session(p, out_dir=tmp_path / "out", seed=1)
    assert res.outcome == "completed", res.faults
    s = read_session(res.directory)
    track = s.column("state") == State.TRACK
    knee = s.column("true_knee_angle_rad")[track]
    assert knee.min() < -1.45 and knee.max() > -0.9          # the set's range, not -1.4..-1


def test_a_backend_failure_in_the_stiction_test_is_a_fault_not_an_error(tmp_path):
    """A backend I/O failure during the in-session stiction test fell through to the
    catch-all: outcome 'error' ('the program failed'), where the same failure in the
    session's loop is a backend_io fault."""
    from exoapp.errors import BackendIOError
    from tests.session.quick import sim_backend

    p = load_protocol("quick_demo")
    backend = sim_backend(p)
    real, n = backend._read, [0]

    def read():
        n[0] += 1
        if n[0] == 300:
            raise BackendIOError("the DAQ went away")
        return real()
    backend._read = read
    try:
        res = run_session(p, backend=backend, out_dir=tmp_path, max_duration_s=20)
    finally:
        backend.close()
    assert res.outcome == "fault", res
    assert res.faults and res.faults[0]["cause"] == "backend_io"
    m = read_session(res.directory).manifest
    assert m["outcome"] == "fault" and "the DAQ went away" in str(m["faults"])
    assert (backend.last_command.valve_a_V, backend.last_command.valve_b_V) == (0.0, 0.0)


def test_a_supervisor_fault_while_already_in_fault_is_on_record(tmp_path):
    """After a fault of the session's own (a stall, the EMG), the vented leg can swing
    into a supervisor limit: that fault latched in FAULT was on no record, and a reset
    cleared it unseen."""
    class Hook:
        def __init__(self, inner, engine, sup):
            self.inner, self.e, self.sup, self.k = inner, engine, sup, 0

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def before(self, t, s, v):
            if self.k == 0 and self.e.state is State.TRACK:
                self.k = 1      # (a headless session ends on its FAULT: in one tick)
                self.e.ctx.fault_cause = "stall"
                self.e.machine.fire("fault", reason="a stall under test", cause="stall")
                self.sup.trip("velocity_limit", "a swing under test", s.t_s, s.seq,
                              loop_t_s=t)
            return self.inner.before(t, s, v)

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      wrap_hook=lambda h, e, sup: Hook(h, e, sup))
    causes = [f["cause"] for f in read_session(res.directory).manifest["faults"]]
    assert causes == ["stall", "velocity_limit"], causes


def test_a_batchs_session_folders_share_its_start_time_so_they_sort_by_subject(tmp_path):
    """One worker runs the sessions one after the other (seconds apart): each folder's name
    began with its own session's start, so under load S02's could sort before S01's."""
    proto = _protocol(tmp_path, """
[[sets]]
profile = "table4_set3"
mode = "direct"
repetitions = 2
""")
    out = tmp_path / "out"
    assert main(["run", str(proto), "--subjects", "3", "--workers", "1", "--out", str(out),
                 "--quiet", "--no-report"]) == 0
    names = sorted(d.name for d in out.iterdir() if d.is_dir())
    assert len(names) == 3 and len({n.split("_", 1)[0] for n in names}) == 1
    assert [read_session(out / n).manifest["subject"]["name"] for n in names] == \
        ["S01", "S02", "S03"]


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_stopped_session_records_the_vent_as_its_last_row(tmp_path, sig):
    # the samples ended with the last live tick (valves at, say, 5.3/4.7 V): only the
    # events said "valves vented"
    from exoapp.control.safety import cause_code
    from exoapp.session.codes import State

    class Signal:
        def __init__(self, inner):
            self.inner, self.k = inner, 0

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def after(self, *a):
            self.inner.after(*a)
            self.k += 1
            if self.k == 6000:             # tracking by then
                signal.raise_signal(sig)
    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path, seed=1,
                      wrap_hook=lambda hook, engine, sup: Signal(hook))
    assert res.outcome == "interrupted"
    s = read_session(res.directory)
    t, st = s.column("t_s"), s.column("state")
    a, b, flags = s.column("valve_a_V"), s.column("valve_b_V"), s.column("safety_flags")
    assert (a[-2], b[-2]) != (0.0, 0.0) and flags[-2] == 0          # the last live tick
    assert (a[-1], b[-1]) == (0.0, 0.0) and st[-1] == int(State.FAULT)
    assert flags[-1] == cause_code("signal")
    period = 1.0 / load_protocol("quick_demo").loop_rate_Hz
    assert t[-1] == pytest.approx(t[-2] + period)                # one period after it
    assert np.all(np.diff(t) > 0)
