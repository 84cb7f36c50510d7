"""The report over sessions of different protocols, how sessions ended, which t-test pairs,
stale figures and where a report may go (a first user's findings)."""

import json

import numpy as np
import pytest
from scipy import stats

from exoapp.cli import main
from exoapp.session.analysis import SetData, extract_sets
from exoapp.session.recorder import read_session
from exoapp.session.report import write_report
from exoapp.session.report_md import SCORED
from tests.session.synth import SetSpec, write_session


def _noise(rng, center, n=6):
    return list(center + 0.04 * rng.standard_normal(n))


def _by_index(entries):
    return {e["index"]: e for e in entries}


def test_sessions_of_different_protocols_are_not_pooled_together(tmp_path, capsys):
    """Set 2 is table4_set3 (375 N) in one protocol and example_eccentric (277 N) in the
    other: pooled by position they were one set-2 entry of both, labelled with the first
    one's profile, and its direct/indirect pair was lost."""
    rng = np.random.default_rng(11)

    def table4():       # set 2 = table4_set3 and its indirect repeat as set 3
        return [SetSpec(1, "table4_set1", "direct", 200.0, 4.0, _noise(rng, 0.2)),
                SetSpec(2, "table4_set3", "direct", 375.0, 3.0, _noise(rng, 0.3)),
                SetSpec(3, "table4_set3", "indirect", 375.0, 9.0, _noise(rng, 0.3))]

    demo = [SetSpec(1, "table4_set1", "direct", 200.0, 4.0, _noise(rng, 0.2)),
            SetSpec(2, "example_eccentric", "direct", 277.0, 6.0, _noise(rng, 0.25),
                    extra={"parameters": {"base_N": 300.0}})]
    t4 = [table4(), table4()]
    write_session(tmp_path / "a1", t4[0], protocol={"name": "thesis_table4"})
    write_session(tmp_path / "a2", t4[1], protocol={"name": "thesis_table4"})
    write_session(tmp_path / "b1", demo, protocol={"name": "quick_demo"})
    summary = write_report(tmp_path, tmp_path / "rep", figures=False)
    assert summary["combined"] is None                   # no pool of the two protocols
    groups = {g["protocol"]: g for g in summary["groups"]}
    assert sorted(groups) == ["quick_demo", "thesis_table4"]
    assert groups["thesis_table4"]["sessions"] == ["a1", "a2"]
    t4c, dc = groups["thesis_table4"]["combined"], groups["quick_demo"]["combined"]
    s2 = _by_index(t4c["sets"])[2]
    assert s2["profile"] == "table4_set3" and s2["force_desired_mean_N"] == pytest.approx(375)
    assert s2["n_reps"] == 12                            # both table4 sessions, only them
    e2 = _by_index(dc["sets"])[2]
    assert e2["profile"] == "example_eccentric" and e2["n_reps"] == 6
    assert e2["force_desired_mean_N"] == pytest.approx(277)
    assert e2["parameters"] == {"base_N": 300.0}
    (di,) = t4c["direct_indirect"]
    assert di["profile"] == "table4_set3" and di["direct_sets"] == [2] \
        and di["indirect_sets"] == [3]
    assert di["force_spread_ratio"] == pytest.approx(3.0 / 9.0)
    assert [s["protocol"] for s in summary["sessions"]] == ["thesis_table4"] * 2 + ["quick_demo"]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "of 2 different protocols" in md
    assert "## All sessions of thesis_table4 (2)" in md
    assert "All sessions of quick_demo" not in md        # one session: its own section
    assert "Direct vs indirect: no profile" not in md.split("## Session a1")[0]
    # the CLI says so too, per protocol
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "rep2"),
                 "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "protocol quick_demo (1 session(s)):" in out
    assert "3 sessions of 2 different protocols" in out


