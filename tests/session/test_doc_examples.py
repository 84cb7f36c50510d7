"""The protocols the documentation shows run to completion on the simulator, as a first-time
user runs them (``exoapp run FILE --seed 1``, lockstep): docs/protocols.md's "A minimal
protocol" and the profile guide's step 7 (docs/profiles.md, with the guide's profile). Both
are read from the markdown, so a change to the docs is tested as written.

They faulted within the first second (velocity_limit at twice the set's 0.5 rad/s) in
DITHER or WAIT_EMG: the unloaded leg swung up on the zero-force loop (stick-slip of the
seals and the chamber feedforward feeding energy into a subject who barely damps a 2 Hz
swing), and the supervisor's velocity from the 120 Hz tracker scatters by +-0.5 rad/s."""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from pathlib import Path

import pytest

from exoapp.cli import main
from exoapp.session._resolve import default_knee_velocity_limit, reset_discovery_cache
from exoapp.session.codes import State
from exoapp.session.protocol import load_protocol, protocol_from_dict
from exoapp.session.samples import read_session

REPO = Path(__file__).resolve().parents[2]


def _block(markdown: str, after: str) -> str:
    """The first ```toml block after the text ``after``."""
    i = markdown.index(after)
    m = re.compile(r"```toml\n(.*?)```", re.S).search(markdown, i)
    assert m, f"no toml block after {after!r}"
    return m.group(1)


def minimal_protocol() -> str:
    return _block((REPO / "docs" / "protocols.md").read_text(encoding="utf-8"),
                  "## A minimal protocol")


def guide_protocol(tmp_path: Path) -> str:
    """The guide's step-7 protocol; its profile (step 2) written where EXOAPP_PROFILE_PATH
    points, as a user outside the checkout would."""
    guide = (REPO / "docs" / "profiles.md").read_text(encoding="utf-8")
    prof = _block(guide, "<!-- guide-example: rf_late_extension.toml -->")
    (tmp_path / "profiles" / "rf_late_extension.toml").write_text(prof, encoding="utf-8")
    return _block(guide, "**Step 7: a simulated session.**")


@pytest.fixture
def profile_path(tmp_path, monkeypatch):
    (tmp_path / "profiles").mkdir()
    monkeypatch.setenv("EXOAPP_PROFILE_PATH", str(tmp_path / "profiles"))
    reset_discovery_cache()
    yield
    reset_discovery_cache()


@pytest.mark.parametrize("which", ["protocols.md", "profiles.md"])
def test_a_documented_protocol_runs_to_completion(which, tmp_path, profile_path, capsys):
    text = minimal_protocol() if which == "protocols.md" else guide_protocol(tmp_path)
    f = tmp_path / "my_protocol.toml"
    f.write_text(text, encoding="utf-8")
    out = tmp_path / "out"
    rc = main(["run", str(f), "--seed", "1", "--out", str(out), "--quiet", "--no-report"])
    printed, err = capsys.readouterr()
    assert rc == 0, printed + err
    assert "completed" in printed and "fault" not in printed, printed
    (session,) = [d for d in out.iterdir() if d.is_dir()]
    s = read_session(session)
    assert (s.column("state") == State.TRACK).sum() > 1000


def test_the_leg_stays_still_through_a_long_dither():
    """The subject holds the start while the machine dithers: a 3 s dither left the leg
    swinging at 4 rad/s on the zero-force loop; with the hold's damping (no force on a
    still leg) it keeps below the stiction test's own breakaway kick (~0.6 rad/s)."""
    from exoapp.session.run import run_session
    data = tomllib.loads(minimal_protocol())
    data["timing"]["dither_s"] = 3.0
    data["limits"] = {"max_knee_velocity_rad_s": 10.0}
    data["recording"] = {"enabled": False}
    p = protocol_from_dict(data)
    p = dataclasses.replace(p, sets=p.sets[:1])
    peak = {"dither": 0.0, "late": 0.0, "ticks": 0}

    def wrap(hook, engine, supervisor):
        class Watch:
            def __getattr__(self, name):
                return getattr(hook, name)

            def after(self, t, *args):
                hook.after(t, *args)
                if engine.state is State.DITHER:
                    v = abs(engine.plant.knee_velocity_rad_s)
                    peak["dither"] = max(peak["dither"], v)
                    peak["ticks"] += 1
                    if t > 1.0:
                        peak["late"] = max(peak["late"], v)
        return Watch()

    res = run_session(p, seed=1, record=False, wrap_hook=wrap, max_duration_s=3.5)
    assert res.outcome != "fault" and peak["ticks"] > 1000
    assert peak["dither"] < 0.8 and peak["late"] < 0.6, peak


def test_the_default_velocity_limit_leaves_room_for_the_unloaded_phases():
    assert default_knee_velocity_limit(0.5) == 3.0          # was 2 x 0.5 = 1.0
    assert default_knee_velocity_limit(2.0) == 4.0          # twice a fast set
    p = protocol_from_dict(tomllib.loads(minimal_protocol()), check_feasibility=False)
    assert p.limits.max_knee_velocity_rad_s == 3.0
    # a lower one may still be set, not below the fastest set
    shipped = load_protocol("quick_demo", check_feasibility=False)
    assert shipped.limits.max_knee_velocity_rad_s == 3.0
    assert math.isclose(shipped.knee_velocity_rad_s, 0.5)
