"""The session report: statistics of synthetic sessions with known numbers, figures, CLI."""

import json
import math

import numpy as np
import pytest
from scipy import stats

from exoapp.cli import main
from exoapp.errors import InputError
from exoapp.session.analysis import extract_sets
from exoapp.session.recorder import read_session
from exoapp.session.report import find_sessions, write_report
from tests.session.synth import N_EXT, SetSpec, thesis_like_sets, write_session


def _by_index(entries):
    return {e["index"]: e for e in entries}


def _test(entries, a, b, measure):
    (t,) = [e for e in entries if e["a"] == a and e["b"] == b and e["measure"] == measure]
    return t


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    root = tmp_path_factory.mktemp("single")
    specs = thesis_like_sets(np.random.default_rng(7))
    truth = write_session(root / "subject1", specs)
    summary = write_report(root / "subject1", root / "out")
    return root, specs, truth, summary


def test_selects_extending_tracking_samples(single):
    root, specs, truth, _ = single
    sets = {d.index: d for d in extract_sets(read_session(root / "subject1"))}
    assert sorted(sets) == [1, 3, 5, 10]
    for i, tr in truth.items():
        np.testing.assert_array_equal(sets[i].achieved, tr["achieved"])  # f_true used
        np.testing.assert_array_equal(sets[i].emg, tr["emg"])
        assert sets[i].achieved_source == "true"
    assert sets[10].mode == "indirect" and sets[3].profile == "constant_375"


def test_per_set_mean_sd_rms(single):
    _, specs, truth, summary = single
    sets = _by_index(summary["combined"]["sets"])
    assert summary["combined"] == {k: v for k, v in summary["sessions"][0].items()
                                   if k in summary["combined"]} | {"n_sessions": 1}
    for spec in specs:
        e, tr = sets[spec.index], truth[spec.index]
        n = len(spec.emg_rep) * N_EXT
        assert e["n_samples"] == n and e["n_reps"] == len(spec.emg_rep)
        assert e["force_desired_mean_N"] == pytest.approx(spec.desired)
        assert e["force_achieved_mean_N"] == pytest.approx(spec.desired)
        # alternating +-a about the desired: SD = a sqrt(n/(n-1)), RMS error = a
        assert e["force_achieved_sd_N"] == pytest.approx(spec.force_alt * math.sqrt(n / (n - 1)))
        assert e["rms_error_N"] == pytest.approx(spec.force_alt)
        assert e["rms_error_pct"] == pytest.approx(100 * spec.force_alt / spec.desired)
        assert e["emg_mean"] == pytest.approx(np.mean(spec.emg_rep))
        assert e["emg_sd"] == pytest.approx(np.std(tr["emg"], ddof=1))
        assert e["emg_rep_sd"] == pytest.approx(np.std(spec.emg_rep, ddof=1))
        c = e["curve"]
        assert len(c["angle_rad"]) == 15
        assert c["desired_N"] == pytest.approx([spec.desired] * 15)


def test_mean_curve_rms_leaves_out_scatter_not_bias(tmp_path):
    # achieved alternates +-8 N about desired + 3 N: per-sample RMS sqrt(8^2 + 3^2), the
    # binned mean curve keeps only the 3 N bias
    spec = SetSpec(1, "constant_200", "direct", 200.0, 8.0, [0.2, 0.3, 0.25, 0.3])
    write_session(tmp_path / "s", [spec])
    (d,) = extract_sets(read_session(tmp_path / "s"))
    d.achieved = d.achieved + 3.0
    from exoapp.session.analysis import set_stats
    e = set_stats(d, bins=10)
    assert e["rms_error_N"] == pytest.approx(math.hypot(8.0, 3.0))
    assert e["curve_rms_error_pct"] == pytest.approx(100 * 3.0 / 200.0)
    # |error| is 11 or 5 N, half the samples each: median between, p90 at 11 N
    err = np.abs(d.achieved - d.desired)
    assert e["abs_error_median_pct"] == pytest.approx(100 * np.median(err) / 200.0)
    assert e["abs_error_p90_pct"] == pytest.approx(100 * 11.0 / 200.0, rel=1e-6)


