"""A safe evaluator for the force formulas of declarative profiles.

A formula is a Python-syntax arithmetic expression over floats, e.g.
``base_N + 300 * s if direction > 0 else 0.8 * base_N``. It is parsed once with
:func:`ast.parse` (which only builds a syntax tree: nothing is executed), checked against a
whitelist and turned into a tree of small closures that is evaluated per control tick.

Why a whitelist of our own and not ``simpleeval`` (which is installed): simpleeval walks the
tree at every call and allows everything it does not explicitly forbid (attribute access to
non-underscore names, strings, containers, comprehensions, Python integers of any size:
``9 ** 999999`` is a legal and very slow big-integer power). Here the grammar is the short
list below and nothing else; every value is a ``float`` (no big integers, no strings, no
objects), so a formula cannot reach an object, import anything or run for long: its cost
is bounded by its node count. Unknown names are refused when the file is *loaded* (the
variables a formula may use are known then), constant sub-expressions are folded at load (so
``1/0`` or ``x ** 1e6`` are load errors) and every error names the offending token.

Allowed:

* numbers (``200``, ``0.5``, ``1e3``); names of state variables, parameters, earlier
  definitions and the constant ``pi``;
* ``+ - * / % **`` and unary ``+ -``; comparisons ``< <= > >= == !=`` (chains allowed) giving
  1.0 or 0.0; ``and``, ``or``, ``not`` (0 is false); ``A if CONDITION else B`` (only the
  chosen branch is evaluated);
* calls of the functions in :data:`FUNCTIONS` by name, positional arguments only.

Refused: attribute access (``a.b``), subscripts, strings, lambdas, comprehensions, keyword
arguments, walrus, f-strings, names starting with ``_``, constant exponents beyond
``|100|``; formulas longer than :data:`MAX_LENGTH` characters, with more than
:data:`MAX_NODES` nodes or nested deeper than :data:`MAX_DEPTH`.

At evaluation, division by zero, overflow and domain errors (``sqrt(-1)``) raise
:class:`ExprError`; the result is always a finite float.
"""

from __future__ import annotations

import ast
import math
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping

__all__ = ["ExprError", "Expression", "compile_expr", "FUNCTIONS", "CONSTANTS",
           "MAX_LENGTH", "MAX_NODES", "MAX_DEPTH", "MAX_EXPONENT"]

MAX_LENGTH = 1000
MAX_NODES = 300
MAX_DEPTH = 40
MAX_EXPONENT = 100.0

Env = Mapping[str, float]
Fn = Callable[[Env], float]


class ExprError(ValueError):
    """A formula that cannot be compiled or evaluated.

    ``token`` is the offending piece of source text, ``line`` the 1-based line inside the
    formula (multi-line strings), ``col`` the 0-based column (both None if unknown).
    """

    def __init__(self, message: str, token: str | None = None, line: int | None = None,
                 col: int | None = None):
        self.reason = message
        self.token = _short(token) if token is not None else None
        self.line = line
        self.col = col
        super().__init__(f"{message} (token '{self.token}')" if self.token else message)


def _short(text: str, n: int = 40) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= n else text[: n - 3] + "..."


def _clip(x: float, lo: float, hi: float) -> float:
    if lo > hi:
        raise ValueError("clip(x, lo, hi) needs lo <= hi")
    return min(max(x, lo), hi)


def _sign(x: float) -> float:
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


def _smoothstep(x: float, a: float, b: float) -> float:
    if a == b:
        raise ZeroDivisionError("smoothstep(x, a, b) needs a != b")
    t = _clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


#: name -> (function, min args, max args)
FUNCTIONS: dict[str, tuple[Callable[..., float], int, int]] = {
    "abs": (abs, 1, 1), "sqrt": (math.sqrt, 1, 1), "exp": (math.exp, 1, 1),
    "log": (math.log, 1, 1), "log10": (math.log10, 1, 1),
    "sin": (math.sin, 1, 1), "cos": (math.cos, 1, 1), "tan": (math.tan, 1, 1),
    "asin": (math.asin, 1, 1), "acos": (math.acos, 1, 1), "atan": (math.atan, 1, 1),
    "atan2": (math.atan2, 2, 2), "tanh": (math.tanh, 1, 1), "hypot": (math.hypot, 2, 2),
    "floor": (lambda x: float(math.floor(x)), 1, 1),
    "ceil": (lambda x: float(math.ceil(x)), 1, 1),
    "min": (min, 2, 8), "max": (max, 2, 8), "clip": (_clip, 3, 3), "sign": (_sign, 1, 1),
    "smoothstep": (_smoothstep, 3, 3),
    "deg": (math.degrees, 1, 1), "rad": (math.radians, 1, 1),
}
CONSTANTS: dict[str, float] = {"pi": math.pi}

