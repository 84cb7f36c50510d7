"""Bad input on the command line: one line on stderr, a non-zero exit, no traceback."""

import pytest

from exoapp.cli import main


@pytest.mark.parametrize("argv, code, words", [
    (["sim", "step-response", "--duration", "-1"], 2, "--duration"),
    (["solve", "--muscle", "rectus_femoris", "--force", "100", "--joints", "knee,knee"], 2,
     "a joint is named twice"),
    (["solve", "--muscle", "rectus_femoris", "--force", "100", "--knee", "-90"], 2,
     "(-90 looks like degrees: -90 deg = -1.571 rad)"),
    (["sim", "sweep", "--amplitude", "50"], 2, "(0, 5] V"),
    (["sim", "sweep", "--cycles", "0"], 2, ">= 1"),
    (["sim", "subject", "--subjects", "-1"], 2, ">= 0"),
    (["track", "--freq", "0"], 2, "--freq"),
    (["track", "--param", "kp=1", "--duration", "1"], 2, "unknown parameter 'kp'"),
    (["track", "--param", "kp_V_N=abc", "--duration", "1"], 2, "kp_V_N"),
    (["sim", "sweep", "--freq", "5000", "--cycles", "1"], 2, "at least 10 samples a cycle"),
    (["run", "quick_demo", "--seed", "-5"], 2, "--seed"),
    (["profile", "check", "table4_set1", "--speeds", "100000000"], 2, "1..200"),
    (["profile", "check", "table4_set1", "--angles", "1"], 2, "2..2000"),
    (["sim", "subject", "--force", "1e30"], 2, "[-10000, 10000] N"),
    (["tui", "--backend", "bogus"], 2, "--backend 'bogus': unknown backend; known:"),
    (["sim", "subject", "--force", "5000"], 2, "device 'sim_rig' force limit 3000 N"),
    (["sim", "subject", "--torque", "1e30"], 2, "[-500, 500] N m"),
    (["profile", "preview", "table4_set1", "--velocity-deg-s", "1e30"], 2,
     "[-360, 360] deg/s"),
    # 1e9 s / 1e-6 Hz / 1e9 cycles asked the simulator for gigabytes (MemoryError, exit 1)
    (["sim", "step-response", "--duration", "1e9"], 2, "argument --duration: '1e9' must be"),
    (["sim", "sweep", "--freq", "1e-6"], 2, "argument --freq: '1e-6' must be in [0.01, 100]"),
    (["sim", "sweep", "--cycles", "1000000000"], 2, "argument --cycles: '1000000000' must"),
    (["sim", "sweep", "--freq", "0.01", "--cycles", "100"], 2, "more than 3600 s"),
    # a sine above a tenth of the loop rate aliased into a meaningless result (exit 0)
    (["track", "--freq", "1e9"], 2, "--freq 1e+09: must be in [0.01, 100] Hz"),
    (["track", "--freq", "300", "--rate", "2000"], 2, "[0.01, 200] Hz"),
    (["track", "--freq", "1e-6"], 2, "--freq 1e-06"),
    (["track", "--duration", "1e9"], 2, "argument --duration: '1e9' must be"),
    (["track", "--rate", "0.001"], 2, "argument --rate: '0.001' must be"),
    (["track", "--rate", "10"], 2, "argument --rate: '10' must be in [100, 20000] Hz"),
    # a velocity of 1e155 gave a NaN torque (exit 3; with --json an internal error)
    (["solve", "--muscle", "rectus_femoris", "--force", "375", "--knee", "-1.57",
      "--knee-velocity", "1e155", "--json"], 2, "not a plausible knee velocity"),
    (["solve", "--muscle", "rectus_femoris", "--force", "375", "--knee", "-1.57",
      "--knee-velocity", "57"], 2, "looks like deg/s"),
    # a plot name matplotlib cannot write was an internal error (exit 1)
    (["control", "stability", "--kp", "0.0034", "--ki", "0.0256", "--plot", "x.txt"], 2,
     "--plot x.txt: use a .png, .pdf, .svg"),
    (["sim", "step-response", "--plot", "s.txt"], 2, "use a .png, .pdf, .svg"),
    (["control", "stability", "--kp", "0.0034", "--ki", "0.0256", "--plot",
      "/proc/rl.png"], 2, "--plot /proc/rl.png: cannot write there"),
    # the rig moved for seconds, then the result could not be written
    (["calibrate", "viscous", "--out", "/proc/cal.toml"], 2,
     "--out /proc/cal.toml: cannot write there"),
    (["profile", "check", "/dev/null"], 2, "not a regular file"),
    (["bank", "build", "--profile", "table4_set1", "--knee-range", "-90,-45", "--out",
      "/tmp/never-written.npz"], 2, "look like degrees: -1.5708,-0.7854 rad"),
    (["bank", "build", "--profile", "table4_set1", "--velocities", "0.5,0.5", "--out",
      "/tmp/never-written.npz"], 2,
     "0.5 rad/s is given twice"),
    # the option is named, not the simulator's or the tracker's internal key
    (["sim", "subject", "--muscle", "rectus_femoru"], 2,
     "--muscle rectus_femoru: unknown muscle (known: iliopsoas, gluteus"),
    (["track", "--low", "20", "--high", "80"], 2, "--low 20 --high 80: need 0 <= --low"),
    (["track", "--low", "0.5", "--high", "0.5"], 2, "--low 0.5 --high 0.5"),
    # a calibration file's directory is checked before the calibration runs
    (["calibrate", "stiction", "--out", "/nonexistent_dir/c.toml"], 2,
     "--out /nonexistent_dir/c.toml: no such directory"),
])
def test_usage_errors_are_one_line(argv, code, words, capsys):
    assert main(argv) == code
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and words in err and "Traceback" not in err


