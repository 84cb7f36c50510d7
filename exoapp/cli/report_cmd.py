"""``exoapp report SESSION_OR_DIR``: figures and statistics of sessions (thesis Ch. 9)."""

from __future__ import annotations

import sys

from exoapp.cli._common import print_json
from exoapp.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("report", help="figures and statistics of a session or a batch",
                       description="Per set: desired vs achieved target-muscle force and "
                                   "EMG over the range of motion, mean/SD, RMS error, "
                                   "one-tailed t-tests between sets, direct vs indirect "
                                   "spread. Writes report.md, summary.json and PNGs.")
    p.add_argument("path", metavar="SESSION_OR_DIR",
                   help="a session directory or a directory of session directories")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="report directory (default SESSION_OR_DIR/report; not a session "
                        "directory)")
    p.add_argument("--pairs", default=None, metavar="A-B[,A-B]",
                   help="set numbers to t-test (default: the thesis' Table 4 pairs 1-5, "
                        "1-3, 3-5 by profile table4_set1/3/5, else this protocol's sets "
                        "1-5, 1-3, 3-5 by position)")
    p.add_argument("--bins", type=int, default=15,
                   help="knee-angle bins over the range of motion (default 15)")
    p.add_argument("--welch", action="store_true",
                   help="Welch's t-test instead of Student's")
    p.add_argument("--no-figures", action="store_true", help="only report.md/summary.json")
    p.add_argument("--json", action="store_true", help="print summary.json to stdout")
    p.add_argument("--force", action="store_true",
                   help="write into --out even if it holds a report.md or summary.json "
                        "that is not an exoapp report's (a previous report is rewritten "
                        "without it)")
    p.set_defaults(func=_run)


def _is_exoapp_summary(path) -> bool:
    import json

    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(d, dict) and d.get("format") == "exoapp-report"


def check_report_dir(out_text: str, option: str, force: bool) -> None:
    """Refuse (unless ``force``) a report directory whose report.md or summary.json is
    not a previous exoapp report (one with exoapp's summary.json beside it): a user's own
    file of that name would be replaced."""
    from pathlib import Path

    out = Path(out_text)
    if out.exists() and not out.is_dir():
        raise InputError(f"{option} {out_text}: not a directory")
    if force or not out.is_dir():
        return
    summary, md = out / "summary.json", out / "report.md"
    if summary.exists() and _is_exoapp_summary(summary):
        return                                  # a previous exoapp report: rewritten
    mine = [f.name for f in (md, summary) if f.exists()]
    if mine:
        raise InputError(f"{option} {out_text}: holds {' and '.join(mine)} that is not an "
                         f"exoapp report (no exoapp summary.json beside it); give --force "
                         f"to overwrite, or another {option}")


def parse_pairs(text: str) -> list[tuple[int, int]]:
    pairs = []
    for item in (x.strip() for x in text.split(",")):
        if not item:
            continue
        try:
            a, b = (int(v) for v in item.split("-"))
        except ValueError:
            raise InputError(f"--pairs '{text}': expected set pairs like 1-5,1-3") from None
        pairs.append((a, b))
    if not pairs:
        raise InputError(f"--pairs '{text}': no pair given")
    return pairs


def _run(args) -> int:
    from exoapp.session.report import write_report

    if args.bins < 1:
        raise InputError(f"--bins {args.bins}: expected >= 1")
    from pathlib import Path

    check_report_dir(args.out if args.out is not None else str(Path(args.path) / "report"),
                     "--out", args.force)
    try:
        pairs = None if args.pairs is None else parse_pairs(args.pairs)
        summary = write_report(args.path, args.out, pairs=pairs,
                               bins=args.bins, equal_var=not args.welch,
                               figures=not args.no_figures, pairs_label="--pairs",
                               out_label="--out")
    except OSError as e:
        raise InputError(f"cannot write the report: {e}") from e
    for sess in summary["sessions"]:        # damage read past: said on stderr, not only
        if sess.get("problems"):            # inside report.md
            print(f"exoapp: warning: session {sess['directory']}: "
                  + "; ".join(sess["problems"]), file=sys.stderr)
    if args.json:
        print_json(summary)
        return 0
    out = args.out or f"{args.path}/report"
    from exoapp.session.outcome import outcome_text
    from exoapp.session.report_md import pair_label

    for sess in summary["sessions"]:
        if sess["outcome"] != "completed" or sess["sets_not_run"] or sess["faults"] \
                or sess.get("sets_without_samples"):
            print(f"session {sess['name']}: {outcome_text(sess)}")
    groups = summary["groups"]
    for g in groups:
        comb = g["combined"]
        if len(groups) > 1:
            print(f"protocol {g['protocol']} ({len(g['sessions'])} session(s)):")
        for s in comb["sets"]:
            print(f"set {s['index']} ({s['profile'] or 'profile n/a'}, {s['mode']}): achieved "
                  f"{_f(s['force_achieved_mean_N'])} ± {_f(s['force_achieved_sd_N'])} N "
                  f"(desired {_f(s['force_desired_mean_N'])}), RMS error "
                  f"{_f(s['rms_error_pct'])}%, EMG {_f(s['emg_mean'])} ± {_f(s['emg_sd'])}")
        for t in comb["ttests"]:
            if t.get("p") is not None:
                print(f"t-test {pair_label(t)} ({t['measure']}): p = {t['p']:.3g}")
        for d in comb["direct_indirect"]:
            print(f"direct/indirect ({d['profile']}): force spread ratio "
                  f"{_f(d['force_spread_ratio'])}, EMG spread ratio "
                  f"{_f(d['emg_spread_ratio'])}")
    if not any(g["combined"]["sets"] for g in groups):
        print(f"exoapp: warning: no tracking samples in {args.path} (a session that never "
              f"tracked, or samples.bin empty or cut short): the report has no numbers",
              file=sys.stderr)
    if len(groups) > 1:
        print(f"{len(summary['sessions'])} sessions of {len(groups)} different protocols: "
              f"reported (and pooled) per protocol")
    print("extension strokes only; the eccentric/flexion phase is not scored")
    print(f"report written to {out}")
    return 0


def _f(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"
