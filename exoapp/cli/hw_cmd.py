"""``exoapp hw check`` (check a rig before the first session) and ``exoapp can-box`` (run the
actuator-box emulator on a CAN bus).

``hw check --backend nidaq|can|sim`` opens the backend, reads every channel for
``--samples`` ticks *without commanding anything* (the backend stays configured, never
active, so the valves stay at the safe voltages) and reports per channel the range seen
against the transducer's range (device file), flat channels and the chambers' rest pressure.
``--move`` (asked for explicitly) then activates the backend and opens each valve in turn
to ``--move-voltage`` for ``--move-s`` (the other chamber vented) and checks that its
chamber's pressure rises, then vents. Exit status 1 if any check fails.

``can-box --interface virtual --channel exo`` runs the emulated actuator box (the simulated
plant behind the CAN protocol, :mod:`exoapp.sim.canbox`) in real time until Ctrl-C or
``--duration``; ``--fault KIND[:PROB][@START][+DURATION]`` injects faults (drop_tx, drop_rx,
corrupt_tx, corrupt_rx, silent, replay, reorder, bus_off, error_passive). The ``virtual``
interface reaches only buses of the same process; for another process use e.g.
``--interface udp_multicast`` or a SocketCAN ``vcan0``.
"""

from __future__ import annotations

import math
import re
import signal
import sys
import time

from exoapp.cli._common import (add_bus_args, bus_option_errors, bus_options, hardware_config,
                                nonneg_int)
from exoapp.control.signals import LoopTerminated, actuating
from exoapp.errors import InputError

_FAULT = re.compile(r"^(?P<kind>[a-z_]+)(?::(?P<p>[0-9.]+))?(?:@(?P<start>[0-9.]+))?"
                    r"(?:\+(?P<dur>[0-9.]+))?$")
#: --move's bounds: a valve opened at most this far (10 V = fully open to the supply) and
#: this long, so a typo (65 for 6.5, 30 s for 0.3) cannot drive the rod across its stroke
MOVE_MAX_V = 8.0
MOVE_MAX_S = 2.0
_CHANNELS = ("pressure_a_Pa", "pressure_b_Pa", "force_N", "rod_position_m",
             "knee_angle_rad")


def register(sub) -> None:
    p = sub.add_parser("hw", help="hardware: check a rig before the first session")
    s = p.add_subparsers(dest="hw_command", metavar="ACTION", required=True)
    c = s.add_parser("check", help="read every channel (moves nothing unless --move)")
    c.add_argument("--backend", required=True, metavar="NAME",
                   help="backend to check: nidaq, can, sim (or any registered name)")
    c.add_argument("--hardware", metavar="FILE|NAME", default=None,
                   help="hardware file (nidaq/can; default: the backend's shipped one)")
    c.add_argument("--device", metavar="FILE|NAME", default=None,
                   help="device file for the transducer ranges (default: the hardware "
                        "file's device, else sim_rig)")
    add_bus_args(c)
    c.add_argument("--samples", type=int, default=200, help="ticks to read (default 200)")
    c.add_argument("--move", action="store_true",
                   help="also open each valve in turn and check its chamber pressure rises")
    c.add_argument("--move-voltage", type=float, default=6.5, metavar="V",
                   help=f"valve command for --move, above the closed 5 V and at most "
                        f"{MOVE_MAX_V:g} V (default 6.5 V)")
    c.add_argument("--move-s", type=float, default=0.3, metavar="S",
                   help=f"how long each valve is opened, at most {MOVE_MAX_S:g} s "
                        f"(default 0.3 s)")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.set_defaults(func=_check)
    b = sub.add_parser("can-box", help="run the emulated actuator box on a CAN bus")
    add_bus_args(b)
    b.add_argument("--hardware", metavar="FILE|NAME", default="exo_box_can",
                   help="hardware file with the protocol (default exo_box_can)")
    b.add_argument("--device", metavar="FILE|NAME", default=None,
                   help="device file of the simulated plant (default sim_rig)")
    b.add_argument("--mechanics", default="knee", help="plant mechanics (default knee)")
    b.add_argument("--rate", type=float, default=1000.0, help="box rate, Hz (default 1000)")
    b.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until Ctrl-C)")
    b.add_argument("--fault", action="append", default=[],
                   metavar="KIND[:PROB][@START][+DUR]", help="inject a fault (repeatable)")
    b.add_argument("--seed", type=nonneg_int, default=0)
    b.set_defaults(func=_can_box)