def test_pooling_joins_only_the_same_set(tmp_path):
    rng = np.random.default_rng(2)
    write_session(tmp_path / "a", [SetSpec(2, "table4_set3", "direct", 375.0, 1.0,
                                           _noise(rng, 0.3))])
    write_session(tmp_path / "b", [SetSpec(2, "example_eccentric", "direct", 277.0, 1.0,
                                           _noise(rng, 0.3))])
    write_session(tmp_path / "c", [SetSpec(2, "example_eccentric", "direct", 277.0, 1.0,
                                           _noise(rng, 0.3),
                                           extra={"parameters": {"base_N": 250.0}})])
    sets = [extract_sets(read_session(tmp_path / n)) for n in "abc"]
    pooled = SetData.pool_sessions(sets)
    got = sorted((d.index, d.profile, json.dumps(d.parameters)) for d in pooled)
    assert got == [(2, "example_eccentric", '{"base_N": 250.0}'),
                   (2, "example_eccentric", "{}"), (2, "table4_set3", "{}")]
    with pytest.raises(ValueError, match="not the same set"):
        SetData.pool([sets[0][0], sets[1][0]])
    assert len(SetData.pool_sessions([sets[0], sets[0]])) == 1


def test_a_faulted_session_says_so_in_the_report(tmp_path, capsys):
    """A real run that faults (the EMG is lost before the first stroke): report.md showed
    only '(no tracking samples)' and summary.json had no outcome or fault."""
    from exoapp.session.protocol import load_protocol
    from tests.session.quick import run_with_emg_lost

    p = load_protocol("quick_demo")
    res = run_with_emg_lost(p, tmp_path)
    assert res.outcome == "fault"
    assert main(["report", res.directory, "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "outcome FAULT" in out and "sets 1-2 not run" in out
    rep = tmp_path / res.directory / "report"
    (s,) = json.loads((rep / "summary.json").read_text())["sessions"]
    assert s["outcome"] == "fault" and s["sets_not_run"] == [1, 2]
    (f,) = s["faults"]
    assert f["cause"] == "emg" and "NaN" in f["message"]
    md = (rep / "report.md").read_text()
    section = md.split("## Session ")[1]
    assert "Outcome FAULT (a safety fault stopped it); fault emg at" in section
    assert "sets 1-2 not run (of 2 planned)" in section


def test_an_interrupted_session_lists_the_sets_never_run(tmp_path):
    rng = np.random.default_rng(4)
    planned = [{"index": k, "profile": f"table4_set{k}", "mode": "direct", "parameters": {},
                "repetitions": 10} for k in range(1, 10)]
    planned.append({"index": 10, "profile": "table4_set3", "mode": "indirect",
                    "parameters": {}, "repetitions": 10})
    write_session(tmp_path / "s", [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                           _noise(rng, 0.2))],
                  outcome="interrupted", planned=planned,
                  faults=[{"cause": "signal", "reason": "signal: SIGINT: loop stopped"}])
    summary = write_report(tmp_path / "s", tmp_path / "rep", figures=False)
    (s,) = summary["sessions"]
    assert s["outcome"] == "interrupted" and s["sets_planned"] == list(range(1, 11))
    assert s["sets_not_run"] == list(range(2, 11))
    assert s["faults"] == [{"cause": "signal", "message": "signal: SIGINT: loop stopped"}]
    md = (tmp_path / "rep" / "report.md").read_text()
    top = md.split("## ")[0]
    assert "outcome interrupted (Ctrl-C, a signal or the loss of its console stopped it)" in top
    assert "sets 2-10 not run (of 10 planned)" in top
    # a completed session says that it completed, and nothing more
    write_session(tmp_path / "ok", [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                            _noise(rng, 0.2))])
    write_report(tmp_path / "ok", tmp_path / "rep_ok", figures=False)
    md = (tmp_path / "rep_ok" / "report.md").read_text()
    assert "200 samples, outcome completed" in md or ", outcome completed" in md
    assert "not run" not in md


