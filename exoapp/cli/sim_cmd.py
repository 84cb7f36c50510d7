"""``exoapp sim step-response|sweep|subject``: run the simulated plant on its own.

* ``step-response --voltage 10 [8 6 ...]``: thesis Fig. 4, a valve step into a fixed volume
  (rod clamped): time to 63% of supply per voltage, next to the valve model's prediction.
* ``sweep --freq 1 [2 ...]``: thesis Fig. 5, open-loop sinusoidal valve command at a fixed
  rod position: realized force range, first-harmonic amplitude and lag.
* ``subject [--force N ...|--torque NM ...|--profile NAME]``: a virtual subject doing
  repetitions against a constant resistive cylinder force / knee torque held by a simple PI
  force loop, or against a muscle profile's force through the inverse solver.

``--plot FILE.png`` draws the figure (matplotlib, Agg backend); ``--json`` prints one JSON
object instead of the table.
"""

from __future__ import annotations

import math

from exoapp.cli._common import (PLOT_SUFFIXES, add_device_arg, bounded_float,
                                check_output_file, finite_float, load_device_arg,
                                nonneg_int, positive_int, print_json)
from exoapp.errors import InputError


def _effort_amplitude(text: str) -> float:
    """argparse type: an effort amplitude about the 5 V centre, in (0, 5] V."""
    import argparse

    v = finite_float(text)
    if not 0.0 < v <= 5.0:
        raise argparse.ArgumentTypeError(f"'{text}' must be in (0, 5] V (the valves span "
                                         f"0-10 V about the 5 V centre)")
    return v


#: plausible bounds of sim subject's constant resistance: a cylinder force (the device's
#: own max_force_N is checked too) and a knee torque (a strong knee extends with ~300 N m)
_MAX_RESIST_N = 10_000.0
_MAX_RESIST_NM = 500.0

#: plausible bounds of the Fig. 4/5 experiments (the simulator steps at 1 ms and keeps every
#: sample, so 1e9 s is a typo that would ask for gigabytes): a step response of at most a
#: minute, sweeps from 0.01 Hz to 100 Hz (at least 10 samples a cycle at the 1 ms step), at
#: most 1000 cycles and 3600 s of simulated time in all
_MAX_STEP_S = 60.0
_MIN_SWEEP_HZ, _MAX_SWEEP_HZ = 0.01, 100.0
_MAX_CYCLES = 1000
_MAX_SWEEP_S = 3600.0


def _sweep_freq(text: str) -> float:
    """argparse type: a sweep frequency, > 0 and within the plausible range."""
    import argparse

    v = finite_float(text)
    if v <= 0.0:
        raise argparse.ArgumentTypeError(f"'{text}' must be > 0")
    return bounded_float(_MIN_SWEEP_HZ, _MAX_SWEEP_HZ, "Hz",
                         "at least 10 samples a cycle at the 1 ms step")(text)


def _cycles(text: str) -> int:
    """argparse type: a cycle count in 1..1000."""
    import argparse

    v = positive_int(text)
    if v > _MAX_CYCLES:
        raise argparse.ArgumentTypeError(f"'{text}' must be in 1..{_MAX_CYCLES}")
    return v