_BINOPS: dict[type, tuple[str, Callable[[float, float], float]]] = {
    ast.Add: ("+", lambda a, b: a + b), ast.Sub: ("-", lambda a, b: a - b),
    ast.Mult: ("*", lambda a, b: a * b), ast.Div: ("/", lambda a, b: a / b),
    ast.Mod: ("%", lambda a, b: a % b),
    ast.Pow: ("**", math.pow),
}
_CMPOPS: dict[type, Callable[[float, float], bool]] = {
    ast.Lt: lambda a, b: a < b, ast.LtE: lambda a, b: a <= b, ast.Gt: lambda a, b: a > b,
    ast.GtE: lambda a, b: a >= b, ast.Eq: lambda a, b: a == b, ast.NotEq: lambda a, b: a != b,
}
_ARITH_ERRORS = (ZeroDivisionError, OverflowError, ValueError)
_DOMAIN = ("math domain error (e.g. sqrt or log of a negative number, or a negative "
           "number to a fractional power)")
_WHAT = {
    ast.Attribute: "attribute access", ast.Subscript: "subscripts", ast.Lambda: "lambdas",
    ast.ListComp: "comprehensions", ast.SetComp: "comprehensions",
    ast.DictComp: "comprehensions", ast.GeneratorExp: "comprehensions",
    ast.NamedExpr: "assignment (:=)", ast.JoinedStr: "strings", ast.Starred: "starred '*'",
    ast.List: "lists", ast.Tuple: "tuples", ast.Dict: "dicts", ast.Set: "sets",
    ast.Await: "await", ast.Yield: "yield", ast.YieldFrom: "yield", ast.Slice: "slices",
}


@dataclass(frozen=True)
class Expression:
    """A compiled formula: call it with a mapping of variable values to get a float."""

    source: str
    names: frozenset[str]          # variables (not constants/functions) it reads
    constant: float | None         # the value if the formula uses no variables
    _fn: Fn = field(repr=False, compare=False)

    def __call__(self, env: Env) -> float:
        try:
            v = self._fn(env)
        except ExprError:
            raise
        except ZeroDivisionError:
            raise ExprError("division by zero") from None
        except OverflowError:
            raise ExprError("overflow: the result is too large") from None
        except ValueError:
            raise ExprError(_DOMAIN) from None
        except KeyError as e:
            raise ExprError(f"variable {e} has no value") from None
        if not math.isfinite(v):
            raise ExprError(f"the result is {v}, not a finite number")
        return v


def compile_expr(source: str, variables: Iterable[str]) -> Expression:
    """Parse and check ``source``; ``variables`` are the names it may read (besides ``pi``).

    Raises :class:`ExprError` (with ``token``/``line``/``col``) for anything outside the
    grammar, an unknown name, a non-finite or failing constant sub-expression.
    """
    if not isinstance(source, str):
        raise ExprError(f"a formula must be a string, got {type(source).__name__}")
    if len(source) > MAX_LENGTH:
        raise ExprError(f"formula is {len(source)} characters long (at most {MAX_LENGTH})")
    if not source.strip():
        raise ExprError("empty formula")
    # parenthesised so that a formula may span several lines of a TOML multi-line string;
    # columns on the first line are shifted back by one in messages
    src = "(" + source.strip() + ")"
    try:
        tree = ast.parse(src, mode="eval")
    except SyntaxError as e:
        raise _syntax_error(e, src) from None
    except (ValueError, RecursionError, MemoryError) as e:
        raise ExprError(f"cannot parse the formula ({type(e).__name__})") from None
    _limits(tree)
    comp = _Compiler(src, frozenset(variables))
    fn, const = comp.node(tree.body)
    return Expression(source, frozenset(comp.used), const, fn)


