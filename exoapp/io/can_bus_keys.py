"""The python-can options of a CAN bus (a hardware file's ``[bus]`` table under the ``can``
backend's ``bus`` option), checked before they reach ``can.Bus``.

python-can hands every keyword on to the interface's bus class, and ``can.BusABC`` drops the
ones the class does not take: a typo (``chanel = "can0"``, ``interfce = "socketcan"``) was
lost without a word and the bus opened on python-can's defaults. Accepted here:

* the keys of every bus (:data:`COMMON_KEYS`): ``interface`` (one of
  ``can.interfaces.VALID_INTERFACES``), ``channel`` (a string, an integer or a list of
  integers), ``bitrate`` and ``data_bitrate`` (positive integers, bit/s), ``fd``,
  ``receive_own_messages`` and ``can.Bus``'s ``ignore_config`` (true or false),
  ``can_filters`` (a list of ``{ can_id, can_mask, extended }``); not ``bustype`` (the
  deprecated ``interface``) nor ``config_context`` (the backend's ``python_can_context``);
* the keys of the interface, read from its bus class (``can.interfaces.BACKENDS``; its
  module is imported, no bus is opened): the parameters of its ``__init__``, the names it
  reads from its ``**kwargs`` and the ``:param name:`` of its docstrings; a parameter
  annotated (or defaulting to) bool, int, float or str must be one. Where the class takes
  ``timing``, also python-can's bit-timing keys (``f_clock``, ``brp``, ``tseg1``, ...), which
  ``can.util.load_config`` turns into ``timing`` only when a whole set is given.

An interface whose class cannot be imported (its driver module missing) has only the common
keys checked: opening it fails with an install hint before any key matters. Keys that come
from python-can's own configuration (``~/.canrc``, ``CAN_*``) are python-can's business and
are not checked. python-can is imported only by these functions.
"""

from __future__ import annotations

import ast
import difflib
import functools
import importlib
import inspect
import math
import re
import textwrap
import types
import typing
from collections.abc import Callable, Mapping
from typing import Any

from exoapp.errors import ConfigError

__all__ = ["COMMON_KEYS", "interface_keys", "check_common", "check_interface_keys",
           "check_typos", "failer"]

COMMON_KEYS = ("interface", "channel", "bitrate", "data_bitrate", "fd",
               "receive_own_messages", "can_filters", "ignore_config")
_BOOL_KEYS = ("fd", "receive_own_messages", "ignore_config")
# keys a bus table may not carry, with where that setting goes instead
_ELSEWHERE = {
    "bustype": "python-can's deprecated name of 'interface' (gone in python-can 5): write "
               "interface",
    "config_context": "python-can's configuration section is the can backend's option "
                      "python_can_context"}
_KINDS = {bool: "bool", int: "int", float: "float", str: "str"}
_WHY = {"bool": "must be true or false", "int": "must be an integer",
        "float": "must be a finite number", "str": "must be a string"}

Fail = Callable[[str, str, Any], ConfigError]


def failer(bt, given: Mapping[str, Any]) -> Fail:
    """``fail(key, why, value)``: the error naming the backend option ``backend.bus.KEY`` for
    a key of ``given`` (the backend's ``bus`` option), else the hardware file's key (``bt``,
    its ``[bus]`` :class:`~exoapp.io.hwfile.Table`)."""
    def fail(k: str, why: str, v: Any) -> ConfigError:
        if k in given:
            return ConfigError(f"{why}, got {v!r}", key=f"backend.bus.{k}", value=v)
        return bt.fail(k, why, v)
    return fail


def _close(word: str, known, cutoff: float = 0.7) -> str:
    by_lower = {k.lower(): k for k in known}
    m = difflib.get_close_matches(word.lower(), list(by_lower), n=1, cutoff=cutoff)
    return f"did you mean {by_lower[m[0]]!r}? " if m else ""