def register(sub) -> None:
    p = sub.add_parser("sim", help="run the simulated plant (step response, sweep, subject)")
    s = p.add_subparsers(dest="sim_command", metavar="ACTION", required=True)

    st = s.add_parser("step-response", help="valve step into a fixed volume (thesis Fig. 4)")
    st.add_argument("--voltage", type=finite_float, nargs="+", default=[10.0],
                    metavar="V", help="valve command(s) after the step (V, default 10)")
    st.add_argument("--chamber", choices=("a", "b"), default="a")
    st.add_argument("--rod-position", type=finite_float, default=None, metavar="M",
                    help="clamped rod extension (m, default mid-stroke)")
    st.add_argument("--duration", type=bounded_float(0.001, _MAX_STEP_S, "s"), default=1.0,
                    metavar="S", help=f"simulated time after the step (s, default 1, at "
                                      f"most {_MAX_STEP_S:g})")
    _common(st)
    st.set_defaults(func=_step)

    sw = s.add_parser("sweep", help="open-loop sinusoidal valve command (thesis Fig. 5)")
    sw.add_argument("--freq", type=_sweep_freq, nargs="+", default=[1.0], metavar="HZ",
                    help=f"frequency(ies) of the command (Hz, default 1; "
                         f"{_MIN_SWEEP_HZ:g}..{_MAX_SWEEP_HZ:g})")
    sw.add_argument("--amplitude", type=_effort_amplitude, default=5.0, metavar="V",
                    help="effort amplitude around the 5 V centre (V, default 5)")
    sw.add_argument("--cycles", type=_cycles, default=4,
                    help=f"cycles analysed after the first (default 4, at most {_MAX_CYCLES})")
    sw.add_argument("--rod-position", type=finite_float, default=None, metavar="M")
    _common(sw)
    sw.set_defaults(func=_sweep)

    su = s.add_parser("subject", help="a virtual subject exercising against a resistance")
    g = su.add_mutually_exclusive_group()
    g.add_argument("--force", type=bounded_float(-_MAX_RESIST_N, _MAX_RESIST_N, "N"),
                   nargs="+", metavar="N",
                   help="constant pulling cylinder force(s) resisting extension (N; at most "
                        "the device's force limit)")
    g.add_argument("--torque", type=bounded_float(-_MAX_RESIST_NM, _MAX_RESIST_NM, "N m",
                                                  "a knee's strongest is about 300 N m"),
                   nargs="+", metavar="NM",
                   help="constant flexing knee torque(s) resisting extension (N m)")
    g.add_argument("--profile", metavar="NAME|FILE",
                   help="muscle profile (exoapp.profile) for the target muscle's force")
    su.add_argument("--muscle", default="rectus_femoris", help="target/electrode muscle")
    su.add_argument("--reps", type=positive_int, default=10, help="repetitions (default 10)")
    su.add_argument("--subjects", type=nonneg_int, default=0, metavar="N",
                    help="generate N virtual subjects (default: the nominal one)")
    _common(su)
    su.set_defaults(func=_subject)


def _common(p) -> None:
    add_device_arg(p)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--plot", metavar="FILE.png", default=None,
                   help="draw the figure (refused if FILE exists, unless --overwrite)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace --plot if it exists already (sim subject's --force is a "
                        "force)")
    p.add_argument("--json", action="store_true")


def _check_plot(args) -> None:
    check_output_file(args.plot, "--plot", overwrite=args.overwrite, flag="--overwrite",
                      suffixes=PLOT_SUFFIXES)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str) -> None:
    try:
        fig.savefig(path, dpi=110)
    except OSError as e:
        raise InputError(f"cannot write plot {path}: {e.strerror or e}") from e


def _check_rod_position(args, dev) -> None:
    """--rod-position within the device's cylinder stroke (the simulator would name its
    own key, sim.clamp_rod_m, for what the user gave as this option)."""
    x, stroke = args.rod_position, dev.cylinder.stroke_m
    if x is not None and not 0.0 <= x <= stroke:
        raise InputError(f"--rod-position {x:g}: must be within the cylinder stroke "
                         f"[0, {stroke:g}] m of device '{dev.name}' (metres, not mm?)")


# ---------------------------------------------------------------------------- step-response
def _step(args) -> int:
    from exoapp.sim.experiments import step_response

    from exoapp.errors import InputError

    _check_plot(args)
    for v in args.voltage:
        if not 5.0 < v <= 10.0:
            raise InputError(f"--voltage {v:g}: a step that charges the chamber is above "
                             "the 5 V closed centre and at most 10 V (MPYE range 0-10 V)")
    dev = load_device_arg(args)
    _check_rod_position(args, dev)
    res = [step_response(dev, v, args.chamber, args.rod_position, args.duration,
                         seed=args.seed) for v in args.voltage]
    if args.json:
        print_json({"device": dev.name, "chamber": args.chamber,
                    "volume_m3": res[0].volume_m3,
                    "steps": [{"voltage_V": r.voltage_V, "t63_s": _j(r.t63_s),
                               "t63_measured_s": _j(r.t63_measured_s),
                               "t63_model_s": _j(r.t63_model_s), "final_Pa": r.final_Pa}
                              for r in res]})
    else:
        print(f"valve step into chamber {args.chamber.upper()} of {dev.name} "
              f"(fixed volume {res[0].volume_m3 * 1e6:.1f} cm^3, supply "
              f"{dev.supply.pressure_Pa / 1e5:.2f} bar abs)")
        print(f"  {'V':>5s} {'t63 s':>8s} {'measured':>9s} {'model':>8s} {'final bar':>10s}")
        for r in res:
            print(f"  {r.voltage_V:5.2f} {_f(r.t63_s):>8s} {_f(r.t63_measured_s):>9s} "
                  f"{_f(r.t63_model_s):>8s} {r.final_Pa / 1e5:10.3f}")
    if args.plot:
        plt = _pyplot()
        fig, ax = plt.subplots(figsize=(7, 4))
        for r in res:
            ax.plot(r.t_s, r.measured_Pa / 1e5, label=f"{r.voltage_V:g} V")
        ax.axhline(dev.supply.pressure_Pa / 1e5, color="k", lw=0.6, ls="--", label="supply")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(f"chamber {args.chamber.upper()} pressure (bar abs)")
        ax.set_title(f"Valve step into a fixed volume ({dev.name})")
        ax.legend()
        _save(fig, args.plot)
    return 0