# ---------------------------------------------------------------------- hw check
def _config(args) -> dict:
    cfg = hardware_config(args)
    if args.backend == "sim" and args.device is not None:
        cfg["device"] = args.device
    return cfg


def _device(args, backend):
    from exoapp.model.device import load_device

    name = args.device or getattr(getattr(backend, "rig", None), "device_file", None)
    return getattr(backend, "device", None) or load_device(name)


def _expected(dev) -> dict[str, tuple[float, float]]:
    patm = dev.supply.atmosphere_Pa
    p = (patm - 0.05e5, patm + dev.sensors.pressure.range_Pa_gauge)
    lc = dev.sensors.load_cell.range_N
    return {"pressure_a_Pa": p, "pressure_b_Pa": p, "force_N": (-lc, lc),
            "rod_position_m": (-0.005, dev.cylinder.stroke_m + 0.005),
            "knee_angle_rad": (dev.limits.knee_min_rad - 0.1, dev.limits.knee_max_rad + 0.1)}


def _acquire(b, n: int, t0: float, command=None) -> tuple[list, float]:
    """n ticks of 1 ms (simulators: virtual time; hardware: paced by the wall clock)."""
    rows, t = [], t0
    start = time.monotonic()
    for k in range(n):
        t += 0.001
        b.sync(t)
        rows.append(b.read())
        if command is not None:
            b.write(command)
        if not b.supports_lockstep:
            wait = start + (k + 1) * 0.001 - time.monotonic()
            if wait > 0:
                time.sleep(wait)
    return rows, t


def _channel_report(samples, expected, emg_names) -> tuple[list[dict], bool]:
    out, ok = [], True
    names = list(_CHANNELS) + [f"emg_{m}_V" for m in emg_names]
    for i, name in enumerate(names):
        if name.startswith("emg_"):
            vals = [s.emg_V[i - len(_CHANNELS)] for s in samples]
        else:
            vals = [getattr(s, name) for s in samples]
        finite = [v for v in vals if math.isfinite(v)]
        row = {"channel": name, "n": len(finite)}
        if not finite:
            row["status"] = "not measured" if name == "knee_angle_rad" else "NO DATA"
            ok &= name == "knee_angle_rad"
            out.append(row)
            continue
        mean = sum(finite) / len(finite)
        sd = math.sqrt(sum((v - mean) ** 2 for v in finite) / len(finite))
        row.update(min=min(finite), mean=mean, max=max(finite), std=sd)
        lo, hi = expected.get(name, (-math.inf, math.inf))
        row["expected"] = [lo, hi] if math.isfinite(lo) else None
        if row["min"] < lo or row["max"] > hi:
            row["status"], ok = "OUT OF RANGE", False
        elif sd <= 1e-9 * max(1.0, abs(mean)):
            row["status"] = "flat (sensor connected?)"
        else:
            row["status"] = "ok"
        out.append(row)
    return out, ok


