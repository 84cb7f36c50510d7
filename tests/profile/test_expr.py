"""The safe formula evaluator: grammar, folding, limits, hostile input."""

import math

import pytest

from exoapp.profile.expr import MAX_LENGTH, ExprError, compile_expr

VARS = ("knee", "s", "rep", "speed")
ENV = {"knee": -1.0, "s": 0.5, "rep": 3.0, "speed": 0.2}


def ev(src, env=ENV):
    return compile_expr(src, VARS)(env)


@pytest.mark.parametrize("src, want", [
    ("200 + 300 * s", 350.0),
    ("2 ** 3", 8.0),
    ("-knee", 1.0),
    ("rep % 2", 1.0),
    ("7 / 2", 3.5),
    ("1 if s > 0.4 else 2", 1.0),
    ("0 < s < 1", 1.0),
    ("s > 1 or rep == 3", 1.0),
    ("not s", 0.0),
    ("s and 0", 0.0),
    ("max(1, 2, 3) + min(4, 5)", 7.0),
    ("clip(knee, -0.5, 0)", -0.5),
    ("smoothstep(s, 0, 1)", 0.5),
    ("deg(pi)", 180.0),
    ("sqrt(abs(knee)) * cos(0)", 1.0),
    ("(200 +\n 300 * s)", 350.0),
    ("200 +\n 300 * s", 350.0),
])
def test_grammar(src, want):
    assert ev(src) == pytest.approx(want)


def test_names_and_constant_folding():
    e = compile_expr("200 + 0 * knee", VARS)
    assert e.names == {"knee"} and e.constant is None
    c = compile_expr("2 * pi", VARS)
    assert c.names == set() and c.constant == pytest.approx(2 * math.pi)


def test_untaken_branch_not_evaluated():
    assert ev("1 / (s - 0.5) if s != 0.5 else 7") == 7.0


@pytest.mark.timeout(5)
@pytest.mark.parametrize("src, needle, token", [
    ("import os", "syntax error", "import"),
    ("__import__('os')", "function not allowed", "__import__"),
    ("().__class__", "attribute access", ".__class__"),
    ("knee.real", "attribute access", ".real"),
    ("sin.__globals__", "attribute access", ".__globals__"),
    ("open('/etc/passwd')", "function not allowed", "open"),
    ("eval('1')", "function not allowed", "eval"),
    ("exec('1')", "function not allowed", "exec"),
    ("lambda: 1", "lambdas", None),
    ("[x for x in (1, 2)]", "comprehensions", None),
    ("'a' * 10", "strings", "'a'"),
    ("f'{knee}'", "strings", None),
    ("(1, 2)", "tuples", None),
    ("[1][0]", "subscripts", None),
    ("max(knee, s, key=abs)", "keyword arguments", "key="),
    ("(y := 3)", "assignment", None),
    ("_x", "names starting with '_'", "_x"),
    ("nan", "unknown name", "nan"),
    ("inf", "unknown name", "inf"),
    ("kne + 1", "unknown name", "kne"),
    ("sin", "is a function", "sin"),
    ("True", "only numbers", "True"),
    ("1j", "only numbers", "1j"),
    ("9 ** 9 ** 9", "exponent too large", None),
    ("knee ** 1000000", "exponent too large", "1000000"),
    ("10 ** 400", "exponent too large", "400"),
    ("1e300 ** 2", "overflow", None),
    ("1e400", "not finite", "1e400"),
    ("1 / 0", "division by zero", "1 / 0"),
    ("sqrt(-1) + knee", "math domain", "sqrt(-1)"),
    ("log(0)", "math domain", "log(0)"),
    ("exp(1000)", "overflow", "exp(1000)"),
    ("1 << 2", "operator not allowed", "<<"),
    ("s // 2", "operator not allowed", "//"),
    ("s is 1", "comparisons", None),
    ("knee +", "syntax error", None),
    ("", "empty formula", None),
    ("knee; 1", "syntax error", ";"),
    ("min(1)", "takes 2 to 8 arguments", "min"),
])
def test_refused_at_compile(src, needle, token):
    with pytest.raises(ExprError) as ei:
        compile_expr(src, VARS)
    assert needle in str(ei.value)
    assert "\n" not in str(ei.value)
    if token is not None:
        assert ei.value.token == token


@pytest.mark.timeout(5)
@pytest.mark.parametrize("src", [
    "-" * 900 + "1",
    "(" * 300 + "1" + ")" * 300,
    " + ".join(["knee"] * 400),
    "9" * 5000,
    "1" * (MAX_LENGTH + 1),
])
def test_limits_refuse_fast(src):
    with pytest.raises(ExprError):
        compile_expr(src, VARS)


@pytest.mark.timeout(5)
@pytest.mark.parametrize("src, env, needle", [
    ("200 / (knee + 1)", {"knee": -1.0}, "division by zero"),
    ("sqrt(knee)", {"knee": -1.0}, "math domain"),
    ("exp(speed * 1e6)", {"speed": 1.0}, "overflow"),
    ("knee ** speed", {"knee": -1.0, "speed": 0.5}, "math domain"),
    ("10 ** (knee * 1000)", {"knee": 1.0}, "exponent"),
    ("s * 1e300 * 1e300", {"s": 1.0}, "not a finite number"),
    ("rep % s", {"rep": 1.0, "s": 0.0}, "division by zero"),
])
def test_refused_at_evaluation(src, env, needle):
    e = compile_expr(src, VARS)
    full = dict(ENV, **env)
    with pytest.raises(ExprError) as ei:
        e(full)
    assert needle in str(ei.value)


def test_result_is_always_float():
    assert type(ev("1 + 1")) is float and type(ev("s > 0")) is float


def test_error_position_on_multiline():
    with pytest.raises(ExprError) as ei:
        compile_expr("200 +\n  300 * s +\n  open('x')", VARS)
    assert ei.value.line == 3 and ei.value.token == "open"


def test_non_string_source():
    with pytest.raises(ExprError, match="must be a string"):
        compile_expr(200, VARS)