def test_error_median_and_p90_see_past_a_rare_large_error(tmp_path):
    # 2 % of the samples 100 N off, the rest exact: the RMS is 14 N, the median 0
    spec = SetSpec(1, "constant_200", "direct", 200.0, 0.0, [0.2, 0.3, 0.25, 0.3])
    write_session(tmp_path / "s", [spec])
    (d,) = extract_sets(read_session(tmp_path / "s"))
    k = np.arange(d.achieved.size) % 50 == 0
    d.achieved = np.where(k, d.desired + 100.0, d.desired)
    from exoapp.session.analysis import set_stats
    e = set_stats(d, bins=10)
    assert e["rms_error_N"] == pytest.approx(100.0 * np.sqrt(k.mean()))
    assert e["abs_error_median_pct"] == pytest.approx(0.0, abs=1e-9)
    assert e["abs_error_p90_pct"] == pytest.approx(0.0, abs=1e-9)


def test_only_samples_within_the_sets_range_of_motion(tmp_path):
    spec = SetSpec(1, "constant_200", "direct", 200.0, 1.0, [0.2, 0.3, 0.25])
    lo, hi = -1.4, -1.0          # the synthetic sweep covers -pi/2 .. -pi/4
    proto = {"name": "narrow", "range_rad": [lo, hi],
             "sets": [{"index": 0, "range_rad": [lo, hi]}]}
    truth = write_session(tmp_path / "s", [spec], protocol=proto)
    (d,) = extract_sets(read_session(tmp_path / "s"))
    inside = (truth[1]["angle"] >= lo) & (truth[1]["angle"] <= hi)
    assert 0 < d.angle.size == int(inside.sum()) < truth[1]["angle"].size
    assert d.angle.min() >= lo and d.angle.max() <= hi and d.range_rad == (lo, hi)
    (e,) = write_report(tmp_path / "s", tmp_path / "r", figures=False)["combined"]["sets"]
    assert e["curve"]["angle_rad"][0] > lo and e["curve"]["angle_rad"][-1] < hi


def test_one_tailed_t_tests_on_repetition_means(single):
    _, specs, _, summary = single
    emg = {s.index: np.array(s.emg_rep) for s in specs}
    tests = summary["combined"]["ttests"]
    for a, b in ((1, 5), (1, 3), (3, 5)):
        t = _test(tests, a, b, "emg")
        ref = stats.ttest_ind(emg[a], emg[b], alternative="less")   # lower force: lower EMG
        assert t["alternative"] == "less" and t["unit"] == "repetition"
        assert t["n_a"] == t["n_b"] == 10
        assert t["p"] == pytest.approx(ref.pvalue) and t["t"] == pytest.approx(ref.statistic)
        assert t["confidence"] == pytest.approx(1 - ref.pvalue)
        # Student's t by hand
        sp = math.sqrt((9 * emg[a].var(ddof=1) + 9 * emg[b].var(ddof=1)) / 18)
        t_hand = (emg[a].mean() - emg[b].mean()) / (sp * math.sqrt(2 / 10))
        assert t["t"] == pytest.approx(t_hand) and t["df"] == 18
        assert t["p"] == pytest.approx(stats.t.cdf(t_hand, 18))
        f = _test(tests, a, b, "force")
        assert f["mean_a"] < f["mean_b"] and f["p"] < 1e-10


def test_direct_vs_indirect_spread_ratio(single):
    _, specs, truth, summary = single
    (di,) = summary["combined"]["direct_indirect"]
    assert di["profile"] == "constant_375"
    assert di["direct_sets"] == [3] and di["indirect_sets"] == [10]
    assert di["force_spread_ratio"] == pytest.approx(2.0 / 10.0)      # +-2 N vs +-10 N
    ed, ei = np.std(truth[3]["emg"], ddof=1), np.std(truth[10]["emg"], ddof=1)
    assert di["emg_spread_ratio"] == pytest.approx(ed / ei)
    assert di["emg_sd_reduction_pct"] == pytest.approx(100 * (1 - ed / ei))
    assert di["force_sd_direct_N"] == pytest.approx(np.std(truth[3]["achieved"], ddof=1))


