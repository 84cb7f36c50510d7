"""Helpers shared by the sub-commands: common options, building the core objects, output."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import warnings

from exoapp.errors import ConfigError, InputError


def finite_float(text: str) -> float:
    """argparse type: a finite float (rejects nan/inf with a one-line message)."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return v


def _int_at_least(text: str, lo: int) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a whole number") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"'{text}' must be >= {lo}")
    return v


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1 (counts)."""
    return _int_at_least(text, 1)


def nonneg_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    return _int_at_least(text, 0)


def bounded_int(lo: int, hi: int, hint: str = ""):
    """argparse type factory: an integer in lo..hi; ``hint`` follows the message."""
    def parse(text: str) -> int:
        v = _int_at_least(text, lo)
        if v > hi:
            raise argparse.ArgumentTypeError(f"'{text}' must be in {lo}..{hi}"
                                             + (f" ({hint})" if hint else ""))
        return v
    parse.__name__ = "integer"
    return parse


def nonneg_float(text: str) -> float:
    """argparse type: a finite float >= 0 (a muscle force: muscles only pull)."""
    v = finite_float(text)
    if v < 0.0:
        raise argparse.ArgumentTypeError(f"'{text}' must be >= 0")
    return v


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0 (gains, time constants)."""
    v = finite_float(text)
    if v <= 0.0:
        raise argparse.ArgumentTypeError(f"'{text}' must be > 0")
    return v


def bounded_float(lo: float, hi: float, unit: str = "", hint: str = ""):
    """argparse type factory: a finite float in [lo, hi] (a plausible range: 1e30 N is a
    typo, not an experiment); ``hint`` follows the message."""
    def parse(text: str) -> float:
        v = finite_float(text)
        if not lo <= v <= hi:
            u = f" {unit}" if unit else ""
            raise argparse.ArgumentTypeError(f"'{text}' must be in [{lo:g}, {hi:g}]{u}"
                                             + (f" ({hint})" if hint else ""))
        return v
    parse.__name__ = "number"       # argparse names the type in some messages
    return parse


#: the figure formats the ``--plot`` options write (matplotlib's, by the name's suffix)
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".eps", ".ps", ".tif", ".tiff",
                 ".webp")


def check_output_file(path: str | None, option: str, *, overwrite: bool = False,
                      flag: str | None = "--force",
                      suffixes: tuple[str, ...] | None = None) -> None:
    """Before any long work (or any motion): ``path`` (an output file given as ``option``)
    is not a directory, has one of ``suffixes`` (if given), its directory exists and can be
    written (a file is made there and removed), an existing file can be written, and it
    does not exist already unless ``overwrite`` (given as ``flag``; ``flag=None`` for a
    file that is merged into, never replaced)."""
    import os
    import tempfile
    from pathlib import Path

    if path is None:
        return
    p = Path(path)
    if p.is_dir():
        raise InputError(f"{option} {path}: a directory; give the file's name")
    if suffixes is not None and p.suffix.lower() not in suffixes:
        raise InputError(f"{option} {path}: use a {', '.join(suffixes[:-1])} or "
                         f"{suffixes[-1]} name")
    parent = p.parent
    if not parent.is_dir():
        what = "not a directory" if parent.exists() else "no such directory"
        raise InputError(f"{option} {path}: {what}: {parent}")
    if flag is not None and p.exists() and not overwrite:
        raise InputError(f"{option} {path} exists already: give {flag} to overwrite it, "
                         f"or another {option}")
    try:
        if p.exists():      # opened, nothing written (its content and time unchanged; a
            # FIFO nobody reads is an error, not a hang)
            os.close(os.open(p, os.O_WRONLY | os.O_APPEND | os.O_NONBLOCK))
        else:
            fd, probe = tempfile.mkstemp(dir=parent, prefix=".exoapp-probe-")
            os.close(fd)
            os.unlink(probe)
    except OSError as e:
        raise InputError(f"{option} {path}: cannot write there: {e.strerror or e}") from None


def add_body_args(p: argparse.ArgumentParser) -> None:
    """--model, --subject, --joints: what the static optimization runs on."""
    g = p.add_argument_group("model")
    g.add_argument("--model", metavar="FILE|NAME", default=None,
                   help="musculoskeletal model file or built-in name (default: thesis)")
    g.add_argument("--subject", metavar="FILE", default=None,
                   help="subject anthropometrics file (default: thesis Table 2)")
    g.add_argument("--joints", default="knee", metavar="J[,J]",
                   help="constrained joints of the static optimization "
                        "(default: knee, as in the thesis experiment)")


def add_device_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--device", metavar="FILE|NAME", default=None,
                   help="device file or built-in name (default: sim_rig)")


def load_body(args):
    """(model, leg) from --model/--subject, model warnings shown once on stderr."""
    from exoapp.model.leg import LegModel
    from exoapp.model.muscles import ModelWarning, load_model
    from exoapp.model.subject import load_subject

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ModelWarning)
        model = load_model(args.model)
    # the default model's one sign issue is documented (SEED-NOTES 7.7, `exoapp model
    # check thesis`); a user's own model file gets its warnings shown on every use
    if args.model is not None and not getattr(args, "json", False):
        for w in caught:
            print(f"exoapp: warning: {w.message}", file=sys.stderr)
    leg = LegModel(load_subject(args.subject))
    return model, leg


def load_device_arg(args):
    from exoapp.model.device import load_device

    return load_device(getattr(args, "device", None))


def print_json(obj) -> None:
    json.dump(obj, sys.stdout, separators=(",", ":"), allow_nan=False)
    sys.stdout.write("\n")


def joint_dict(vec) -> dict[str, float]:
    return {"hip": float(vec[0]), "knee": float(vec[1]), "ankle": float(vec[2])}


def require(cond: bool, message: str) -> None:
    if not cond:
        raise InputError(message)


def add_bus_args(p: argparse.ArgumentParser) -> None:
    """The CAN bus options (``hw check``, ``can-box``, ``calibrate``)."""
    g = p.add_argument_group("CAN bus (python-can; missing values come from its config)")
    g.add_argument("--interface", default=None, help="python-can interface, e.g. virtual")
    g.add_argument("--channel", default=None, help="channel, e.g. can0 or exo")
    g.add_argument("--bitrate", type=int, default=None)


def bus_options(args) -> dict:
    """The bus options given (:func:`add_bus_args`), for the backend's ``bus`` option."""
    return {k: v for k, v in (("interface", args.interface), ("channel", args.channel),
                              ("bitrate", args.bitrate)) if v is not None}


@contextlib.contextmanager
def bus_option_errors(args):
    """A bus option of the command line the backend refuses is named as that option (it
    was "key 'backend.bus.interface'", a key the user never wrote)."""
    try:
        yield
    except ConfigError as e:
        k = e.key or ""
        name = k[len("backend.bus."):] if k.startswith("backend.bus.") else None
        if name is None or name not in bus_options(args):
            raise
        why = str(e).split(f"key '{k}': ", 1)[-1]
        raise InputError(f"--{name}: {why}") from None


def hardware_config(args) -> dict:
    """A hardware backend's options from ``--hardware`` and the bus options."""
    cfg: dict = {}
    if getattr(args, "hardware", None) is not None:
        cfg["hardware"] = args.hardware
    if args.backend == "can" and bus_options(args):
        cfg["bus"] = bus_options(args)
    return cfg
