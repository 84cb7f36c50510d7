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
                   help="report directory (default SESSION_OR_DIR/report)")
    p.add_argument("--pairs", default=None, metavar="A-B[,A-B]",
                   help="set pairs to t-test (default 1-5,1-3,3-5 as thesis Sec. 9.1)")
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
                               figures=not args.no_figures, pairs_label="--pairs")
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
    for s in summary["combined"]["sets"]:
        print(f"set {s['index']}: achieved {_f(s['force_achieved_mean_N'])} ± "
              f"{_f(s['force_achieved_sd_N'])} N (desired {_f(s['force_desired_mean_N'])}),"
              f" RMS error {_f(s['rms_error_pct'])}%, EMG {_f(s['emg_mean'])} ± "
              f"{_f(s['emg_sd'])}")
    for t in summary["combined"]["ttests"]:
        if t.get("p") is not None:
            print(f"sets {t['a']} vs {t['b']} ({t['measure']}): p = {t['p']:.3g}")
    for d in summary["combined"]["direct_indirect"]:
        print(f"direct/indirect ({d['profile']}): force spread ratio "
              f"{_f(d['force_spread_ratio'])}, EMG spread ratio {_f(d['emg_spread_ratio'])}")
    if not summary["combined"]["sets"]:
        print(f"exoapp: warning: no tracking samples in {args.path} (a session that never "
              f"tracked, or samples.bin empty or cut short): the report has no numbers",
              file=sys.stderr)
    print(f"report written to {out}")
    return 0


def _f(v) -> str:
    return "n/a" if v is None else f"{v:.3g}"