def test_files_written(single):
    root, _, _, summary = single
    out = root / "out"
    assert json.loads((out / "summary.json").read_text()) == summary
    md = (out / "report.md").read_text()
    assert "| 1 | constant_200 | direct | 10 |" in md
    assert "| set 1 (constant_200) vs set 5 (constant_550) | emg |" in md
    for name in ("force_by_set", "emg_by_angle", "emg_by_set", "direct_indirect"):
        p = out / f"{name}.png"
        assert p.is_file() and p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert f"{name}.png" in summary["figures"]


def test_sloped_profile_and_predicted_fallback(tmp_path):
    spec = SetSpec(7, "table4_set7", "direct", lambda s: 200 + 600 * s, 0.0, [0.3, 0.4, 0.5])
    write_session(tmp_path / "hw", [spec], true_forces=False, manifest_sets=False)
    (d,) = extract_sets(read_session(tmp_path / "hw"))
    assert d.achieved_source == "predicted" and d.profile is None
    s = write_report(tmp_path / "hw", tmp_path / "rep", figures=False)
    (e,) = s["combined"]["sets"]
    # predicted = desired + 1 N in the synthetic recording
    assert e["rms_error_N"] == pytest.approx(1.0)
    assert e["rms_error_pct"] == pytest.approx(100 / 500)
    assert e["curve"]["desired_N"][0] == pytest.approx(200 + 600 / 30, rel=0.05)
    assert all(t["p"] is None for t in s["combined"]["ttests"])  # sets 1, 3, 5 not run
    assert s["combined"]["direct_indirect"] == []


def test_batch_pools_subjects(tmp_path):
    rng = np.random.default_rng(3)
    specs = {f"subject{k}": thesis_like_sets(rng) for k in (1, 2, 3)}
    for name, sp in specs.items():
        write_session(tmp_path / name, sp)
    assert [p.name for p in find_sessions(tmp_path)] == ["subject1", "subject2", "subject3"]
    rc = main(["report", str(tmp_path), "--out", str(tmp_path / "rep"), "--json"])
    assert rc == 0
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())
    assert len(summary["sessions"]) == 3 and summary["combined"]["n_sessions"] == 3
    emg = {i: np.concatenate([[s.emg_rep for s in sp if s.index == i][0]
                              for sp in specs.values()]) for i in (1, 3, 5)}
    t = _test(summary["combined"]["ttests"], 1, 5, "emg")
    assert t["n_a"] == 30
    assert t["p"] == pytest.approx(stats.ttest_ind(emg[1], emg[5], alternative="less").pvalue)
    e1 = _by_index(summary["combined"]["sets"])[1]
    assert e1["n_reps"] == 30 and e1["emg_mean"] == pytest.approx(emg[1].mean())
    assert e1["rms_error_pct"] == pytest.approx(2.0)
    # each subject has its own numbers and figures; the pooled figures are *_all.png
    s2 = _by_index(summary["sessions"][1]["sets"])[1]
    assert s2["emg_mean"] == pytest.approx(np.mean(specs["subject2"][0].emg_rep))
    assert (tmp_path / "rep" / "subject2" / "emg_by_set.png").is_file()
    assert (tmp_path / "rep" / "emg_by_set_all.png").is_file()
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "All sessions (3)" in md
    pooled = md.split("## All sessions")[1].split("## Session")[0]
    assert "quadratic mean" in pooled and "count as independent samples" in pooled
    assert "quadratic mean" not in md.split("## Session")[1]      # one session's: not said


