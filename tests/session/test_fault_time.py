"""A fault's message and the run summary in one stated time base: the session's."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

from exoapp.cli import main
from exoapp.control.safety import SafetyLimits, SafetySupervisor
from exoapp.io.channels import Command, Sample
from exoapp.session.protocol import load_protocol


def _sample(t_s: float, seq: int, force_N: float) -> Sample:
    return Sample(t_s=t_s, seq=seq, pressure_a_Pa=2e5, pressure_b_Pa=2e5, force_N=force_N,
                  rod_position_m=0.05)


def test_a_fault_names_the_loop_time_and_labels_the_backend_clock():
    sup = SafetySupervisor(SafetyLimits(max_force_N=100.0), time_base="session")
    sup.filter(_sample(3.0420, 3042, 0.0), Command(5.0, 5.0), loop_t_s=0.750)
    sup.filter(_sample(3.0430, 3043, 150.0), Command(5.0, 5.0), loop_t_s=0.752)
    text = str(sup.fault)
    assert sup.fault.loop_t_s == 0.752 and sup.fault.t_s == 3.043
    assert "(session t=0.752 s; sample 3043 at backend clock t=3.0430 s)" in text, text
    # a fault outside a tick has no time; a supervisor alone calls its time the loop's
    assert str(SafetySupervisor().trip("external", "operator stop")) == \
        "external: operator stop"
    loop = SafetySupervisor(SafetyLimits(max_force_N=100.0))
    loop.filter(_sample(1.0, 1, 150.0), Command(5.0, 5.0), loop_t_s=0.25)
    assert "(loop t=0.250 s; sample 1 at backend clock" in str(loop.fault)


def test_the_run_summary_and_the_fault_use_session_time(tmp_path, capsys):
    # the event was at session t_s 0.752, the message said 'backend t=3.0420 s', and
    # '0.8 s simulated' left out the 2.3 s stiction test
    text = Path(load_protocol("quick_demo").source).read_text(encoding="utf-8")
    text = re.sub(r"max_knee_velocity_rad_s = 3\.0.*", "max_knee_velocity_rad_s = 0.6", text)
    proto = tmp_path / "slow.toml"
    proto.write_text(text)
    assert main(["run", str(proto), "--out", str(tmp_path / "o"), "--no-report",
                 "--quiet"]) == 4
    out = capsys.readouterr().out
    head = out.splitlines()[0]
    m = re.search(r"fault\s+([\d.]+) s session \+ ([\d.]+) s calibration in", head)
    assert m, out
    session_s, cal_s = float(m[1]), float(m[2])
    assert cal_s > 1.0 and session_s < 5.0
    fault = re.search(r"session t=([\d.]+) s; sample \d+ at backend clock t=([\d.]+) s",
                      out)
    assert fault, out
    t_fault, t_backend = float(fault[1]), float(fault[2])
    assert t_fault <= session_s + 0.05
    assert math.isclose(t_backend - t_fault, cal_s, abs_tol=0.05)   # the stiction test
    (d,) = (tmp_path / "o").iterdir()
    ev = [json.loads(x) for x in (d / "events.jsonl").read_text().splitlines()]
    (tr,) = [e for e in ev if e.get("dest") == "fault"]
    assert abs(tr["t_s"] - t_fault) <= 0.005      # the transition, a tick after the latch