def test_an_output_directory_that_cannot_be_made(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    assert main(["run", "quick_demo", "--out", str(f), "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [f"exoapp: error: cannot create the output directory {f}: "
                                "File exists"]
    assert f.read_text() == "x"


def test_an_output_directory_that_cannot_be_written_is_refused_up_front(tmp_path, capsys,
                                                                       monkeypatch):
    """An existing directory on a read-only file system (as root, permissions do not stop
    a write; read-only media do): it was each worker's error, exit 1, after the sessions
    were set up. Now refused before any session starts, exit 2, one line."""
    import errno
    import tempfile

    def read_only(*a, **k):
        raise OSError(errno.EROFS, "Read-only file system")

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    d = tmp_path / "ro"
    d.mkdir()
    assert main(["run", "quick_demo", "--out", str(d), "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.splitlines() == [f"exoapp: error: cannot write in the output directory {d}: "
                                "Read-only file system"]
    assert list(d.iterdir()) == []


def test_an_unexpected_exception_is_one_line_unless_debugging(monkeypatch, capsys):
    import argparse

    def boom(args):
        raise RuntimeError("something broke")

    monkeypatch.delenv("EXOAPP_DEBUG", raising=False)
    monkeypatch.setattr("exoapp.cli.build_parser", lambda: _Fixed(argparse.Namespace(func=boom)))
    assert main(["anything"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("exoapp: internal error: RuntimeError: something broke")
    assert len(err.splitlines()) == 1
    monkeypatch.setenv("EXOAPP_DEBUG", "1")
    with pytest.raises(RuntimeError):
        main(["anything"])


def test_a_ctrl_c_while_the_commands_load_is_one_line(monkeypatch, capsys):
    """The ~0.2 s of importing every command's module (before any command runs) printed
    Python's KeyboardInterrupt traceback when Ctrl-C landed there."""
    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr("exoapp.cli.build_parser", interrupted)
    assert main(["run", "quick_demo"]) == 130
    assert capsys.readouterr().err == "exoapp: interrupted\n"


class _Fixed:
    def __init__(self, args):
        self.args = args

    def parse_args(self, argv):
        return self.args


def test_run_refuses_an_out_directory_that_holds_sessions(tmp_path, capsys):
    (tmp_path / "old" / "S01").mkdir(parents=True)
    (tmp_path / "old" / "S01" / "manifest.json").write_text("{}")
    assert main(["run", "quick_demo", "--out", str(tmp_path / "old"), "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert "already holds 1 recorded session(s)" in err and len(err.splitlines()) == 1
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["S01"]   # nothing ran


def test_run_without_recording_says_there_is_no_report(tmp_path, capsys):
    from pathlib import Path

    from exoapp.session.protocol import load_protocol

    text = Path(load_protocol("quick_demo").source).read_text(encoding="utf-8")
    assert "enabled = true" in text
    proto = tmp_path / "unrecorded.toml"
    proto.write_text(text.replace("enabled = true", "enabled = false"))
    assert main(["run", str(proto), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "(not recorded)" in out and "report: none" in out and "recording.enabled" in out
    # nothing is made when nothing is recorded (an empty sessions/DATE_quick_demo/ was)
    assert not (tmp_path / "o").exists()


def test_a_ctrl_c_while_run_writes_its_report_says_the_sessions_are_kept(tmp_path, capsys,
                                                                        monkeypatch):
    """It said only 'exoapp: interrupted' (130): the sessions had completed and were kept,
    and `exoapp report DIR` writes the report."""
    from exoapp.session import report

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_report", interrupted)
    out = tmp_path / "o"
    assert main(["run", "quick_demo", "--out", str(out), "--quiet"]) == 130
    cap = capsys.readouterr()
    assert "completed" in cap.out
    assert cap.err.strip() == (f"exoapp: interrupted while writing the report: the sessions "
                               f"are recorded in {out}; write it with: exoapp report {out}")
    assert len(list(out.glob("*/manifest.json"))) == 1


def test_run_without_recording_leaves_no_empty_sessions_directory(tmp_path, capsys,
                                                                  monkeypatch):
    from pathlib import Path

    from exoapp.session.protocol import load_protocol

    text = Path(load_protocol("quick_demo").source).read_text(encoding="utf-8")
    proto = tmp_path / "proto" / "unrecorded.toml"
    proto.parent.mkdir()
    proto.write_text(text.replace("enabled = true", "enabled = false"))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    assert main(["run", str(proto), "--quiet"]) == 0
    assert "(not recorded)" in capsys.readouterr().out
    assert list(work.iterdir()) == [] and list(proto.parent.iterdir()) == [proto]


def test_a_run_that_cannot_start_leaves_no_empty_output_directory(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["run", "quick_demo", "--backend", "nidaq", "--realtime", "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "nidaq" in err
    assert not out.exists()
    keep = tmp_path / "mine"                     # a directory the user made stays
    keep.mkdir()
    assert main(["run", "quick_demo", "--backend", "nidaq", "--realtime", "--out", str(keep),
                 "--quiet"]) == 2
    assert keep.is_dir()
    nested = keep / "a" / "b"                    # and so do only the parents the run made
    assert main(["run", "quick_demo", "--backend", "nidaq", "--realtime", "--out", str(nested),
                 "--quiet"]) == 2
    assert list(keep.iterdir()) == []
    # through a missing folder and back: the run neither makes 'typo' nor, refused,
    # removes the user's empty 'mine' as if it had made it
    assert main(["run", "quick_demo", "--backend", "nidaq", "--realtime", "--out",
                 str(tmp_path / "typo" / ".." / "mine" / "run1"), "--quiet"]) == 2
    assert keep.is_dir() and not (tmp_path / "typo").exists()


def test_a_run_that_cannot_start_leaves_no_sessions_directory_where_the_user_stands(
        tmp_path, capsys, monkeypatch):
    """The default output, sessions/DATE_NAME: the run's own folder was removed, the
    sessions/ it made for it stayed behind."""
    monkeypatch.chdir(tmp_path)
    assert main(["run", "quick_demo", "--backend", "nidaq", "--realtime", "--quiet"]) == 2
    assert "nidaq" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "sessions").mkdir()              # one that was there already stays
    assert main(["run", "quick_demo", "--backend", "nidaq", "--realtime", "--quiet"]) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["sessions"]
    assert list((tmp_path / "sessions").iterdir()) == []


def test_run_refuses_a_bad_profile_path_entry(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("EXOAPP_PROFILE_PATH", str(tmp_path / "nowhere"))
    out = tmp_path / "out"
    assert main(["run", "quick_demo", "--out", str(out), "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "EXOAPP_PROFILE_PATH entry" in err
    assert str(tmp_path / "nowhere") in err and not out.exists()


def test_a_bad_backend_option_names_the_protocol_key(tmp_path, capsys):
    from pathlib import Path

    from exoapp.session.protocol import load_protocol

    text = Path(load_protocol("quick_demo").source).read_text(encoding="utf-8")
    proto = tmp_path / "warp.toml"
    proto.write_text(text + "\n[backend_options]\nwarp = 2.0\n")
    out = tmp_path / "o"
    assert main(["run", str(proto), "--out", str(out), "--quiet", "--no-report"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(proto) in err
    assert "key 'backend_options.warp'" in err and "backend.warp" not in err
    assert not out.exists()


@pytest.mark.parametrize("action", ["step-response", "sweep"])
@pytest.mark.parametrize("x", ["5", "-0.01"])
def test_rod_position_outside_the_stroke_names_the_option(action, x, capsys):
    assert main(["sim", action, "--rod-position", x]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--rod-position {float(x):g}" in err
    assert "stroke" in err and "clamp_rod_m" not in err


def test_a_sys_exit_inside_a_command_is_an_error_not_a_silent_success(monkeypatch, capsys):
    # no exoapp command exits so; a plugin's or library's sys.exit(0) must not read as
    # success (it did: exit 0, nothing printed)
    import exoapp.cli.solve as solve_cmd

    monkeypatch.setattr(solve_cmd, "run", lambda args: __import__("sys").exit(0))
    assert main(["solve", "--force", "200"]) == 1
    err = capsys.readouterr().err
    assert "sys.exit(0)" in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv", [
    ["device", "show", "{bin}"], ["subject", "show", "{bin}"], ["bank", "show", "{bin}"],
    ["solve", "--muscle", "rectus_femoris", "--force", "100", "--batch", "{bin}"],
    ["calibrate", "valve", "--out", "{bin}"], ["protocol", "check", "{proto}"]])
def test_a_file_that_is_not_text_is_bad_input_not_an_internal_error(argv, tmp_path, capsys):
    """A binary file (not UTF-8) gave 'internal error: UnicodeDecodeError', exit 1."""
    from pathlib import Path

    b = tmp_path / "bin.toml"
    b.write_bytes(b"\xff\xfe\x00junk")
    demo = Path(__file__).resolve().parents[2] / "protocols" / "quick_demo.toml"
    proto = tmp_path / "p.toml"
    proto.write_text(demo.read_text().replace('device = "sim_rig"', f'device = "{b}"', 1))
    assert f'device = "{b}"' in proto.read_text()
    args = [a.format(bin=b, proto=proto) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("exoapp: error:"), err
    assert str(b) in err and "internal error" not in err


@pytest.mark.parametrize("backend, code, words", [
    ("tests.control.helpers:SigintBackend", 130, "interrupted"),
    ("tests.control.helpers:SigtermBackend", 143, "stopped by SIGTERM: valves vented")])
@pytest.mark.parametrize("command", [["track", "--duration", "5"],
                                     ["calibrate", "stiction"]])
def test_a_signal_during_a_commands_loop_is_its_exit_status(command, backend, code, words,
                                                            capsys):
    """Ctrl-C in `track` gave exit 3 and printed the cut-off run's figures as a result;
    in `calibrate` exit 2 ("error"). Both are 130 (SIGINT) / 128 + N, one line, vented."""
    import signal

    before = signal.getsignal(signal.SIGTERM)
    # the double's cylinder is the thesis rig's (27 mm bore): on another device its
    # pressures and load cell disagree (force_mismatch) before the signal comes
    assert main([*command, "--backend", backend, "--device", "thesis_rig"]) == code
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert signal.getsignal(signal.SIGTERM) is before


def test_negative_values_and_lists_reach_their_option(tmp_path, capsys):
    """`--knee-range -1.5708,-0.7854` (every knee range is negative) and `--ankle -inf`
    were refused by argparse as 'expected one argument'; options taking several values
    take negative ones too."""
    from exoapp.cli import build_parser

    a = build_parser().parse_args(["sim", "subject", "--torque", "-1e1", "-20", "5"])
    assert a.torque == [-10.0, -20.0, 5.0]
    a = build_parser().parse_args(["bank", "build", "--force", "1", "--out", "b.json",
                                   "--knee-range", "-1.5,-0.7", "--velocities", "-0.5,0"])
    assert (a.knee_range, a.velocities) == ("-1.5,-0.7", "-0.5,0")
    out = tmp_path / "b.json"
    assert main(["bank", "build", "--force", "200", "--knee-range", "-1.5708,-0.7854",
                 "--out", str(out)]) == 0 and out.is_file()
    capsys.readouterr()
    assert main(["solve", "--muscle", "rectus_femoris", "--force", "300", "--knee",
                 "-1.5708", "--ankle", "-inf"]) == 2
    assert "not a finite number" in capsys.readouterr().err


def test_a_directory_given_as_a_profile_file_is_named_as_one(tmp_path, capsys):
    assert main(["profile", "show", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "a directory, not a profile file" in err and str(tmp_path) in err


@pytest.mark.parametrize("backend", ["nidaq", "can"])
def test_a_hardware_run_without_realtime_is_refused_before_anything_is_made(
        tmp_path, capsys, backend):
    # it failed mid-session ("key 'lockstep': ..."), its session folder made
    out = tmp_path / "out"
    assert main(["run", "quick_demo", "--backend", backend, "--out", str(out),
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "add --realtime" in err, err
    assert not out.exists()