def test_model_perturbations_section_compares_perturbed_with_nominal(tmp_path, capsys):
    """Perturbed virtual subjects (manifest subject.perturbed) are pooled apart from the
    nominal ones and the report states how the error and the spread degrade."""
    rng = np.random.default_rng(5)
    nominal, perturbed = thesis_like_sets(rng), thesis_like_sets(rng)
    for spec in perturbed:
        spec.force_alt *= 3.0                       # three times the error under model error
    write_session(tmp_path / "P01", perturbed, subject={
        "name": "P01", "perturbed": True, "f_max_scale": {"rectus_femoris": 0.9, "vasti": 1.2},
        "moment_arm_scale": {"rectus_femoris": 1.02, "vasti.knee": 0.97}})
    write_session(tmp_path / "S01", nominal, subject={"name": "S01", "perturbed": False})
    summary = write_report(tmp_path, tmp_path / "rep")
    cmp = summary["perturbation"]
    assert cmp["n_perturbed"] == 1 and cmp["n_nominal"] == 1
    assert cmp["f_max_factors"] == [0.9, 1.2] and cmp["target_f_max_factors"] == [0.9, 0.9]
    assert cmp["moment_arm_factors"] == [0.97, 1.02]
    by_name = {s["name"]: _by_index(s["sets"]) for s in summary["sessions"]}
    for row in cmp["sets"]:
        i = row["index"]
        assert row["rms_error_pct_perturbed"] == pytest.approx(by_name["P01"][i]["rms_error_pct"])
        assert row["rms_error_pct_nominal"] == pytest.approx(by_name["S01"][i]["rms_error_pct"])
        if row["mode"] == "direct":
            assert row["rms_error_pct_perturbed"] == pytest.approx(
                3.0 * row["rms_error_pct_nominal"])
    (di,) = cmp["direct_indirect"]
    assert di["force_spread_ratio_perturbed"] > di["force_spread_ratio_nominal"]
    md = (tmp_path / "rep" / "report.md").read_text()
    assert "## Model perturbations" in md and "f_max x0.90-1.20" in md
    assert "perturbed and nominal subjects pooled" in md      # the mixed pool is labelled
    assert "Session P01 (perturbed model)" in md and "Session S01 (nominal model)" in md
    # perturbed sessions alone: the numbers, and how to get the comparison
    only = tmp_path / "only"
    write_session(only / "P01", perturbed, subject={"name": "P01", "perturbed": True})
    s2 = write_report(only, only / "rep")
    assert s2["perturbation"]["n_nominal"] == 0
    assert "--with-nominal" in (only / "rep" / "report.md").read_text()
    # no virtual subject or none perturbed: no section
    assert write_report(tmp_path / "S01", tmp_path / "rep1")["perturbation"] is None
    # a lone set: no thesis pair to test, and the report says so instead of an empty table
    write_session(tmp_path / "lone", [s for s in nominal if s.index == 3])
    write_report(tmp_path / "lone", tmp_path / "rep2")
    assert "(none: no pair of the thesis' sets" in (tmp_path / "rep2" / "report.md").read_text()


def test_report_errors(tmp_path, capsys):
    with pytest.raises(InputError, match="neither a session"):
        find_sessions(tmp_path)
    assert main(["report", str(tmp_path / "missing")]) == 2
    assert "no such directory" in capsys.readouterr().err
    assert main(["report", str(tmp_path), "--pairs", "1:5"]) == 2


def _one_set_session(directory):
    write_session(directory, [SetSpec(1, "constant_200", "direct", 200.0, 4.0, [0.2, 0.3])])
    return directory


