"""``exoapp export SESSION --format csv|sto``: a recorded session as CSV or OpenSim .sto."""

from __future__ import annotations

import sys
from pathlib import Path

from exoapp.cli._common import print_json
from exoapp.errors import InputError


def register(sub) -> None:
    p = sub.add_parser("export", help="export a recorded session as CSV or OpenSim .sto",
                       description="CSV: every recorded column. sto: OpenSim storage files "
                                   "of the muscle forces and/or the joint angles (rad).")
    p.add_argument("session", metavar="SESSION", help="session directory")
    p.add_argument("--format", choices=("csv", "sto"), required=True)
    p.add_argument("--out", metavar="PATH", default=None,
                   help="csv: the file, or a directory for samples.csv in it (an existing "
                        "one, or a path ending in '/', made; default SESSION/samples.csv); "
                        "sto: a directory (default SESSION) or, with --which "
                        "forces|angles, a .sto file")
    p.add_argument("--which", choices=("forces", "angles", "both"), default=None,
                   help="sto: muscle forces, joint angles or both (default both)")
    p.add_argument("--source", choices=("predicted", "true"), default=None,
                   help="sto: the controller model's predicted forces and estimated knee "
                        "angle (default) or the simulator's true ones")
    p.add_argument("--side", choices=("r", "l"), default=None,
                   help="sto: append _r/_l to the names (OpenSim gait2392 coordinates)")
    p.add_argument("--track-only", action="store_true",
                   help="only the tracking samples (state TRACK)")
    p.add_argument("--keep-nan", action="store_true",
                   help="sto: keep rows with NaN (OpenSim's legacy Storage misreads them)")
    p.add_argument("--force", action="store_true",
                   help="overwrite export files that exist already (else refused)")
    p.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from exoapp.session.export import track_mask
    from exoapp.session.samples import SAMPLES_FILE, read_session

    s = read_session(args.session)
    line = s.warning_line()
    # nothing to export is an error, not empty files and exit 0
    if len(s) == 0:
        raise InputError(f"{s.directory / SAMPLES_FILE}: no samples to export"
                         + (f" ({line})" if line else ""))
    if args.track_only and not track_mask(s).any():
        raise InputError(f"--track-only: {s.directory} has no tracking samples (the session "
                         f"never reached TRACK)")
    if line:
        print(f"exoapp: warning: {line} ({len(s)} rows exported)", file=sys.stderr)
    written: list[dict] = []
    try:
        _write(args, s, written)
    except OSError as e:   # each file is whole or untouched; say which ones were written
        done = f" (written before it: {', '.join(w['path'] for w in written)})" \
            if written else " (nothing written)"
        where = f" {e.filename}" if e.filename else ""
        raise InputError(f"cannot write the export{where}: {e.strerror or e}{done}") from e
    if args.json:
        print_json({"session": str(s.directory), "complete": s.complete,
                    "written": written})
    else:
        for w in written:
            print(f"wrote {w['path']} ({w['rows']} rows)")
    return 0


def _write(args, s, written: list[dict]) -> None:
    """Write the export, appending to ``written`` each file as it is complete."""
    from exoapp.session.export import (CSV_NAME, STO_NAMES, export_csv, export_sto,
                                       into_directory)

    out_suffix = Path(args.out).suffix.lower() if args.out else ""
    # a path ending in a separator or an existing directory: the files go into it (made)
    as_dir = args.out is None or into_directory(args.out)
    d = Path(args.out) if args.out else s.directory
    if args.format == "csv":
        given = [f"--{k}" for k in ("which", "source", "side") if getattr(args, k)]
        if given:       # sto's options: a CSV holds every column
            raise InputError(f"{', '.join(given)}: {'is an' if len(given) == 1 else 'are'} "
                             f"sto option{'s' if len(given) > 1 else ''} (a CSV export "
                             f"holds every column); use --format sto")
        out = d / CSV_NAME if as_dir else Path(args.out)
        if not as_dir and out_suffix == ".sto":
            raise InputError(f"--out {args.out}: a CSV export to a .sto name; use "
                             "--format sto, or a .csv name")
        _refuse_existing(args, [out])
        if as_dir:
            d.mkdir(parents=True, exist_ok=True)
        written.append({"path": str(out), "rows": export_csv(s, out,
                                                             track_only=args.track_only)})
    else:
        which = args.which or "both"
        kinds = ("forces", "angles") if which == "both" else (which,)
        as_dir = as_dir or out_suffix == ""
        if not as_dir and out_suffix != ".sto":
            raise InputError(f"--out {args.out}: an sto export writes .sto files; give a "
                             "directory, or a .sto file with --which forces|angles")
        if not as_dir:
            if len(kinds) != 1:
                raise InputError(f"--out {args.out}: one .sto file holds one table; give "
                                 "--which forces or --which angles, or a directory")
            targets = {kinds[0]: Path(args.out)}
            _refuse_existing(args, targets.values())
        else:
            if d.exists() and not d.is_dir():
                raise InputError(f"--out {args.out}: a file, not a directory: an sto "
                                 f"export writes its tables into a directory; give one, "
                                 f"or a .sto name with --which forces|angles")
            targets = {k: d / STO_NAMES[k] for k in kinds}
            _refuse_existing(args, targets.values())
            d.mkdir(parents=True, exist_ok=True)
        for k, path in targets.items():
            rows = export_sto(s, path, k, source=args.source or "predicted", side=args.side,
                              track_only=args.track_only, drop_nan=not args.keep_nan)
            written.append({"path": str(path), "rows": rows, "table": k})


def _refuse_existing(args, paths) -> None:
    """An export never replaces a file silently: one that exists needs --force."""
    if args.force:
        return
    for path in paths:
        if Path(path).exists():
            raise InputError(f"{path} exists already: give --force to overwrite it, or "
                             f"another --out")