def test_thesis_pairs_are_found_by_profile_not_position(tmp_path):
    """A protocol ordering table4_set1, table4_set3, table4_set5 (and an indirect
    table4_set3): the report's '1 vs 3' compared table4_set1 with table4_set5."""
    rng = np.random.default_rng(9)
    specs = [SetSpec(1, "table4_set1", "direct", 200.0, 2.0, _noise(rng, 0.2)),
             SetSpec(2, "table4_set3", "direct", 375.0, 2.0, _noise(rng, 0.27)),
             SetSpec(3, "table4_set5", "direct", 550.0, 2.0, _noise(rng, 0.31)),
             SetSpec(4, "table4_set3", "indirect", 375.0, 8.0, _noise(rng, 0.27))]
    write_session(tmp_path / "s", specs)
    summary = write_report(tmp_path / "s", tmp_path / "rep", figures=False)
    comb = summary["combined"]
    assert comb["pairs_basis"] == "thesis_profiles"
    emg = [t for t in comb["ttests"] if t["measure"] == "emg"]
    assert [(t["a"], t["b"], t["thesis_pair"]) for t in emg] == [
        (1, 3, [1, 5]), (1, 2, [1, 3]), (2, 3, [3, 5])]
    assert [(t["profile_a"], t["profile_b"]) for t in emg] == [
        ("table4_set1", "table4_set5"), ("table4_set1", "table4_set3"),
        ("table4_set3", "table4_set5")]
    ref = stats.ttest_ind(specs[0].emg_rep, specs[1].emg_rep, alternative="less")
    assert emg[1]["p"] == pytest.approx(ref.pvalue)          # table4_set1 vs table4_set3
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "| set 1 (table4_set1) vs set 2 (table4_set3) = Table 4 1 vs 3 | emg |" in md
    assert "found by profile" in md
    # other profiles: the defaults by position, and the report says so
    other = [SetSpec(k, f"constant_{k}", "direct", 100.0 * k, 2.0, _noise(rng, 0.1 * k))
             for k in (1, 3, 5)]
    write_session(tmp_path / "o", other)
    s2 = write_report(tmp_path / "o", tmp_path / "rep_o", figures=False)
    assert s2["combined"]["pairs_basis"] == "position"
    assert {(t["a"], t["b"]) for t in s2["combined"]["ttests"]} == {(1, 5), (1, 3), (3, 5)}
    md = (tmp_path / "rep_o" / "report.md").read_text()
    assert "by position" in md and "| set 1 (constant_1) vs set 5 (constant_5) | emg |" in md


def test_every_set_table_says_only_extension_is_scored(tmp_path):
    rng = np.random.default_rng(1)
    for name in ("a", "b"):
        write_session(tmp_path / name, [SetSpec(1, "example_eccentric", "direct", 300.0,
                                                2.0, _noise(rng, 0.2))])
    write_report(tmp_path, tmp_path / "rep", figures=False)
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "the eccentric/flexion phase is not scored" in SCORED
    tables = md.count("| set | profile | mode |")
    assert tables == 3                                  # all sessions, a, b
    for part in md.split("\n## ")[1:]:
        assert part.index(SCORED) < part.index("| set | profile | mode |")