def check_typos(merged: Mapping[str, Any], fail: Fail) -> None:
    """With no interface configured anywhere: a key that is a misspelt common key (most
    likely ``interface`` itself) is the cause, named before "no usable interface"."""
    for k, v in merged.items():
        hint = _close(k, COMMON_KEYS, cutoff=0.8) if k not in COMMON_KEYS else ""
        if hint:
            raise fail(k, f"is not a python-can bus option ({hint.strip()}); no interface "
                          f"is configured", v)


def check_common(merged: Mapping[str, Any], fail: Fail) -> None:
    """The keys every bus shares, the interface's name and the keys that belong elsewhere."""
    import can

    for k, v in merged.items():
        if k in _ELSEWHERE:
            raise fail(k, f"is not a bus option: {_ELSEWHERE[k]}", v)
        if v is None:
            continue
        if k == "interface":
            valid = sorted(can.interfaces.VALID_INTERFACES)
            if not isinstance(v, str) or v not in valid:
                raise fail(k, f"is not a python-can interface ({_close(str(v), valid)}"
                              f"python-can {can.__version__} has: {', '.join(valid)})", v)
        elif k == "channel":
            if not (isinstance(v, str) and v or _is_int(v) or isinstance(v, list) and v
                    and all(_is_int(x) for x in v)):
                raise fail(k, "must be a non-empty string (can0, PCAN_USBBUS1), an integer "
                              "or a list of integers", v)
        elif k in ("bitrate", "data_bitrate"):
            if not _is_int(v) or v <= 0:
                raise fail(k, "must be a positive integer in bit/s (1 Mbit/s = 1000000)", v)
        elif k in _BOOL_KEYS and not isinstance(v, bool):
            raise fail(k, _WHY["bool"], v)
        elif k == "can_filters":
            _check_filters(v, fail)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _check_filters(v: Any, fail: Fail) -> None:
    why = ("must be a list of { can_id = <int>, can_mask = <int>, extended = <bool> } "
           "(extended optional)")
    if not isinstance(v, list):
        raise fail("can_filters", why, v)
    for f in v:
        if not (isinstance(f, Mapping) and {"can_id", "can_mask"} <= f.keys()
                <= {"can_id", "can_mask", "extended"} and _is_int(f["can_id"])
                and _is_int(f["can_mask"]) and isinstance(f.get("extended", False), bool)):
            raise fail("can_filters", why, v)


def check_interface_keys(merged: Mapping[str, Any], interface: Any, fail: Fail) -> None:
    """Every key of ``merged`` is a common key or one of ``interface``'s (module doc), of
    its type; a bit timing given as keys is a whole set. Unchecked (but the common keys)
    when the interface's class cannot be imported."""
    import can

    own = interface_keys(interface) if isinstance(interface, str) else None
    if own is None:
        return
    timing_sets = [tuple(d.__annotations__) for d in (can.typechecking.BitTimingDict,
                                                      can.typechecking.BitTimingFdDict)]
    timing_keys = {k for s in timing_sets for k in s}
    known = set(COMMON_KEYS) | set(own)
    if "timing" in own:
        known |= timing_keys
    for k, v in merged.items():
        if k not in known:
            raise fail(k, f"is not an option of python-can interface {interface!r} "
                          f"({_close(k, known)}its options: {', '.join(sorted(known))})", v)
        if v is None or k in COMMON_KEYS:
            continue
        kind = own.get(k) or ("int" if k in timing_keys else None)
        if k == "timing" and not isinstance(v, (can.BitTiming, can.BitTimingFd)):
            raise fail(k, "must be a can.BitTiming or can.BitTimingFd (in a file: give its "
                          "keys f_clock, brp, tseg1, ... in the bus table)", v)
        if kind in _WHY and not _of_kind(kind, v):
            raise fail(k, _WHY[kind], v)
    loose = sorted(k for k in merged if k in timing_keys and k not in own)
    if loose and not any(set(s) <= merged.keys() for s in timing_sets):
        raise fail(loose[0], "is part of a bit timing, which python-can builds only from a "
                             f"whole set: {', '.join(timing_sets[0])} (CAN FD: "
                             f"{', '.join(timing_sets[1])})", merged[loose[0]])


def _of_kind(kind: str, v: Any) -> bool:
    if kind == "bool":
        return isinstance(v, bool)
    if kind == "int":
        return _is_int(v)
    if kind == "float":
        return not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
    return isinstance(v, str)