def _move(b, args, t, patm) -> tuple[list[dict], bool]:
    from exoapp.io.channels import SAFE_COMMAND, Command

    n = max(1, int(round(args.move_s / 0.001)))
    out, ok = [], True
    with actuating(b):     # a signal or an error on the way vents the valves
        for valve, cmd, ch in (("a", Command(args.move_voltage, 0.0, "check"), "pressure_a_Pa"),
                               ("b", Command(0.0, args.move_voltage, "check"), "pressure_b_Pa")):
            rows, t = _acquire(b, n, t, cmd)
            p_open = getattr(rows[-1], ch)
            rows, t = _acquire(b, n, t, SAFE_COMMAND)
            p_vent = getattr(rows[-1], ch)
            rise = p_open - patm
            passed = rise > 2.0e4 and p_vent < p_open
            ok &= passed
            out.append({"valve": valve, "command_V": args.move_voltage,
                        "pressure_open_Pa": p_open, "pressure_vented_Pa": p_vent,
                        "status": "ok" if passed else "FAIL (no pressure rise)"})
    return out, ok


def _check(args) -> int:
    from exoapp.cli._common import print_json
    from exoapp.io.registry import open_backend

    if args.samples < 1:
        raise InputError("--samples must be >= 1")
    if args.move:
        v, d = args.move_voltage, args.move_s
        if not (math.isfinite(v) and 5.0 < v <= MOVE_MAX_V):
            raise InputError(f"--move-voltage {v:g} V: must be above the valves' closed "
                             f"centre 5 V and at most {MOVE_MAX_V:g} V")
        if not (math.isfinite(d) and 0.0 < d <= MOVE_MAX_S):
            raise InputError(f"--move-s {d:g}: must be > 0 and at most {MOVE_MAX_S:g} s")
    with bus_option_errors(args):
        b = open_backend(args.backend, _config(args))
    try:
        dev = _device(args, b)
        samples, t = _acquire(b, args.samples, 0.0)
        chans, ok = _channel_report(samples, _expected(dev), b.emg_muscles)
        moves = []
        if args.move:
            try:
                moves, ok_m = _move(b, args, t, dev.supply.atmosphere_Pa)
            except LoopTerminated as e:   # SIGTERM/SIGHUP: vented on the way out
                signum = e.args[0] if e.args else signal.SIGTERM
                _say(f"exoapp: stopped by {signal.Signals(signum).name} during --move: "
                     f"valves vented")
                return 128 + int(signum)
            except KeyboardInterrupt:
                _say("exoapp: interrupted during --move: valves vented")
                return 130
            ok &= ok_m
        # the backend's state and counters after the check (they were read before it, so
        # a link rejecting frames all along read "ok")
        status = b.status() if hasattr(b, "status") else {}
    finally:
        b.close()
    link = _link_report(status)
    ok &= link is None
    report = {"backend": args.backend, "device": dev.name, "status": status,
              "channels": chans, "moves": moves, "moved": bool(args.move), "ok": ok,
              "link": link}
    if args.json:
        print_json(_plain(report))
    else:
        _print(report)
    return 0 if ok else 1


def _link_report(status: dict) -> str | None:
    """What the link's counters say went wrong during the check (None: nothing)."""
    health = status.get("health") or {}
    rejected = sum(n for k, n in health.items() if str(k).startswith("rx_rejected"))
    faults = health.get("link_faults", 0)
    if not rejected and not faults:
        return None
    return (f"FAILED: {rejected} received frame(s) rejected (CRC, alive counter, length) "
            f"and {faults} link fault(s) during the check: wiring, termination, bitrate "
            f"or the box's firmware")


def _say(line: str) -> None:
    try:
        print(line, file=sys.stderr)
    except OSError:                 # SIGHUP: the terminal may be gone
        pass