# ---------------------------------------------------------------------------- sweep
def _sweep(args) -> int:
    from exoapp.sim.experiments import sweep

    _check_plot(args)
    for f in args.freq:
        if (args.cycles + 1) / f > _MAX_SWEEP_S:
            raise InputError(f"--cycles {args.cycles} at --freq {f:g} Hz: {args.cycles + 1} "
                             f"cycles (the first is discarded) take {(args.cycles + 1) / f:g} s "
                             f"of simulated time, more than {_MAX_SWEEP_S:g} s; use fewer "
                             f"cycles or a higher frequency")
    dev = load_device_arg(args)
    _check_rod_position(args, dev)
    res = [sweep(dev, f, args.amplitude, args.cycles, args.rod_position, seed=args.seed)
           for f in args.freq]
    if args.json:
        print_json({"device": dev.name, "sweeps": [
            {"freq_Hz": r.freq_Hz, "amplitude_V": r.amplitude_V, "force_min_N": r.force_min_N,
             "force_max_N": r.force_max_N, "force_amplitude_N": r.force_amplitude_N,
             "phase_lag_deg": r.phase_lag_deg} for r in res]})
    else:
        print(f"open-loop sinusoid {args.amplitude:g} V around 5 V, rod clamped ({dev.name})")
        print(f"  {'Hz':>5s} {'F min N':>9s} {'F max N':>9s} {'1st harm N':>11s} {'lag deg':>8s}")
        for r in res:
            print(f"  {r.freq_Hz:5.2f} {r.force_min_N:9.1f} {r.force_max_N:9.1f} "
                  f"{r.force_amplitude_N:11.1f} {r.phase_lag_deg:8.1f}")
    if args.plot:
        plt = _pyplot()
        fig, axes = plt.subplots(len(res), 1, figsize=(7, 2.4 * len(res)), squeeze=False)
        for ax, r in zip(axes[:, 0], res):
            ax.plot(r.t_s, r.force_N, label="force (load cell)")
            ax2 = ax.twinx()
            ax2.plot(r.t_s, r.effort_V, color="tab:orange", lw=0.8, label="effort")
            ax.set_ylabel("force (N)")
            ax2.set_ylabel("effort (V)")
            ax.set_title(f"{r.freq_Hz:g} Hz")
        axes[-1, 0].set_xlabel("time (s)")
        fig.tight_layout()
        _save(fig, args.plot)
    return 0


# ---------------------------------------------------------------------------- subject
def _profile_reference(name: str, muscle: str, device):
    """A force-reference callback: the profile's desired force -> inverse solver (knee
    only, quasi-static, nominal model and subject) -> cylinder force."""
    try:
        from exoapp.profile.api import ProfileState
        from exoapp.profile.registry import load_profile
    except ImportError as e:  # pragma: no cover - the profile package ships with exoapp
        raise InputError(f"--profile needs the exoapp.profile package ({e}); use --force "
                         "or --torque") from e
    import warnings

    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, load_model
    from exoapp.model.subject import load_subject
    from exoapp.optimize.inverse import InverseSolver
    from exoapp.sim.config import SEATED_POSTURE_RAD

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        model = load_model()
    prof = load_profile(name, muscle_names=model.names)
    if muscle not in prof.muscles:
        raise InputError(f"profile '{prof.name}' targets {', '.join(prof.muscles)}, not "
                         f"{muscle} (use --muscle)")
    leg = LegModel(load_subject())
    inv = InverseSolver(model, leg)
    j = model.index(muscle)
    hip, _, ankle = SEATED_POSTURE_RAD
    link = device.linkage
    lo, hi = prof.rom_rad
    state = {"q": None, "t": 0.0, "v": 0.0}

    def reference(t: float, sample) -> float:
        q = sample.knee_angle_rad
        if not math.isfinite(q) and math.isfinite(sample.rod_position_m):   # a rod sensor
            q = link.knee_angle(sample.rod_position_m, clamp=True)
        if not math.isfinite(q):
            return 0.0
        if state["q"] is not None and t > state["t"]:
            v = (q - state["q"]) / (t - state["t"])
            state["v"] += 0.05 * (v - state["v"])
        state["q"], state["t"] = q, t
        qc = min(max(q, lo), hi)
        f_d = prof.desired(ProfileState(qc, state["v"])).as_dict()[muscle]
        g = float(leg.gravity([hip, q, ankle])[1])
        tau, _ = inv.actuator_torque(j, f_d, [hip, q, ankle], g)
        return link.force_from_torque(q, tau)
    return prof.name, reference