@pytest.mark.parametrize("what", ["manifest.json", "samples.bin"])
def test_report_unreadable_session_file_is_one_line_error(tmp_path, capsys, what):
    d = _one_set_session(tmp_path / "s")
    (d / what).unlink()
    (d / what).mkdir()                            # a directory in the file's place
    for path in (d, tmp_path):                    # the session, and as part of a batch
        assert main(["report", str(path), "--no-figures"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(d / what) in err and "directory" in err
    assert not (d / "report").exists() and not (tmp_path / "report").exists()


def test_report_warns_on_stderr_of_torn_tail_and_garbage_events(tmp_path, capsys):
    d = _one_set_session(tmp_path / "s")
    rec = tmp_path / "rec"
    rec.mkdir()
    assert main(["report", str(d), "--out", str(rec), "--no-figures"]) == 0
    assert "warning" not in capsys.readouterr().err
    p = d / "samples.bin"
    p.write_bytes(p.read_bytes() + b"EXFR\x10\x00")           # a torn frame after the data
    with open(d / "events.jsonl", "ab") as f:
        f.write(b"garbage\n")
    assert main(["report", str(d), "--out", str(rec), "--no-figures"]) == 0
    err = capsys.readouterr().err
    (line,) = [ln for ln in err.splitlines() if "warning" in ln]
    assert "samples.bin torn or corrupt" in line and "events.jsonl: 1 unreadable line" in line
    summary = json.loads((rec / "summary.json").read_text())
    assert summary["combined"]["sets"]                          # the data before still used
    assert "samples.bin torn" in (rec / "report.md").read_text()


def test_report_never_replaces_a_users_own_report_md(tmp_path, capsys):
    """--out DIR with a report.md that is not exoapp's (no exoapp summary.json beside it)
    was silently replaced; refused unless --force. A previous exoapp report is rewritten."""
    d = _one_set_session(tmp_path / "s")
    mine = tmp_path / "notes"
    mine.mkdir()
    (mine / "report.md").write_text("my own report\n")
    assert main(["report", str(d), "--out", str(mine), "--no-figures"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and f"--out {mine}" in err
    assert "report.md" in err and "--force" in err
    assert sorted(p.name for p in mine.iterdir()) == ["report.md"]
    assert (mine / "report.md").read_text() == "my own report\n"
    (mine / "summary.json").write_text('{"mine": true}')       # not an exoapp summary
    assert main(["report", str(d), "--out", str(mine), "--no-figures"]) == 2
    capsys.readouterr()
    assert main(["report", str(d), "--out", str(mine), "--no-figures", "--force"]) == 0
    assert (mine / "report.md").read_text() != "my own report\n"
    assert json.loads((mine / "summary.json").read_text())["format"] == "exoapp-report"
    # re-running a report over a previous exoapp report is normal: no --force needed
    assert main(["report", str(d), "--out", str(mine), "--no-figures"]) == 0
    assert main(["report", str(d), "--no-figures"]) == 0
    assert main(["report", str(d), "--no-figures"]) == 0


@pytest.mark.parametrize("pairs, words", [
    ("1-9", "--pairs 1-9: set 9 has no tracking samples in"),    # was silently ignored
    ("1-1", "--pairs 1-1: a set compared with itself"),   # was tested against itself
    ("2-1,3-3", "--pairs 3-3"),
])
def test_report_refuses_pairs_of_sets_that_did_not_run(pairs, words, tmp_path, capsys):
    d = tmp_path / "s"
    write_session(d, [SetSpec(1, "constant_200", "direct", 200.0, 4.0, [0.2, 0.3]),
                      SetSpec(2, "constant_200", "direct", 200.0, 4.0, [0.2, 0.3])])
    assert main(["report", str(d), "--pairs", pairs, "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err and not (d / "report").exists()
    assert main(["report", str(d), "--pairs", "2-1", "--no-figures"]) == 0
    assert "t-test set 2 (constant_200) vs set 1 (constant_200)" in capsys.readouterr().out


def test_an_interrupted_report_leaves_no_half_written_new_folder(single, tmp_path,
                                                                  monkeypatch):
    """Ctrl-C while the figures were drawn left an empty or partial report folder."""
    from exoapp.session import report

    root, *_ = single

    def interrupted(*a, **k):
        raise KeyboardInterrupt
    monkeypatch.setattr(report, "draw_figures", interrupted)
    out = tmp_path / "new_report"
    with pytest.raises(KeyboardInterrupt):
        write_report(root / "subject1", out)
    assert not out.exists()
    kept = tmp_path / "existing"                 # a folder the user had: kept
    kept.mkdir()
    with pytest.raises(KeyboardInterrupt):
        write_report(root / "subject1", kept)
    assert kept.is_dir()


def test_a_sets_own_label_is_in_the_report_and_a_default_one_is_not(tmp_path):
    """A physiologist's ``label = "heavier plateau"`` was only in the manifest."""
    specs = [SetSpec(1, "constant_200", "direct", 200.0, 4.0, [0.2, 0.3]),
             SetSpec(2, "constant_200", "direct", 300.0, 4.0, [0.2, 0.3])]
    planned = [{"index": 1, "profile": "constant_200", "mode": "direct",
                "label": "set 1: constant_200 (direct)", "label_given": False},
               {"index": 2, "profile": "constant_200", "mode": "direct",
                "label": "heavier | plateau", "label_given": True}]
    write_session(tmp_path / "s", specs, planned=planned)
    summary = write_report(tmp_path / "s", tmp_path / "out", figures=False)
    sets = _by_index(summary["combined"]["sets"])
    assert sets[1]["label"] is None and sets[2]["label"] == "heavier | plateau"
    md = (tmp_path / "out" / "report.md").read_text()
    # a '|' in the label stays in its cell
    assert "| 2: heavier \\| plateau | constant_200 |" in md and "| 1 | constant_200 |" in md


def test_which_labels_are_the_protocols_own():
    from exoapp.session.protocol_spec import custom_label

    # one the protocol gave is shown even in the default's form; the default never
    assert custom_label("set 1: warm-up (direct)", True) == "set 1: warm-up (direct)"
    assert custom_label("set 1: table4_set1 (direct)", False) == ""
    # a manifest from before label_given: a label of the default's form is the default
    assert custom_label("set 1: table4_set1 (direct)", None) == ""
    assert custom_label("heavier plateau", None) == "heavier plateau"


def _biased_session(directory, bias_N: float, mode: str = "direct", index: int = 1):
    # achieved = 200 N + bias +- 8 N (alternating): its own mean is 200 + bias
    spec = SetSpec(index, "constant_200", mode, 200.0, 8.0, [0.2, 0.3, 0.25, 0.3])
    write_session(directory, [spec])
    (d,) = extract_sets(read_session(directory))
    d.achieved = d.achieved + bias_N
    return d


def test_pooled_subjects_opposite_biases_do_not_cancel_in_the_curve_error(tmp_path):
    # two subjects 20 N above and below the desired force: the curve averaged over them
    # is exact, but neither subject's is; the pooled curve error is theirs (20 N = 10 %)
    from exoapp.session.analysis import SetData, set_stats
    a = _biased_session(tmp_path / "a", +20.0)
    b = _biased_session(tmp_path / "b", -20.0)
    pooled = SetData.pool([a, b])
    e = set_stats(pooled, bins=10)
    assert e["curve_rms_error_pct"] == pytest.approx(10.0)
    assert set_stats(a, bins=10)["curve_rms_error_pct"] == pytest.approx(10.0)
    # the per-sample error sees every sample anyway
    assert e["rms_error_N"] == pytest.approx(math.hypot(20.0, 8.0))
    # a pooled set pooled again keeps its sessions apart
    c = _biased_session(tmp_path / "c", +20.0)
    assert set_stats(SetData.pool([pooled, c]), bins=10)["curve_rms_error_pct"] == \
        pytest.approx(10.0)


def test_pooled_spread_is_within_each_subject_not_about_the_grand_mean(tmp_path):
    # direct: two subjects +-20 N off, each steady to +-8 N; indirect: +-30 N about the
    # desired force in both. Within subjects the direct spread is 8 N (ratio 8/30); about
    # one grand mean it would be hypot(20, 8) N and say direct control is the less steady
    from exoapp.session.analysis import SetData, direct_indirect, set_stats
    dirs = [_biased_session(tmp_path / n, bias) for n, bias in (("a", 20.0), ("b", -20.0))]
    inds = []
    for n in ("ai", "bi"):
        spec = SetSpec(2, "constant_200", "indirect", 200.0, 30.0, [0.2, 0.3, 0.25, 0.3])
        write_session(tmp_path / n, [spec])
        inds.append(extract_sets(read_session(tmp_path / n))[0])
    sets = [SetData.pool(dirs), SetData.pool(inds)]
    (di,) = direct_indirect(sets, [set_stats(s) for s in sets])
    n = dirs[0].achieved.size
    assert di["force_sd_direct_N"] == pytest.approx(8.0 * math.sqrt(n / (n - 1)), rel=1e-6)
    assert di["force_spread_ratio"] == pytest.approx(8.0 / 30.0, rel=1e-3)
    # one session alone: the SD about its mean, as before
    (one,) = direct_indirect([dirs[0], inds[0]], [set_stats(dirs[0]), set_stats(inds[0])])
    assert one["force_sd_direct_N"] == pytest.approx(np.std(dirs[0].achieved, ddof=1))


def test_two_sets_of_one_session_share_its_mean_in_the_spread(tmp_path):
    # one protocol running the profile twice in direct mode: the spread is about the
    # session's mean over both (as before pooling was made per session), not per set
    from exoapp.session.analysis import _spread
    a = _biased_session(tmp_path / "s1", +20.0, index=1)
    b = _biased_session(tmp_path / "s1b", -20.0, index=2)
    b.origins = a.origins                      # the same session's two sets
    both = np.concatenate([a.achieved, b.achieved])
    assert _spread([a, b], "achieved") == pytest.approx(np.std(both, ddof=1))
    b.origins = ("elsewhere",)                 # two sessions: each about its own mean
    assert _spread([a, b], "achieved") < 9.0