def _plain(obj):
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _print(r: dict) -> None:
    print(f"hw check: backend {r['backend']}, device {r['device']}")
    for k, v in r["status"].items():
        if isinstance(v, dict):
            for k2, v2 in v.items():
                print(f"  {k}.{k2}: {v2}")
        else:
            print(f"  {k}: {v}")
    print(f"  {'channel':22} {'min':>12} {'mean':>12} {'max':>12} {'std':>10}  status")
    for c in r["channels"]:
        if "mean" not in c:
            print(f"  {c['channel']:22} {'':>12} {'':>12} {'':>12} {'':>10}  {c['status']}")
            continue
        print(f"  {c['channel']:22} {c['min']:12.5g} {c['mean']:12.5g} {c['max']:12.5g} "
              f"{c['std']:10.3g}  {c['status']}")
    if not r["moved"]:
        print("  nothing was commanded (valves at the safe voltages); --move opens each "
              "valve in turn")
    for m in r["moves"]:
        print(f"  valve {m['valve']} at {m['command_V']} V: chamber {m['pressure_open_Pa']:.0f}"
              f" Pa, vented {m['pressure_vented_Pa']:.0f} Pa  {m['status']}")
    if r.get("link"):
        print(f"  link: {r['link']}")
    print("hw check: " + ("ok" if r["ok"] else "FAILED"))


# ---------------------------------------------------------------------- can-box
def _faults(specs) -> list[tuple[str, float, float | None, float | None]]:
    from exoapp.sim.canbox_faults import FAULT_KINDS

    out = []
    for spec in specs:
        m = _FAULT.match(spec)
        if not m:
            raise InputError(f"--fault {spec!r}: expected KIND[:PROB][@START][+DURATION]")
        if m["kind"] not in FAULT_KINDS:    # it said "key 'fault'"
            raise InputError(f"--fault {spec!r}: unknown box fault {m['kind']!r} (kinds: "
                             f"{', '.join(FAULT_KINDS)})")
        out.append((m["kind"], float(m["p"] or 1.0),
                    float(m["start"]) if m["start"] else None,
                    float(m["dur"]) if m["dur"] else None))
    return out


def _can_box(args) -> int:
    import can

    from exoapp.errors import BackendUnavailable
    from exoapp.model.device import load_device
    from exoapp.sim.canbox import CanBox, CanBoxConfig
    from exoapp.sim.config import PlantConfig
    from exoapp.sim.plant import SimPlant
    from exoapp.io.can_config import bus_config, install_hint
    from exoapp.io.can_protocol import load_protocol

    faults = _faults(args.fault)
    proto, root = load_protocol(args.hardware)
    # the [bus] keys checked as the backend checks them (a typo was dropped by python-can)
    with bus_option_errors(args):
        cfg = bus_config(root.table("bus", required=False), {"bus": bus_options(args)})
    try:
        bus = can.Bus(**{**cfg, "ignore_config": True})   # as checked (can_config)
    except (can.CanError, OSError, ImportError, ValueError) as e:
        raise BackendUnavailable(f"can-box: cannot open the CAN bus: {e}; "
                                 f"{install_hint(e)}") from e
    try:
        plant = SimPlant(load_device(args.device), None,
                         PlantConfig(mechanics=args.mechanics, seed=args.seed,
                                     emg_muscles=proto.emg_muscles))
        box = CanBox(bus, protocol=proto, plant=plant,
                     config=CanBoxConfig(rate_hz=args.rate, seed=args.seed))
        for kind, p, start, dur in faults:
            box.inject(kind, probability=p, start_s=start, duration_s=dur)
        print(f"can-box: {cfg.get('interface')} channel {cfg.get('channel')!r}, "
              f"{args.rate:g} Hz, device {plant.device.name}, protocol "
              f"{proto.dbc_path.name}" + (", faults: " + ", ".join(args.fault)
                                          if args.fault else ""), flush=True)
        if cfg.get("interface") == "virtual":
            print("can-box: note: 'virtual' reaches only this process; use udp_multicast or "
                  "a vcan interface for another process", file=sys.stderr)
        try:
            box.run(args.duration)
        except KeyboardInterrupt:
            pass
        st = box.status()
        print(f"can-box: stopped at t={st['t_s']:.3f} s, state {st['state']} "
              f"({st['fault']}), frames sent {st['stats'].get('tx_frames', 0)}, received "
              f"{st['stats'].get('rx_frames', 0)}, setpoints {st['stats'].get('setpoints', 0)}")
    finally:
        bus.shutdown()
    return 0
