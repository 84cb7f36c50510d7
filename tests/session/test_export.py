"""Export of recorded sessions: CSV, OpenSim .sto (read back by OpenSim itself), CLI."""

import csv
import json
import math

import numpy as np
import pytest

from exoapp.cli import main
from exoapp.errors import InputError
from exoapp.session.export import export_csv, export_sto, sto_table
from exoapp.session.recorder import Recorder, read_session
from tests.session.synth import MUSCLES, SetSpec, write_session


@pytest.fixture
def session(tmp_path):
    spec = SetSpec(1, "constant_200", "direct", 200.0, 4.0, [0.2, 0.3])
    write_session(tmp_path / "s", [spec])
    return tmp_path / "s"


def _read_sto(path):
    lines = path.read_text().splitlines()
    end = lines.index("endheader")
    header = dict(x.split("=", 1) for x in lines[1:end] if "=" in x)
    labels = lines[end + 1].split("\t")
    data = np.array([[float(v) for v in ln.split("\t")] for ln in lines[end + 2:]])
    return lines[0], header, labels, data


def test_csv_round_trip(session, tmp_path):
    s = read_session(session)
    n = export_csv(session, tmp_path / "x.csv")
    assert n == len(s)
    with open(tmp_path / "x.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(s.columns)
    data = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(data, s.data, rtol=1e-11, atol=0)
    assert rows[1][s.index("state")] == "0"                 # codes print as integers
    n_track = export_csv(session, tmp_path / "t.csv", track_only=True)
    assert n_track == int(np.sum(s.column("state") == 4))


def test_sto_forces_and_angles(session, tmp_path):
    s = read_session(session)
    n = export_sto(session, tmp_path / "f.sto", "forces")
    name, header, labels, data = _read_sto(tmp_path / "f.sto")
    assert name == "exoapp_s_muscle_forces"
    assert header == {"version": "1", "nRows": str(n), "nColumns": str(len(MUSCLES) + 1),
                      "inDegrees": "no"}
    assert labels == ["time"] + MUSCLES and n == len(s) == data.shape[0]
    np.testing.assert_allclose(data[:, 0], s.column("t_s"), rtol=1e-9)
    np.testing.assert_allclose(data[:, 1], s.column("f_pred_rectus_femoris"), rtol=1e-9)
    n = export_sto(session, tmp_path / "a.sto", "angles", side="r")
    _, header, labels, data = _read_sto(tmp_path / "a.sto")
    assert labels == ["time", "hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    np.testing.assert_allclose(data[:, 2], s.column("knee_angle_rad"), rtol=1e-9)
    assert np.all(data[:, 1] == 0.1) and np.all(data[:, 3] == -0.05)   # manifest posture
    assert header["inDegrees"] == "no"
    export_sto(session, tmp_path / "at.sto", "angles", source="true")
    _, _, _, dt = _read_sto(tmp_path / "at.sto")
    np.testing.assert_allclose(dt[:, 2], s.column("true_knee_angle_rad"), rtol=1e-9)


def test_sto_rows_left_out(tmp_path):
    rec = Recorder(tmp_path / "s", ["t_s", "state", "knee_angle_rad", "f_pred_vasti",
                                    "f_true_vasti"], {})
    for row in [(0.0, 4, -1.5, 10, math.nan), (0.1, 4, -1.4, math.nan, math.nan),
                (0.1, 4, -1.3, 30, math.nan), (0.05, 4, -1.3, 40, math.nan),
                (0.2, 5, -1.2, 50, math.nan)]:
        rec.append(row)
    rec.close()
    labels, t, v, left = sto_table(tmp_path / "s", "forces")
    assert labels == ["vasti"] and list(t) == [0.0, 0.1, 0.2] and left == 2
    assert list(v[:, 0]) == [10, 30, 50]            # NaN row, then non-increasing time out
    _, t, _, _ = sto_table(tmp_path / "s", "forces", drop_nan=False)
    assert list(t) == [0.0, 0.1, 0.2]
    _, t, _, _ = sto_table(tmp_path / "s", "forces", track_only=True)
    assert list(t) == [0.0, 0.1]
    with pytest.raises(InputError, match="all NaN"):
        sto_table(tmp_path / "s", "forces", source="true")
    with pytest.raises(InputError, match="which="):
        sto_table(tmp_path / "s", "emg")


def test_opensim_reads_the_sto(session, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)       # OpenSim logs to ./opensim.log unless told not to
    opensim = pytest.importorskip("opensim")
    opensim.Logger.removeFileSink()
    s = read_session(session)
    n = export_sto(session, tmp_path / "f.sto", "forces")
    table = opensim.TimeSeriesTable(str(tmp_path / "f.sto"))
    assert table.getNumRows() == n == len(s)
    assert list(table.getColumnLabels()) == MUSCLES
    times = np.array(list(table.getIndependentColumn()))
    np.testing.assert_allclose(times, s.column("t_s"), rtol=1e-9)
    col = table.getDependentColumn("rectus_femoris")
    vals = np.array([col[i] for i in range(col.size())])
    np.testing.assert_allclose(vals, s.column("f_pred_rectus_femoris"), rtol=1e-9)
    export_sto(session, tmp_path / "a.sto", "angles", side="r")
    storage = opensim.Storage(str(tmp_path / "a.sto"))     # the legacy reader too
    assert storage.getSize() == n and not storage.isInDegrees()
    labels = storage.getColumnLabels()
    assert [labels.get(i) for i in range(labels.getSize())] == [
        "time", "hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    knee = opensim.ArrayDouble()
    storage.getDataColumn("knee_angle_r", knee)
    got = np.array([knee.get(i) for i in range(knee.getSize())])
    np.testing.assert_allclose(got, s.column("knee_angle_rad"), rtol=1e-9)


def test_cli_export(session, tmp_path, capsys):
    assert main(["export", str(session), "--format", "csv", "--out",
                 str(tmp_path / "o.csv")]) == 0
    assert "wrote" in capsys.readouterr().out and (tmp_path / "o.csv").is_file()
    assert main(["export", str(session), "--format", "sto", "--out", str(tmp_path / "sto"),
                 "--json"]) == 0
    o = json.loads(capsys.readouterr().out)
    assert {w["table"] for w in o["written"]} == {"forces", "angles"} and o["complete"]
    assert (tmp_path / "sto" / "muscle_forces.sto").is_file()
    assert (tmp_path / "sto" / "angles.sto").is_file()
    assert main(["export", str(session), "--format", "sto", "--out",
                 str(tmp_path / "x.sto")]) == 2
    assert "one .sto file holds one table" in capsys.readouterr().err
    assert main(["export", str(session), "--format", "sto", "--which", "forces",
                 "--out", str(tmp_path / "x.sto")]) == 0
    # sto's options given to a CSV export were silently ignored
    capsys.readouterr()
    assert main(["export", str(session), "--format", "csv", "--which", "forces",
                 "--out", str(tmp_path / "w.csv")]) == 2
    assert "--which: is an sto option" in capsys.readouterr().err
    assert not (tmp_path / "w.csv").exists()
    assert main(["export", str(tmp_path / "nope"), "--format", "csv"]) == 2
    assert "no such directory" in capsys.readouterr().err
    # a file name that is not the format's is refused, not made a directory
    assert main(["export", str(session), "--format", "sto", "--out",
                 str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "x.csv" in err and "directory" in err and not (tmp_path / "x.csv").exists()
    assert main(["export", str(session), "--format", "csv", "--out",
                 str(tmp_path / "y.sto")]) == 2
    assert "--format sto" in capsys.readouterr().err and not (tmp_path / "y.sto").exists()
    # a CSV export into an existing directory writes samples.csv there
    assert main(["export", str(session), "--format", "csv", "--out", str(tmp_path / "sto")]) == 0
    assert (tmp_path / "sto" / "samples.csv").is_file()
    # an export never replaces a file silently: --force does
    mine = tmp_path / "mine.csv"
    mine.write_text("my own data\n")
    for argv in (["--format", "csv", "--out", str(mine)],
                 ["--format", "sto", "--which", "forces", "--out", str(tmp_path / "x.sto")],
                 ["--format", "sto", "--out", str(tmp_path / "sto")]):
        assert main(["export", str(session), *argv]) == 2
        assert "exists already" in capsys.readouterr().err
    assert mine.read_text() == "my own data\n"
    assert main(["export", str(session), "--format", "csv", "--out", str(mine), "--force"]) == 0
    assert mine.read_text() != "my own data\n"


def test_an_out_path_ending_in_a_separator_is_a_directory_to_write_into(session, tmp_path,
                                                                         capsys):
    # 'export S --format csv --out newdir/' wrote a FILE named newdir
    out = str(tmp_path / "newdir") + "/"
    assert main(["export", str(session), "--format", "csv", "--out", out]) == 0
    said = capsys.readouterr().out
    assert (tmp_path / "newdir").is_dir() and (tmp_path / "newdir" / "samples.csv").is_file()
    assert f"wrote {tmp_path / 'newdir' / 'samples.csv'} (" in said
    # sto: a '.sto/' name is a directory too, with --which one table
    out = str(tmp_path / "tables.sto") + "/"
    assert main(["export", str(session), "--format", "sto", "--which", "angles",
                 "--out", out]) == 0
    assert (tmp_path / "tables.sto" / "angles.sto").is_file()
    capsys.readouterr()
    # the library functions alike
    n = export_csv(session, str(tmp_path / "lib") + "/")
    assert n > 0 and (tmp_path / "lib" / "samples.csv").is_file()
    export_sto(session, tmp_path / "lib", "forces")
    assert (tmp_path / "lib" / "muscle_forces.sto").is_file()


def _damaged_copy(session, dest, what):
    import shutil

    shutil.copytree(session, dest)
    if what in ("manifest.json", "samples.bin"):     # a directory in the file's place
        (dest / what).unlink()
        (dest / what).mkdir()
    elif what == "events":
        with open(dest / "events.jsonl", "ab") as f:
            f.write(b'garbage\n{"t_s": 1, "kind": "ok"}\n[1, 2]\n')
    elif what == "torn":        # a frame cut short after the intact ones (a kill -9)
        p = dest / "samples.bin"
        p.write_bytes(p.read_bytes() + p.read_bytes()[-200:-100])
    return dest


@pytest.mark.parametrize("what", ["manifest.json", "samples.bin"])
def test_cli_export_unreadable_session_file_is_one_line_error(session, tmp_path, capsys,
                                                              what):
    d = _damaged_copy(session, tmp_path / "bad", what)
    assert main(["export", str(d), "--format", "csv", "--out", str(tmp_path / "o.csv")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(d / what) in err and "directory" in err
    assert "Traceback" not in err and not (tmp_path / "o.csv").exists()


def test_cli_export_warns_of_torn_tail_and_garbage_events(session, tmp_path, capsys):
    d = _damaged_copy(session, tmp_path / "ev", "events")
    assert main(["export", str(d), "--format", "csv", "--out", str(tmp_path / "e.csv")]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("exoapp: warning:")
    assert "events.jsonl: 2 unreadable lines skipped" in err
    assert [e["kind"] for e in read_session(d).events][-1] == "ok"
    d = _damaged_copy(session, tmp_path / "torn", "torn")
    assert main(["export", str(d), "--format", "csv", "--out", str(tmp_path / "t.csv")]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "samples.bin torn or corrupt after row" in err
    # an intact, cleanly closed session: no warning
    assert main(["export", str(session), "--format", "csv", "--out",
                 str(tmp_path / "ok.csv")]) == 0
    assert capsys.readouterr().err == ""


def test_a_session_without_its_events_file_is_said_incomplete(session, tmp_path, capsys):
    """events.jsonl deleted: report and export said nothing (problems [], complete); the
    repetitions, the incomplete sets and the faults come from it."""
    import shutil

    d = tmp_path / "noev"
    shutil.copytree(session, d)
    (d / "events.jsonl").unlink()
    s = read_session(d)
    assert not s.complete and any("no events.jsonl" in p for p in s.problems)
    assert main(["export", str(d), "--format", "csv", "--out", str(tmp_path / "n.csv")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("exoapp: warning:") and "no events.jsonl" in err


@pytest.mark.parametrize("damage", ["deleted", "empty", "header only"])
def test_a_session_with_no_samples_is_an_error_not_empty_files(session, tmp_path, capsys,
                                                               damage):
    """No samples.bin, a 0-byte one or one with its header only: 'wrote ... (0 rows)',
    exit 0 (an analyst's script went on with empty files)."""
    import shutil

    from exoapp.session.samples import file_header

    d = tmp_path / "nos"
    shutil.copytree(session, d)
    sp = d / "samples.bin"
    cols = read_session(session).columns
    if damage == "deleted":
        sp.unlink()
    else:
        sp.write_bytes(b"" if damage == "empty" else file_header(cols))
    for fmt in ("csv", "sto"):
        out = tmp_path / f"o_{fmt}"
        assert main(["export", str(d), "--format", fmt, "--out", f"{out}/"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{sp}: no samples to export" in err, err
        assert not out.exists()


def test_track_only_of_a_session_that_never_tracked_is_an_error(tmp_path, capsys):
    from exoapp.session.codes import State

    d = tmp_path / "s"
    write_session(d, [SetSpec(1, "constant_200", "direct", 200.0, 4.0, [0.2, 0.3])])
    s = read_session(d)
    rows = s.data.copy()
    rows[:, s.index("state")] = float(int(State.WAIT_EMG))
    d2 = tmp_path / "never"
    rec = Recorder(d2, s.columns, {"protocol": {"name": "x"}})
    for r in rows:
        rec.append(r)
    rec.close("aborted")
    assert main(["export", str(d2), "--format", "csv", "--track-only",
                 "--out", str(tmp_path / "t.csv")]) == 2
    assert "no tracking samples" in capsys.readouterr().err
    assert not (tmp_path / "t.csv").exists()


def test_the_docs_list_every_safety_flags_code_as_the_recorder_writes_it():
    # safety_flags holds cause_code(cause) (was documented as a bitmask)
    import re
    from pathlib import Path

    from exoapp.control.safety import CAUSES, cause_code
    doc = " ".join((Path(__file__).resolve().parents[2] / "docs" / "recordings.md")
                   .read_text().split())
    listed = dict((c, int(n)) for c, n in re.findall(r"\b([a-z_]+) (\d+)[,;]", doc)
                  if c in CAUSES)
    assert listed == {c: cause_code(c) for c in CAUSES}
    assert f"{len(CAUSES) + 1}: a cause this version does not know" in doc


def test_a_failed_export_leaves_each_file_whole_or_untouched_and_says_what_it_wrote(
        session, tmp_path, capsys, monkeypatch):
    import os

    from exoapp.session import export as export_mod
    out = tmp_path / "half"
    out.mkdir()
    real_replace = os.replace

    def replace(src, dst):                # the second file cannot be written
        if str(dst).endswith("angles.sto"):
            raise OSError(30, "Read-only file system", str(dst))
        real_replace(src, dst)
    monkeypatch.setattr(export_mod.os, "replace", replace)
    assert main(["export", str(session), "--format", "sto", "--out", str(out),
                 "--force"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cannot write the export" in err, err
    assert "written before it: " in err and "muscle_forces.sto" in err, err
    assert sorted(p.name for p in out.iterdir()) == ["muscle_forces.sto"]   # no temporary
    monkeypatch.setattr(export_mod.os, "replace", real_replace)
    # a write that fails half way leaves the previous file as it was, and no temporary
    good = (out / "muscle_forces.sto").read_text()
    import numpy as np

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(np, "savetxt", full_disk)
    assert main(["export", str(session), "--format", "sto", "--which", "forces", "--out",
                 str(out), "--force"]) == 2
    err = capsys.readouterr().err
    assert "No space left" in err and "(nothing written)" in err
    assert (out / "muscle_forces.sto").read_text() == good
    assert sorted(p.name for p in out.iterdir()) == ["muscle_forces.sto"]


def test_an_export_through_a_link_or_to_a_pipe_writes_what_it_points_at(session, tmp_path):
    import os
    import stat
    import threading
    real = tmp_path / "real.csv"
    real.write_text("keep")
    os.chmod(real, 0o640)
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    rows = export_csv(session, link)
    assert link.is_symlink() and real.read_text().startswith("t_s,")
    assert stat.S_IMODE(real.stat().st_mode) == 0o640
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    got = []
    reader = threading.Thread(target=lambda: got.append(fifo.read_text()))
    reader.start()
    assert export_csv(session, fifo) == rows
    reader.join(10)
    assert got and got[0].startswith("t_s,") and stat.S_ISFIFO(fifo.stat().st_mode)


def test_an_export_that_cannot_be_written_names_the_file_asked_for(session, tmp_path, capsys):
    """It named its temporary twin ('.x.csv.18357.tmp') or gave a raw errno ('[Errno 17]
    File exists') for an sto export into an existing file."""
    bad = tmp_path / "nodir" / "x.csv"
    assert main(["export", str(session), "--format", "csv", "--out", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"exoapp: error: cannot write the export {bad}: No such file or "
                   f"directory (nothing written)"), err
    afile = tmp_path / "afile"
    afile.write_text("mine")
    assert main(["export", str(session), "--format", "sto", "--out", str(afile)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"--out {afile}: a file, not a directory" in err
    assert "Errno" not in err and afile.read_text() == "mine"