def test_no_figures_removes_the_previous_reports_figures_only(tmp_path, capsys):
    rng = np.random.default_rng(6)
    for name in ("S01", "S02"):
        write_session(tmp_path / name, [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                                _noise(rng, 0.2))])
    out = tmp_path / "rep"
    assert main(["report", str(tmp_path), "--out", str(out)]) == 0
    old = json.loads((out / "summary.json").read_text())["figures"]
    assert "S01/force_by_set.png" in old and "force_by_set_all.png" in old
    (out / "mine.png").write_bytes(b"my own figure")           # not the report's
    (out / "S01" / "notes.txt").write_text("mine")
    assert main(["report", str(tmp_path), "--out", str(out), "--no-figures"]) == 0
    capsys.readouterr()
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    assert left == ["S01", "S01/notes.txt", "mine.png", "report.md", "summary.json"]
    assert json.loads((out / "summary.json").read_text())["figures"] == []
    # a summary.json naming a file outside the report directory: that file is kept
    outside = tmp_path / "keep.png"
    outside.write_bytes(b"x")
    s = json.loads((out / "summary.json").read_text())
    s["figures"] = ["../keep.png", "mine.png.txt"]
    (out / "summary.json").write_text(json.dumps(s))
    assert main(["report", str(tmp_path), "--out", str(out), "--no-figures"]) == 0
    assert outside.exists() and (out / "mine.png").exists()


def test_report_refuses_to_write_into_a_session_directory(tmp_path, capsys):
    rng = np.random.default_rng(8)
    for name in ("S01", "S02"):
        write_session(tmp_path / name, [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                                _noise(rng, 0.2))])
    before = sorted(p.name for p in (tmp_path / "S02").iterdir())
    for src in (tmp_path / "S01", tmp_path, tmp_path / "S02"):
        assert main(["report", str(src), "--out", str(tmp_path / "S02"),
                     "--no-figures"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"--out {tmp_path / 'S02'}" in err
        assert "a session directory is data" in err
    assert sorted(p.name for p in (tmp_path / "S02").iterdir()) == before
    assert not (tmp_path / "report").exists() and not (tmp_path / "S01" / "report").exists()
    assert main(["report", str(tmp_path / "S01"), "--no-figures"]) == 0   # the default
    assert (tmp_path / "S01" / "report" / "report.md").is_file()


def test_a_recording_cut_short_says_its_sets_ran_not_that_they_did_not(tmp_path, capsys):
    """samples.bin cut to its first part (its events intact): the report said 'set 2 not
    run' and blamed the left-out repetition on a missing 'rep_done'; the events have set 2
    tracking and every repetition done."""
    import shutil

    from exoapp.session.protocol import load_protocol
    from exoapp.session.run import run_session

    res = run_session(load_protocol("quick_demo"), out_dir=tmp_path / "run", seed=2)
    assert res.outcome == "completed"
    cut = tmp_path / "cut"
    shutil.copytree(res.directory, cut)
    sp = cut / "samples.bin"
    sp.write_bytes(sp.read_bytes()[:int(0.3 * sp.stat().st_size)])
    summary = write_report(cut, tmp_path / "rep", figures=False)
    (s,) = summary["sessions"]
    assert s["sets_not_run"] == [] and s["sets_without_samples"] == [2]
    assert s["sets_incomplete"] == []            # the events count both sets' repetitions
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "set 2 ran but its tracking samples are not in the recording (cut short)" in md
    assert "not run" not in md and "no 'rep_done' on record" not in md
    assert main(["report", str(cut), "--no-figures", "--out", str(tmp_path / "r2")]) == 0
    assert "set 2 ran but its tracking samples" in capsys.readouterr().out


@pytest.mark.parametrize("key, value, words", [
    ("sets", "oops", "key 'sets' is not a list of sets with an 'index' ('oops')"),
    ("sets", [{"profile": "table4_set1"}], "key 'sets' is not a list of sets"),
    ("protocol", None, None), ("protocol", [1, 2], "key 'protocol' is not a table ([1, 2])")])
def test_a_malformed_manifest_key_the_report_reads_is_warned_of(tmp_path, capsys, key,
                                                                value, words):
    """"sets": "oops" was ignored without a word: every set 'profile n/a', the t-tests
    chosen by position instead of by profile."""
    d = tmp_path / "s"
    write_session(d, [SetSpec(1, "table4_set1", "direct", 200.0, 2.0, [0.2, 0.3])])
    m = json.loads((d / "manifest.json").read_text())
    m[key] = value
    (d / "manifest.json").write_text(json.dumps(m))
    s = read_session(d)
    assert main(["report", str(d), "--no-figures"]) == 0
    err = capsys.readouterr().err
    if words is None:               # absent is not malformed (null: not written)
        assert not any(key in p for p in s.problems) and "warning" not in err
    else:
        assert any(words in p for p in s.problems), s.problems
        assert words in err and err.count("\n") == 1


def test_a_session_still_being_recorded_is_not_called_killed(tmp_path):
    # a report made mid-run said "the process was killed or crashed ... sets 8-10 not
    # run" of a session that went on to complete
    rng = np.random.default_rng(5)
    planned = [{"index": k, "profile": f"table4_set{k}", "mode": "direct", "parameters": {},
                "repetitions": 10} for k in (1, 2, 3)]
    write_session(tmp_path / "s", [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                           _noise(rng, 0.2))],
                  outcome="running", planned=planned)
    mf = tmp_path / "s" / "manifest.json"      # as the recorder leaves it while it runs
    mf.write_text(json.dumps(dict(json.loads(mf.read_text()), ended_cleanly=False)))
    summary = write_report(tmp_path / "s", tmp_path / "rep", figures=False)
    (s,) = summary["sessions"]
    assert s["outcome"] == "running" and not s["ended_cleanly"]
    top = (tmp_path / "rep" / "report.md").read_text().split("## ")[0]
    assert "not ended: still recording, or the process was killed or crashed" in top
    assert "sets 2-3 not run (yet) (of 3 planned)" in top


def test_figure_links_work_for_session_folders_with_spaces_and_brackets(tmp_path):
    # "![..](sess ion/force_by_set.png)" is no link in markdown: nothing was shown
    from urllib.parse import unquote

    from markdown_it import MarkdownIt
    rng = np.random.default_rng(6)
    batch = tmp_path / "sp batch"
    for name in ("sess ion ü (1)", "other [2]"):
        write_session(batch / name, [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                             _noise(rng, 0.2))])
    rep = tmp_path / "rep"
    summary = write_report(batch, rep, figures=True)
    assert any(" " in f for f in summary["figures"])
    html = MarkdownIt().render((rep / "report.md").read_text())
    import re
    srcs = re.findall(r'<img src="([^"]+)"', html)
    assert len(srcs) == len(summary["figures"])
    for src in srcs:
        assert (rep / unquote(src)).is_file(), src


