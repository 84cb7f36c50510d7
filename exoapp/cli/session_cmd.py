"""``exoapp session diagram``: the session state table, and its diagram as text.

Prints the transition table (trigger, source, dest, guards, actions) and the actuator
action of every state. ``--out FILE`` writes the diagram, its format chosen by the suffix:
``.md`` (mermaid in a Markdown fence, renders on GitHub), ``.mmd`` (raw mermaid
``stateDiagram-v2``) or ``.dot`` (Graphviz; ``dot -Tsvg FILE.dot``); a FILE that exists
already is refused unless ``--force``. Without ``--out`` the diagram follows the table on
stdout (``--format``, default mermaid).
"""

from __future__ import annotations

from pathlib import Path

from exoapp.cli._common import check_output_file
from exoapp.errors import InputError

_SUFFIX_FORMAT = {".md": "markdown", ".mmd": "mermaid", ".dot": "dot", ".gv": "dot"}


def register(sub) -> None:
    p = sub.add_parser("session", help="the session state machine: its state table and diagram")
    s = p.add_subparsers(dest="session_command", metavar="ACTION", required=True)
    d = s.add_parser("diagram", help="print the state table and write its diagram")
    d.add_argument("--out", metavar="FILE.md|.mmd|.dot", default=None,
                   help="write the diagram here (format from the suffix)")
    d.add_argument("--format", choices=("mermaid", "markdown", "dot"), default=None,
                   help="diagram format (default: from --out's suffix, else mermaid)")
    d.add_argument("--force", action="store_true",
                   help="overwrite --out if it exists already (else refused)")
    d.set_defaults(func=_diagram)


def _diagram(args) -> int:
    from exoapp.session.diagram import render, table_text

    fmt = args.format
    if args.out is not None and fmt is None:
        suffix = Path(args.out).suffix.lower()
        if suffix not in _SUFFIX_FORMAT:
            raise InputError(f"--out {args.out}: unknown suffix {suffix or '(none)'!r}; "
                             f"use .md, .mmd or .dot (or give --format)")
        fmt = _SUFFIX_FORMAT[suffix]
    check_output_file(args.out, "--out", overwrite=args.force)   # before the table prints
    text = render(fmt or "mermaid")
    print(table_text(), end="")
    if args.out is None:
        print()
        print(text, end="")
        return 0
    try:
        Path(args.out).write_text(text, encoding="utf-8")
    except OSError as e:
        raise InputError(f"--out {args.out}: cannot write: {e.strerror or e}") from e
    print(f"wrote {args.out} ({fmt})")
    return 0
