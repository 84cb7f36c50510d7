"""Diagnostic: where the target-muscle force error of a Table 4 set comes from (simulator).

Run:  python benchmarks/error_budget.py [--sets 1,3,6,8] [--reps 4] [--seed 0] [--bins N] [--json]

Runs the chosen sets of ``protocols/thesis_table4.toml`` for one virtual subject whose true
model is the controller's, reads the plant's ground truth every tick, and splits the error
of the subject's true knee muscle torque against the torque the desired target force needs
(at the true posture) into what caused it. Per tick of the analysed samples (TRACK,
extending, inside the set's range of motion, as the report counts them):

    tau_true  = knee row of A(q) f_total          (the subject's true muscle torque)
    tau_req   = knee torque whose static optimum gives the desired target force at q
    error     = tau_true - tau_req
              = actuator   -(tau_act - tau_act_desired)   the cylinder missed its torque
              + inertia    -(M qdd + velocity terms)       the leg accelerated
              + plan       -tau_act_desired - p(q) - tau_req
                                                           the planned force was computed at
                                                           the estimated, not the true, posture
                                                           (and the entry blend, force limit)
              + residual   tau_true + tau_act + p(q, qd, qdd)   torques outside the model
                                                           (ROM stops; the integrator's
                                                           last substep)

``tau_act_desired = -B(q) F_desired`` is the torque the desired cylinder force gives at the
true posture, ``p`` the leg's non-muscle, non-actuator torque (gravity, the joints'
passive viscosity, Eq. 13). The split holds the
motion fixed: a cylinder error also moves the leg, so "left with a perfect cylinder" is a
bookkeeping figure, not a run. The what-if options below *run* the counterfactuals, by
changing this process's simulator (a diagnostic; nothing of it ships):

``--ideal-actuator``  the leg feels exactly the controller's desired cylinder force, one
                      tick late (no valves, chambers, seal friction or rod mass);
``--device NAME``     the protocol on another device (``sim_rig``: the thesis' kind of
                      sensor, a 120 Hz tracker on the knee; the copy is validated);
``--rod-encoder``     the position sensor reads the rod at 1 kHz, 0.02 mm noise, no
                      latency (``sim_rig_pfc``, which thesis_table4 uses, already does);
``--inertia-oracle K`` the force also carries K times the leg's true inertia torque at
                      that instant: what a perfect acceleration measurement could
                      compensate (K = 1 is unstable). With ``--ideal-actuator`` the leg
                      feels it at once; without, it is planned (``M qdd`` in the plan's
                      passive torque) and the real cylinder must deliver it.
 Each part is turned
into target force exactly through the static optimum at the tick's posture (the force
the optimum gives for tau_req + part, minus the desired; 25-35 N per N m once the vasti
saturate) and reported as its RMS alone in % of the mean desired force, next to the true
RMS error, its median, the parts together ("check": equals the RMS up to the ground
truth's own bookkeeping) and the errors left if the actuator, and then also the plan, were
perfect. The parts are correlated, so they do not add in quadrature. The README's "Known
limits" quotes a run.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import warnings

import numpy as np


def _rod_encoder(p, tmpdir: str):
    """The protocol on a copy of its device whose position sensor is a rod encoder."""
    import re
    from pathlib import Path

    from exoapp.model.device import _resolve

    text = Path(_resolve(p.device)).read_text(encoding="utf-8")
    sect = text.index("[sensors.position]")
    end = text.find("\n[", sect + 1)
    end = len(text) if end < 0 else end
    body = text[sect:end]
    for key, value in (("noise_m", "2e-5"), ("rate_Hz", "1000.0"), ("latency_s", "0.0")):
        body = re.sub(rf"(?m)^{key}\s*=.*$", f"{key} = {value}", body)
    path = Path(tmpdir) / "rod_encoder_device.toml"
    path.write_text(text[:sect] + body + text[end:], encoding="utf-8")
    opts = dict(p.backend_options)
    opts["plant"] = {**dict(opts.get("plant", {}) or {}), "position_measures": "rod"}
    return dataclasses.replace(p, device=str(path), backend_options=opts)


def _ideal_actuator(engine, oracle: float) -> None:
    """Replace the plant's cylinder by the controller's desired force (module doc)."""
    from exoapp.session.codes import State

    plant = engine.plant
    plant._sync()
    plant._kernel = None                 # the component path, whose parts can be swapped
    mech = plant.mech
    mech.friction, mech.karnopp, mech.m_rod = None, False, 0.0
    plant.chambers.advance = lambda *a: None
    advance = mech.advance

    def force(h, _piston):
        F = engine.F_des if math.isfinite(engine.F_des) else 0.0
        if oracle and engine.state is State.TRACK:
            F += oracle * mech.mkk * mech.qdd[1] / mech._b
        advance(h, F)
    mech.advance = force


def _planned_inertia(engine, oracle: float) -> None:
    """The real cylinder, asked to carry ``oracle`` x the leg's true inertia torque too:
    the plan's passive torque gains ``K M qdd`` with the plant's true acceleration of the
    moment (module doc)."""
    leg, plant = engine.planner.leg, engine.plant
    mkk = plant.mech.mkk
    passive = leg.passive_tuple

    knee = leg.knee_passive

    def with_inertia(q, qd, pelvis_acc=(0.0, 0.0)):
        p = passive(q, qd, pelvis_acc)
        return (p[0], p[1] + oracle * mkk * plant.state().qdd_rad_s2[1], p[2])

    def knee_with_inertia(q, wk):       # the planner's per-tick form of the knee term
        return knee(q, wk) + oracle * mkk * plant.state().qdd_rad_s2[1]
    leg.passive_tuple = with_inertia
    leg.knee_passive = knee_with_inertia


def _run_set(p, k: int, reps: int, seed: int, ideal: bool = False, oracle: float = 0.0,
             bins: int = 0):
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, load_model
    from exoapp.model.subject import load_subject
    from exoapp.optimize.inverse import InverseSolver
    from exoapp.session.batch import make_subjects
    from exoapp.session.codes import Direction, State
    from exoapp.session.run import run_session

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model(p.model)
    inv = InverseSolver(model, LegModel(load_subject(p.subject)),
                        constrained_joints=p.constrained_joints)
    j, knee = model.index(p.target_muscle), 1
    sp = dataclasses.replace(p.sets[k], index=0, repetitions=reps)
    lo, hi = sp.range_rad
    rows = []

    def wrap(hook, engine, supervisor):
        plant = engine.plant
        if ideal:
            _ideal_actuator(engine, oracle)
            # the chambers no longer make the force: their pressures say nothing of it
            supervisor.limits = dataclasses.replace(supervisor.limits, force_mismatch_s=0.0)
            supervisor.reset()
        elif oracle:
            _planned_inertia(engine, oracle)

        class Logged:
            def __getattr__(self, name):
                return getattr(hook, name)

            def after(self, t, s, cmd, out, timing, fault):
                r = hook.after(t, s, cmd, out, timing, fault)
                if (engine.state is State.TRACK and engine.direction == Direction.EXTENDING
                        and lo - 1e-9 <= engine.knee <= hi + 1e-9):
                    st = plant.state()
                    rows.append((engine.f_des, plant.muscle_forces_total_N, st.q_rad,
                                 st.qd_rad_s, st.qdd_rad_s2, st.actuator_torque_Nm,
                                 -st.moment_arm_m * engine.F_des))
                return r
        return Logged()

    res = run_session(dataclasses.replace(p, sets=(sp,)), subject=make_subjects(1, seed)[0],
                      seed=seed, record=False, wrap_hook=wrap)
    out = {"outcome": res.outcome, "n": len(rows),
           "faults": [f.get("cause") for f in res.faults if isinstance(f, dict)]}
    if not rows:
        return out
    parts = {k: [] for k in ("error_N", "total", "actuator", "inertia", "plan", "residual",
                             "no_actuator", "no_actuator_plan")}
    des = []
    for f_des, f_tot, q, qd, qdd, tau_act, tau_act_des in rows:
        f_tot = np.asarray(f_tot)
        arms = model.moment_arms(q)
        tau_true = float(arms[knee] @ f_tot)
        tau_req = -inv.tick_forces(j, f_des, q, 0.0)[0]
        p0 = float(inv.passive(q, qd)[knee])
        pa = float(inv.passive(q, qd, qdd)[knee])
        e = {"actuator": -(tau_act - tau_act_des), "inertia": -(pa - p0),
             "plan": -tau_act_des - p0 - tau_req}
        e["residual"] = tau_true - tau_req - sum(e.values())
        e["total"] = tau_true - tau_req
        e["no_actuator"] = e["total"] - e["actuator"]
        e["no_actuator_plan"] = e["no_actuator"] - e["plan"]
        f_req = inv.forces_for_torque(q, tau_req)[j]
        for key, v in e.items():          # exact: the optimum is piecewise linear in tau
            parts[key].append(inv.forces_for_torque(q, tau_req + v)[j] - f_req)
        parts["error_N"].append(f_tot[j] - f_des)
        des.append(f_des)
    md = float(np.mean(des))
    P = {k: np.asarray(v) for k, v in parts.items()}

    def pct(x):
        return 100.0 * float(np.sqrt(np.mean(x ** 2))) / md

    if bins:
        out["by_position"] = _by_position(P, np.array([r[2][1] for r in rows]), lo, hi,
                                          bins, md)
    out.update({
        "desired_mean_N": md,
        "rms_error_pct": pct(P["error_N"]),
        "median_abs_error_pct": 100.0 * float(np.median(np.abs(P["error_N"]))) / md,
        "model_pct": pct(P["total"]),
        **{f"{k}_pct": pct(P[k]) for k in ("actuator", "inertia", "plan", "residual")},
        "perfect_actuator_pct": pct(P["no_actuator"]),
        "perfect_actuator_and_plan_pct": pct(P["no_actuator_plan"]),
    })
    return out


def _by_position(P: dict, knee: np.ndarray, lo: float, hi: float, bins: int,
                 md: float) -> list[dict]:
    """The error and its parts over ``bins`` equal parts of the range of motion (by the
    true knee angle, the start of the extension stroke first): per part its RMS and mean
    in % of the set's mean desired force, and its share of the set's squared error."""
    edges = np.linspace(lo, hi, bins + 1)
    idx = np.clip(np.searchsorted(edges, knee, side="right") - 1, 0, bins - 1)
    total = float(np.sum(P["error_N"] ** 2))
    out = []
    for b in range(bins):
        sel = idx == b
        row = {"knee_from_rad": float(edges[b]), "knee_to_rad": float(edges[b + 1]),
               "n": int(sel.sum())}
        for key in ("error_N", "actuator", "inertia", "plan", "residual"):
            x = P[key][sel]
            name = "error" if key == "error_N" else key
            row[f"{name}_rms_pct"] = 100.0 * float(np.sqrt(np.mean(x ** 2))) / md \
                if x.size else math.nan
            row[f"{name}_mean_pct"] = 100.0 * float(np.mean(x)) / md if x.size else math.nan
        row["share_of_squared_error"] = float(np.sum(P["error_N"][sel] ** 2)) / total \
            if total > 0 else math.nan
        out.append(row)
    return out


def _print_by_position(n: int, rows: list[dict]) -> None:
    print(f"set {n} over the range of motion (start of the extension first): "
          "RMS (mean) in % of the mean desired force; share of the set's squared error")
    print("knee (deg)        samples      error   actuator    inertia       plan   share")
    for r in rows:
        span = f"{math.degrees(r['knee_from_rad']):6.1f} ..{math.degrees(r['knee_to_rad']):6.1f}"
        parts = "  ".join(f"{r[k + '_rms_pct']:4.1f}({r[k + '_mean_pct']:+4.1f})"
                          for k in ("error", "actuator", "inertia", "plan"))
        print(f"{span}  {r['n']:8d}  {parts}  {100 * r['share_of_squared_error']:5.1f} %")


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Columns: RMS and median of the true error; check = all parts together "
               "(equals the RMS); actuator, inertia, plan, residual = each part alone; "
               "perf. act.(+plan) = what is left without the actuator's (and the plan's) "
               "part, holding the motion fixed. See the module docstring.")
    ap.add_argument("--sets", default="1,3,6,8",
                    help="1-based Table 4 set numbers, comma-separated (default 1,3,6,8)")
    ap.add_argument("--reps", type=int, default=4, help="repetitions per set (default 4)")
    ap.add_argument("--seed", type=int, default=0, help="virtual subject and noise seed")
    ap.add_argument("--protocol", default="thesis_table4", help="protocol name or file")
    ap.add_argument("--device", default=None,
                    help="run on this device instead of the protocol's (e.g. sim_rig: the tracker)")
    ap.add_argument("--ideal-actuator", action="store_true",
                    help="the leg feels exactly the planned cylinder force, one tick late")
    ap.add_argument("--rod-encoder", action="store_true",
                    help="the position sensor reads the rod at 1 kHz, 0.02 mm")
    ap.add_argument("--inertia-oracle", type=float, default=0.0, metavar="K",
                    help="also compensate K (0 <= K < 1) x the leg's true inertia torque "
                         "(with --ideal-actuator: felt at once; else planned for the cylinder)")
    ap.add_argument("--bins", type=int, default=0, metavar="N",
                    help="also split each set's error over N equal parts of the range of "
                         "motion (where in the stroke it arises)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    import shutil
    import tempfile

    from exoapp.errors import ExoError
    from exoapp.session.protocol import load_protocol

    if not (math.isfinite(a.inertia_oracle) and 0.0 <= a.inertia_oracle < 1.0):
        return _fail(f"--inertia-oracle {a.inertia_oracle!r}: must be in [0, 1) (1 is unstable)")
    if a.reps < 1:
        return _fail(f"--reps {a.reps}: must be >= 1")
    if not 0 <= a.bins <= 100:
        return _fail(f"--bins {a.bins}: must be in 0..100")
    try:
        sets = [int(x) for x in a.sets.split(",")]
    except ValueError:
        return _fail(f"--sets {a.sets!r}: comma-separated set numbers")
    if len(set(sets)) != len(sets):
        return _fail(f"--sets {a.sets!r}: a set is named twice")
    tmp = tempfile.mkdtemp(prefix="error_budget_")
    try:
        return _main(a, sets, tmp, load_protocol, ExoError)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _main(a, sets, tmp, load_protocol, ExoError) -> int:
    try:
        p = load_protocol(a.protocol)
        if a.device:            # a copy of the protocol on that device, validated as one
            import re
            from pathlib import Path

            from exoapp.model.device import load_device
            load_device(a.device)                   # its own errors name the user's file
            text = re.sub(r'(?m)^device\s*=.*$', f"device = {json.dumps(a.device)}",
                          Path(p.source).read_text(encoding="utf-8"), count=1)
            copy = Path(tmp) / Path(p.source).name
            copy.write_text(text, encoding="utf-8")
            try:
                p = load_protocol(copy)
            except ExoError as e:           # name the user's protocol, not the copy
                msg = str(e).replace(str(copy), f"{p.source} with device {a.device!r}")
                return _fail(msg)
    except ExoError as e:
        return _fail(str(e))
    rod_already = False
    if a.rod_encoder:
        from exoapp.model.device import load_device
        rod_already = load_device(p.device).sensors.position.measures == "rod"
        p = _rod_encoder(p, tmp)
    bad = [n for n in sets if not 1 <= n <= len(p.sets)]
    if bad:
        return _fail(f"--sets {a.sets!r}: {bad} not in 1..{len(p.sets)}")
    results = {n: _run_set(p, n - 1, a.reps, a.seed, a.ideal_actuator, a.inertia_oracle,
                           a.bins)
               for n in sets}
    if a.json:
        print(json.dumps(results, indent=2))
        return 0
    cols = ("rms_error_pct", "median_abs_error_pct", "model_pct", "actuator_pct",
            "inertia_pct", "plan_pct", "residual_pct", "perfect_actuator_pct",
            "perfect_actuator_and_plan_pct")
    heads = ("RMS", "median", "check", "actuator", "inertia", "plan", "residual",
             "perf. act.", "perf. act.+plan")
    what_if = [w for w, on in ((f"device {a.device}", a.device),
                               ("ideal actuator", a.ideal_actuator),
                               ("rod encoder" + (" (the device has one already)"
                                                 if rod_already else ""), a.rod_encoder),
                               (f"inertia oracle x{a.inertia_oracle:g}", a.inertia_oracle))
               if on]
    print(f"{a.protocol}, {a.reps} repetition{'s' if a.reps != 1 else ''}, seed {a.seed}"
          f"{' (what if: ' + ', '.join(what_if) + ')' if what_if else ''}: target-force "
          "error in % of the mean desired force (check: the parts together; each part alone)")
    print("set  " + "  ".join(f"{h:>9s}" for h in heads))
    for n, r in results.items():
        vals = "  ".join(f"{r.get(c, math.nan):9.1f}" for c in cols)
        why = f" {', '.join(r['faults'])}" if r.get("faults") else ""
        partial = "" if r["outcome"] == "completed" else \
            ": PARTIAL, the numbers cover only the samples before it ended"
        print(f"{n:<4d} {vals}   ({r['outcome']}{why}, {r['n']} samples{partial})")
    for n, r in results.items():
        if r.get("by_position"):
            _print_by_position(n, r["by_position"])
    return 0 if all(r["outcome"] == "completed" for r in results.values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