def _syntax_error(e: SyntaxError, src: str) -> ExprError:
    line = e.lineno or 1
    col = max((e.offset or 1) - 1, 0)
    lines = src.splitlines() or [""]
    text = lines[min(line, len(lines)) - 1]
    rest = text[col:]
    word = rest.split()[0] if rest.split() else (text.strip() or src)
    if line == 1:
        col = max(col - 1, 0)
    if word == ")" and col >= len(src) - 2:
        word = "end of formula"
    msg = str(e.msg)
    if len(msg) > 80:
        msg = msg[:77] + "..."
    return ExprError(f"syntax error: {msg}", token=word, line=line, col=col)


def _limits(tree: ast.AST) -> None:
    count = 0
    stack = [(tree, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_NODES:
            raise ExprError(f"formula is too complex (more than {MAX_NODES} elements)")
        if depth > MAX_DEPTH:
            raise ExprError(f"formula is nested too deeply (more than {MAX_DEPTH} levels)")
        stack.extend((c, depth + 1) for c in ast.iter_child_nodes(node))


class _Compiler:
    def __init__(self, src: str, variables: frozenset[str]):
        self.src = src
        self.variables = variables
        self.used: set[str] = set()

    def fail(self, node: ast.AST, message: str, token: str | None = None) -> ExprError:
        seg = token if token is not None else (ast.get_source_segment(self.src, node) or "")
        line = getattr(node, "lineno", None)
        col = getattr(node, "col_offset", None)
        if line == 1 and col:
            col -= 1
        return ExprError(message, token=seg, line=line, col=col)

    def node(self, n: ast.AST) -> tuple[Fn, float | None]:
        """(closure, constant value or None); constant sub-trees are folded here."""
        fn = self._build(n)
        if isinstance(n, ast.Name) and n.id not in CONSTANTS:
            return fn, None
        if not self._is_const(n):
            return fn, None
        try:
            v = fn({})
        except ExprError as e:
            raise self.fail(n, e.reason) from None
        except _ARITH_ERRORS as e:
            what = "division by zero" if isinstance(e, ZeroDivisionError) else (
                "overflow: the result is too large" if isinstance(e, OverflowError) else
                _DOMAIN)
            raise self.fail(n, what) from None
        if not math.isfinite(v):
            raise self.fail(n, f"constant is {v}, not a finite number")
        return (lambda env, v=v: v), v

    def _is_const(self, n: ast.AST) -> bool:
        return not any(isinstance(c, ast.Name) and c.id in self.variables
                       for c in ast.walk(n))

    def _build(self, n: ast.AST) -> Fn:
        if isinstance(n, ast.Constant):
            return self._constant(n)
        if isinstance(n, ast.Name):
            return self._name(n)
        if isinstance(n, ast.BinOp):
            return self._binop(n)
        if isinstance(n, ast.UnaryOp):
            return self._unary(n)
        if isinstance(n, ast.Compare):
            return self._compare(n)
        if isinstance(n, ast.BoolOp):
            parts = [self.node(v)[0] for v in n.values]
            if isinstance(n.op, ast.And):
                return lambda env: 1.0 if all(p(env) != 0.0 for p in parts) else 0.0
            return lambda env: 1.0 if any(p(env) != 0.0 for p in parts) else 0.0
        if isinstance(n, ast.IfExp):
            test, a, b = self.node(n.test)[0], self.node(n.body)[0], self.node(n.orelse)[0]
            return lambda env: a(env) if test(env) != 0.0 else b(env)
        if isinstance(n, ast.Call):
            return self._call(n)
        if isinstance(n, ast.Attribute):
            raise self.fail(n, "attribute access is not allowed", token="." + n.attr)
        what = _WHAT.get(type(n), type(n).__name__)
        raise self.fail(n, f"{what} not allowed in a formula")

    def _constant(self, n: ast.Constant) -> Fn:
        v = n.value
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            kind = "strings" if isinstance(v, (str, bytes)) else type(v).__name__
            raise self.fail(n, f"{kind} not allowed: only numbers")
        try:
            f = float(v)
        except OverflowError:
            raise self.fail(n, "number too large") from None
        if not math.isfinite(f):
            raise self.fail(n, "number too large (not finite)")
        return lambda env, f=f: f

    def _name(self, n: ast.Name) -> Fn:
        name = n.id
        if name.startswith("_"):
            raise self.fail(n, "names starting with '_' are not allowed")
        if name in CONSTANTS:
            v = CONSTANTS[name]
            return lambda env, v=v: v
        if name in self.variables:
            self.used.add(name)
            return lambda env, k=name: env[k]
        if name in FUNCTIONS:
            raise self.fail(n, f"'{name}' is a function: call it as {name}(...)")
        known = ", ".join(sorted(self.variables | set(CONSTANTS)))
        raise self.fail(n, f"unknown name (known: {known})")

    def _binop(self, n: ast.BinOp) -> Fn:
        if type(n.op) not in _BINOPS:
            raise self.fail(n, "operator not allowed (use + - * / % **)",
                            token=_op_token(self.src, n))
        a, _ = self.node(n.left)
        b, bc = self.node(n.right)
        sym, op = _BINOPS[type(n.op)]
        if sym == "**":
            if bc is not None and abs(bc) > MAX_EXPONENT:
                raise self.fail(n.right, f"exponent too large (at most {MAX_EXPONENT:g})")

            seg = ast.get_source_segment(self.src, n) or "**"

            def power(env, a=a, b=b):
                y = b(env)
                if abs(y) > MAX_EXPONENT:
                    raise ExprError(f"exponent {y:g} too large (at most {MAX_EXPONENT:g})",
                                    token=seg)
                return math.pow(a(env), y)
            return self._guarded(n, power)
        fn = lambda env: op(a(env), b(env))  # noqa: E731
        return self._guarded(n, fn) if sym in ("/", "%") else fn

    def _guarded(self, n: ast.AST, fn: Fn) -> Fn:
        """Wrap an operation that can fail so the error names its piece of the formula."""
        seg = ast.get_source_segment(self.src, n) or ""

        def guarded(env):
            try:
                return fn(env)
            except ExprError:
                raise
            except ZeroDivisionError:
                raise ExprError("division by zero", token=seg) from None
            except OverflowError:
                raise ExprError("overflow: the result is too large", token=seg) from None
            except ValueError:
                raise ExprError(_DOMAIN, token=seg) from None
        return guarded

    def _unary(self, n: ast.UnaryOp) -> Fn:
        a, _ = self.node(n.operand)
        if isinstance(n.op, ast.USub):
            return lambda env: -a(env)
        if isinstance(n.op, ast.UAdd):
            return a
        if isinstance(n.op, ast.Not):
            return lambda env: 1.0 if a(env) == 0.0 else 0.0
        raise self.fail(n, "operator '~' not allowed")

    def _compare(self, n: ast.Compare) -> Fn:
        first = self.node(n.left)[0]
        rest = []
        for op, right in zip(n.ops, n.comparators):
            if type(op) not in _CMPOPS:
                raise self.fail(n, "only < <= > >= == != comparisons are allowed",
                                token=type(op).__name__.lower())
            rest.append((_CMPOPS[type(op)], self.node(right)[0]))

        def compare(env):
            left = first(env)
            for op, r in rest:
                right = r(env)
                if not op(left, right):
                    return 0.0
                left = right
            return 1.0
        return compare

    def _call(self, n: ast.Call) -> Fn:
        if not isinstance(n.func, ast.Name):
            if isinstance(n.func, ast.Attribute):
                raise self.fail(n.func, "attribute access is not allowed",
                                token="." + n.func.attr)
            raise self.fail(n.func, "only named functions can be called")
        name = n.func.id
        if name not in FUNCTIONS:
            raise self.fail(n.func, "function not allowed (allowed: "
                            + ", ".join(sorted(FUNCTIONS)) + ")", token=name)
        if n.keywords:
            raise self.fail(n, "keyword arguments are not allowed",
                            token=f"{n.keywords[0].arg}=")
        f, lo, hi = FUNCTIONS[name]
        if not lo <= len(n.args) <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            raise self.fail(n, f"{name}() takes {want} arguments, got {len(n.args)}",
                            token=name)
        args = [self.node(a)[0] for a in n.args]
        if len(args) == 1:
            a0 = args[0]
            return self._guarded(n, lambda env: float(f(a0(env))))
        return self._guarded(n, lambda env: float(f(*[a(env) for a in args])))


def _op_token(src: str, n: ast.BinOp) -> str:
    left = ast.get_source_segment(src, n.left) or ""
    whole = ast.get_source_segment(src, n) or ""
    right = ast.get_source_segment(src, n.right) or ""
    mid = whole[len(left): len(whole) - len(right)].strip().strip("()").strip()
    return mid or type(n.op).__name__