def _check_muscle(muscle: str) -> None:
    """--muscle among the simulated leg's muscles (the simulator would name its own key,
    sim.emg_muscles, for what the user gave as this option)."""
    import warnings

    from exoapp.model.muscles import ModelWarning, load_model

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ModelWarning)
        names = load_model().names
    if muscle not in names:
        raise InputError(f"--muscle {muscle}: unknown muscle (known: {', '.join(names)})")


def _subject(args) -> int:
    from exoapp.sim.experiments import subject_run
    from exoapp.sim.subject import VirtualSubject, generate_subjects

    _check_plot(args)
    _check_muscle(args.muscle)
    dev = load_device_arg(args)
    lim = dev.limits.max_force_N
    for f in args.force or ():
        if abs(f) > lim:
            raise InputError(f"--force {f:g}: beyond device '{dev.name}' force limit "
                             f"{lim:g} N (|force| <= limits.max_force_N)")
    subjects = generate_subjects(args.subjects, args.seed) if args.subjects > 0 else \
        [VirtualSubject(seed=args.seed)]
    runs = []
    if args.profile:
        pname, ref = _profile_reference(args.profile, args.muscle, dev)
        cases = [("profile", pname, {"force_reference": ref})]
    elif args.torque:
        cases = [("torque_Nm", v, {"resist_torque_Nm": v}) for v in args.torque]
    else:
        cases = [("force_N", v, {"resist_force_N": v}) for v in (args.force or [200.0])]
    for vs in subjects:
        for kind, value, kw in cases:
            r = subject_run(dev, vs, muscle=args.muscle, repetitions=args.reps,
                            seed=args.seed, **kw)
            runs.append((kind, value, r))
    if args.json:
        print_json({"device": dev.name, "muscle": args.muscle, "runs": [
            {"subject": r.subject, kind: value, "repetitions": r.repetitions_done,
             "knee_min_rad": r.knee_min_rad, "knee_max_rad": r.knee_max_rad,
             "mean_envelope_mvc": r.mean_envelope_mvc,
             "mean_target_force_N": r.mean_target_force_N, "sim_time_s": r.sim_time_s,
             "real_time_factor": r.sim_time_s / r.wall_time_s} for kind, value, r in runs]})
    else:
        print(f"virtual subject(s) on {dev.name}; target muscle {args.muscle}; "
              f"EMG envelope normalized to MVC")
        print(f"  {'subject':8s} {'resistance':>16s} {'reps':>5s} {'knee range rad':>17s} "
              f"{'EMG/MVC':>8s} {'force N':>8s} {'x real time':>11s}")
        for kind, value, r in runs:
            res = f"{value:g} {'N' if kind == 'force_N' else 'N m'}" if kind != "profile" \
                else str(value)
            print(f"  {r.subject:8s} {res:>16s} {r.repetitions_done:5d} "
                  f"[{r.knee_min_rad:+.3f}, {r.knee_max_rad:+.3f}] {r.mean_envelope_mvc:8.3f} "
                  f"{r.mean_target_force_N:8.1f} {r.sim_time_s / r.wall_time_s:11.1f}")
    if args.plot:
        plt = _pyplot()
        fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
        for kind, value, r in runs:
            lab = f"{r.subject} {value:g}" if kind != "profile" else f"{r.subject} {value}"
            axes[0].plot(r.t_s, r.knee_rad, label=lab)
            axes[1].plot(r.t_s, r.force_N, lw=0.8)
            axes[2].plot(r.t_s, r.envelope_mvc, lw=0.8)
        axes[0].plot(runs[0][2].t_s, runs[0][2].intended_rad, "k--", lw=0.6, label="intended")
        axes[0].set_ylabel("knee (rad)")
        axes[0].legend(fontsize=7)
        axes[1].set_ylabel("load cell (N)")
        axes[2].set_ylabel(f"{args.muscle} EMG / MVC")
        axes[2].set_xlabel("time (s)")
        fig.tight_layout()
        _save(fig, args.plot)
    return 0


def _j(v: float):
    return v if math.isfinite(v) else None


def _f(v: float) -> str:
    return f"{v:.4f}" if math.isfinite(v) else "never"
