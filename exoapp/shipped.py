"""Where the shipped protocols and profiles are.

In a checkout (what ``pip install -e .`` runs from) they are the top-level ``protocols/``
and ``profiles/`` folders next to the ``exoapp`` package. A wheel (``pip install .``, or
from an index) installs the same files as data files, under ``share/exoapp/`` of the
environment it is installed into (``[tool.setuptools.data-files]`` in ``pyproject.toml``);
they are found from the installed distribution's record of its files, so a venv, a
``--user`` or a ``--prefix`` install alike.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import metadata
from pathlib import Path

__all__ = ["shipped_dir"]

_TOP = Path(__file__).resolve().parent.parent


@lru_cache(maxsize=None)
def _installed(name: str) -> Path | None:
    """``share/exoapp/<name>`` as the installed distribution records it, if it does."""
    try:
        files = metadata.distribution("exoapp").files or ()
    except metadata.PackageNotFoundError:
        return None
    for f in files:   # a file right in the folder (pip adds __pycache__/ for .py files)
        if f.parts[-4:-1] == ("share", "exoapp", name):
            d = Path(f.locate()).resolve().parent
            return d if d.is_dir() else None
    return None


def shipped_dir(name: str) -> Path:
    """The shipped ``name`` folder (``"protocols"`` or ``"profiles"``): the checkout's if
    this is a checkout (a ``pyproject.toml`` beside it), else the installed copy; the
    checkout's path (missing) when neither exists."""
    top = _TOP / name
    if (_TOP / "pyproject.toml").is_file() and top.is_dir():
        return top
    return _installed(name) or top