@functools.lru_cache(maxsize=None)
def interface_keys(interface: str) -> dict[str, str | None] | None:
    """The keys python-can interface ``interface``'s bus class takes, each with its kind
    (``"bool"``, ``"int"``, ``"float"``, ``"str"`` or None: unchecked); None when the
    interface is unknown or its class cannot be imported (no bus is opened)."""
    import can
    from can.interfaces import BACKENDS

    try:
        module, name = BACKENDS[interface]
        cls = getattr(importlib.import_module(module), name)
    except Exception:       # what python-can's own lookup catches: a driver module missing
        return None
    keys: dict[str, str | None] = {}
    for klass in cls.__mro__:
        if klass is can.BusABC or not (isinstance(klass, type)
                                       and issubclass(klass, can.BusABC)):
            continue
        for k, kind in _class_keys(klass).items():
            if keys.get(k) is None:
                keys[k] = kind
    return {k: v for k, v in keys.items()
            if k.isidentifier() and not k.startswith("_") and k not in ("self", "kwargs",
                                                                        "args")}


def _class_keys(klass: type) -> dict[str, str | None]:
    keys: dict[str, str | None] = {}
    var_kw = "kwargs"
    try:
        params = inspect.signature(klass.__init__).parameters.values()
    except (TypeError, ValueError):
        params = ()
    for p in params:
        if p.kind is p.VAR_KEYWORD:
            var_kw = p.name
        elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
            keys[p.name] = _kind(p.annotation, p.default)
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
    except (OSError, TypeError, SyntaxError):
        tree = None
    for node in ast.walk(tree) if tree is not None else ():
        k, default = _kwargs_read(node, var_kw)
        if k is not None and k not in keys:
            keys[k] = _kind(inspect.Parameter.empty, default)
    for doc in (klass.__doc__, getattr(klass.__init__, "__doc__", None)):
        for k in re.findall(r":param\s+(?:[^\s:]+\s+)?(\w+)\s*:", doc or ""):
            keys.setdefault(k, None)
    return keys


def _kwargs_read(node: ast.AST, var_kw: str) -> tuple[str | None, Any]:
    """(name, default) where ``node`` reads ``kwargs.get("name", default)``,
    ``kwargs.pop(...)``, ``kwargs["name"]`` or ``"name" in kwargs``."""
    def is_kw(n):
        return isinstance(n, ast.Name) and n.id == var_kw

    def text(n):
        return n.value if isinstance(n, ast.Constant) and isinstance(n.value, str) else None
    empty = inspect.Parameter.empty
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and \
            node.func.attr in ("get", "pop", "setdefault") and is_kw(node.func.value) and \
            node.args:
        default = node.args[1].value if len(node.args) > 1 and isinstance(
            node.args[1], ast.Constant) else empty
        return text(node.args[0]), default
    if isinstance(node, ast.Subscript) and is_kw(node.value):
        return text(node.slice), empty
    if isinstance(node, ast.Compare) and len(node.ops) == 1 and \
            isinstance(node.ops[0], ast.In) and is_kw(node.comparators[0]):
        return text(node.left), empty
    return None, empty


def _kind(annotation: Any, default: Any) -> str | None:
    """The kind of a parameter from its annotation (``X``, ``Optional[X]``, ``X | None``;
    also as a string), else from its default; None: not one of bool/int/float/str."""
    empty = inspect.Parameter.empty
    if isinstance(annotation, str):
        s = annotation.replace("typing.", "").replace(" ", "")
        m = re.fullmatch(r"Optional\[(\w+)\]|(\w+)\|None|None\|(\w+)|(\w+)", s)
        name = next((g for g in m.groups() if g), None) if m else None
        return name if name in _KINDS.values() else None
    if annotation is not empty:
        args = [annotation]
        if typing.get_origin(annotation) in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return _KINDS.get(args[0]) if len(args) == 1 and isinstance(args[0], type) else None
    if default is not empty and default is not None:
        return _KINDS.get(type(default))
    return None