def test_an_interrupted_rewrite_leaves_the_previous_report_whole(tmp_path, monkeypatch):
    """Ctrl-C while the new report was drawn: the old report's figures were already
    deleted and its report.md pointed at missing files. Now the new report is staged and
    swapped in only when whole."""
    import hashlib

    from exoapp.session import report as report_mod

    rng = np.random.default_rng(8)
    for name in ("S01", "S02"):
        write_session(tmp_path / name, [SetSpec(1, "table4_set1", "direct", 200.0, 2.0,
                                                _noise(rng, 0.2))])
    out = tmp_path / "rep"
    write_report(tmp_path, out)

    def snapshot():
        return {str(p.relative_to(out)): hashlib.md5(p.read_bytes()).hexdigest()
                for p in out.rglob("*") if p.is_file()}

    before = snapshot()
    assert "force_by_set_all.png" in before and "S02/force_by_set.png" in before
    real, calls = report_mod.draw_figures, []

    def interrupted(*a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(report_mod, "draw_figures", interrupted)
    with pytest.raises(KeyboardInterrupt):
        write_report(tmp_path, out)
    assert snapshot() == before                        # every file as it was
    assert sorted(p.name for p in out.iterdir()) == sorted(
        {k.split("/")[0] for k in before})             # no staging folder left
    monkeypatch.setattr(report_mod, "draw_figures", real)
    write_report(tmp_path, out)                        # and the next run replaces it
    assert set(snapshot()) == set(before)
