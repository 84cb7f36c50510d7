"""Every ``exoapp ...`` command line the documentation shows (README.md, docs/*.md: ``$
exoapp ...`` lines of console blocks and inline code spans) parses with the real argparse
parser. A literal command line must parse (a fragment naming a command may leave out its
required arguments); a synopsis (``[--opt X]``, ``a | b``, ``...``) must name options the
command has."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from exoapp.cli import build_parser

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]
#: a synopsis, not a literal command line: [optional], a | b, ..., or a PLACEHOLDER
_SYNOPSIS = re.compile(r"[\[\]|]|\.\.\.|(^|\s)[A-Z][A-Z0-9_]*(\s|$)")


def command_lines(path: Path) -> list[tuple[str, str]]:
    """(where, command line) of every ``exoapp ...`` the file shows."""
    out, fence = [], False
    for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = line.strip()
        if s.startswith("```"):
            fence = not fence
            continue
        where = f"{path.name}:{n}"
        if fence:
            if s.startswith("$ exoapp "):
                out.append((where, s[2:]))
            continue
        out += [(where, m.group(1)) for m in re.finditer(r"`(exoapp [^`]+)`", line)]
    return out


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def _options(parser: argparse.ArgumentParser) -> set[str]:
    """Every option string of ``parser`` and of the commands below it."""
    opts = {o for a in parser._actions for o in a.option_strings}
    for sub in _subparsers(parser).values():
        opts |= _options(sub)
    return opts


class _Refused(Exception):
    pass


def problem(parser: argparse.ArgumentParser, line: str) -> str | None:
    """Why ``line`` does not parse (None: it does)."""
    text = line.replace("\\|", "|")
    if _SYNOPSIS.search(text):
        words = text.split()[1:]
        node, path = parser, []
        while words and words[0] in _subparsers(node):
            node = _subparsers(node)[words[0]]
            path.append(words.pop(0))
        if not path:
            return f"no such command: {text.split()[1]!r}"
        known = _options(_subparsers(parser)[path[0]])     # a | b: the command's subtree
        for w in words:
            opt = w.strip("[]|").split("=", 1)[0]
            if opt.startswith("--") and len(opt) > 2 and opt not in known:
                return f"'exoapp {' '.join(path)}' has no option {opt}"
        return None

    def refuse(self, message):
        raise _Refused(message)

    cls = type(parser)                  # exoapp's one-line parser: its own error()
    old = cls.error
    cls.error = refuse
    try:
        parser.parse_args(shlex.split(text)[1:])
    except _Refused as e:
        # a fragment may leave required arguments out, or name its last option alone
        last = text.split()[-1]
        if not (str(e).startswith("the following arguments are required")
                or str(e) == f"argument {last}: expected one argument"):
            return str(e)
    except SystemExit as e:             # --help, --version
        if e.code not in (0, None):
            return f"exit {e.code}"
    finally:
        cls.error = old
    return None


def test_the_docs_show_command_lines():
    found = [c for f in DOCS for c in command_lines(f)]
    assert len(found) > 40
    assert any(line.startswith("exoapp profile new") for _, line in found)


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_every_documented_command_line_parses(path):
    parser = build_parser()
    bad = [f"{where}: `{line}`: {why}" for where, line in command_lines(path)
           if (why := problem(parser, line)) is not None]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("line", ["exoapp model show thesis",
                                  "exoapp calibrate ... --write",
                                  "exoapp nosuch --x",
                                  "exoapp protocol check FILE --bogus"])
def test_a_wrong_command_line_is_caught(line):
    assert problem(build_parser(), line) is not None
