"""Short protocols and backends the session tests share: a protocol head for quick runs
on ``sim_rig`` (the rectus femoris over -pi/2..-pi/4 at 0.5 rad/s, 500 Hz), and a
simulator whose EMG is lost from the start (a session that must fault, not track)."""

from __future__ import annotations

import math

from exoapp.io.registry import open_backend
from exoapp.session.run import build_subject, run_session


def quick_head(name: str) -> str:
    """The top-level keys of a quick test protocol called ``name`` (TOML text); a test
    adds its own controller, EMG, timing and sets."""
    return f'''name = "{name}"
device = "sim_rig"
backend = "sim"
target_muscle = "rectus_femoris"
range_rad = [-1.5707963267948966, -0.7853981633974483]
knee_velocity_rad_s = 0.5
loop_rate_Hz = 500
'''


def sim_backend(protocol):
    """The simulator a session of ``protocol`` (loaded, on sim_rig at 500 Hz) runs on, for
    a test to tamper with before it hands it to ``run_session(backend=...)``."""
    return open_backend("sim", {"device": "sim_rig", "subject": build_subject(protocol),
                                "plant": {"emg_muscles": ("rectus_femoris",),
                                          "control_period_s": 0.002,
                                          "posture_rad": (math.pi / 2, -math.pi / 2, 0)}})


def run_with_emg_lost(protocol, out_dir, max_duration_s: float = 20, wrap_hook=None):
    """Run ``protocol`` (loaded) on a simulator whose rectus femoris EMG reads NaN from
    t = 0 (``wrap_hook``: as run_session's); returns the session result."""
    backend = sim_backend(protocol)
    backend.plant.inject_fault("emg_rectus_femoris_V", "nan", start_s=0.0)
    try:
        return run_session(protocol, backend=backend, out_dir=out_dir,
                           max_duration_s=max_duration_s, wrap_hook=wrap_hook)
    finally:
        backend.close()
