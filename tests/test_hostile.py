"""Hostile and careless input (issue classes of docs: names, non-finite numbers, expression
bombs, bad settings, unwritable outputs): a correct result, or one line naming the field or
flag and the value with a non-zero exit; never a traceback, a hang or a quietly wrong number.

Commands run in-process through ``dyngen.cli.main`` (same code path as ``python -m dyngen``,
without a new interpreter per case). Each case asserts the exit status, a single stderr line
without a traceback, and the number where one is computed.
"""
from __future__ import annotations

import json
import math
import os
import threading
import time
from pathlib import Path

import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dyngen.errors import ModelError, ShootingError
from dyngen.expressions import ExpressionError, parse_expression

# The polar model of the paper, eq. (10), as a model file with replaceable names.
POLAR_TOML = """
[model]
name = "{name}"
coordinates = ["q1", "{c2}"]
[parameters]
J = 193.0
m2 = 97.0
"{p_mass}" = 100.0
a = 1.0
[energy]
kinetic = "(J + m2*{c2}**2 + {p_mass}*({c2} + a)**2)*q1_dot**2/2 + (m2 + {p_mass})*{c2}_dot**2/2"
potential = "{potential}"
[actuators]
upper = [600.0, 500.0]
lower = [-600.0, -500.0]
[task]
start = [0.0, 0.0]
target = [2.0, 1.0]
"""
POLAR_P0_T = 2.1147  # s, the P0 optimum of polar (order (1,2), p = 1.0005)


def polar_file(tmp_path, name="hostile", c2="q2", p_mass="M", potential="0", filename="model.toml") -> Path:
    path = tmp_path / filename
    path.write_text(POLAR_TOML.format(name=name, c2=c2, p_mass=p_mass, potential=potential))
    return path


def cli(capsys, *argv):
    """(exit status, stdout, stderr) of ``dyngen argv``."""
    from dyngen.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:  # argparse
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def one_line(err: str, *fragments: str) -> str:
    """The single stderr line, checked for no traceback and for each fragment."""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


# ------------------------------------------------------------------ class 2: names

@pytest.mark.parametrize("c2, p_mass, fragment", [
    ("q2", "q1_dot", "'q1_dot' is the name of the velocity of coordinate 'q1'"),  # would replace q1's velocity
    ("q1_dot", "M", "'q1_dot' is the name of the velocity of coordinate 'q1'"),  # would be read as q1's velocity
    ("q2", "\ufb01", "reads as 'fi' after Unicode NFKC"),  # the ligature fi
    ("q2", "M\u00e9", "is not a C identifier"),
    ("q2", "M__x", "'__' are reserved"),
    ("q2", "_M", "starting with '_'"),
    ("q2", "M" * 65, "longer than 64 characters"),
    ("q2", "int", "is reserved"),
    ("q2", "lambda", "is reserved"),
    ("q2", "sin", "is reserved"),
    ("q2", "pi", "is reserved"),
    ("q2", "nan", "is reserved"),
])
def test_bad_names_are_refused(tmp_path, capsys, c2, p_mass, fragment):
    path = polar_file(tmp_path, c2=c2, p_mass=p_mass)
    code, out, err = cli(capsys, "derive", path)
    assert code == 2 and out == ""
    one_line(err, str(path), fragment)


@pytest.mark.parametrize("name, fragment", [
    ("my model", "[model].name"), ("for", "[model].name"), ("casadi_f0", "reserved for the generated code"),
    ("x" * 65, "longer than 64"), ("polar\u0131", "[model].name"),
])
def test_bad_model_names_are_refused(tmp_path, capsys, name, fragment):
    code, out, err = cli(capsys, "derive", polar_file(tmp_path, name=name))
    assert code == 2
    one_line(err, fragment)


def test_same_name_rules_from_python():
    from dyngen.model import make_model

    common = dict(upper=[1.0], lower=[-1.0], start=[0.0], target=[1.0], kinetic="q1_dot**2/2")
    with pytest.raises(ModelError, match="velocity of coordinate 'q1'"):
        make_model("m", ["q1"], parameters={"q1_dot": 2.0}, **common)
    with pytest.raises(ModelError, match="NFKC"):
        make_model("\ufb01", ["q1"], **common)
    with pytest.raises(ModelError, match="not a C identifier"):
        make_model("m", ["q 1"], **common)
    with pytest.raises(ModelError, match="finite number"):
        make_model("m", ["q1"], parameters={"k": math.nan}, **common)
    ok = make_model("m", ["q1"], parameters={"E": 2.0, "I": 3.0}, **dict(common, kinetic="E*I*q1_dot**2/2"))
    assert ok.parameters == {"E": 2.0, "I": 3.0}  # Young's modulus and an inertia stay usable


def test_valid_renamed_model_gives_the_paper_optimum(tmp_path, capsys):
    """Names that look like the generated code's (its CasADi inputs are q, qdot, R, moving)
    live in another namespace and stay usable: renamed, polar's physics is unchanged."""
    path = polar_file(tmp_path, name="moving", c2="qdot", p_mass="R")
    code, out, err = cli(capsys, "optimize", path, "--orders", "1,2", "--json")
    assert code == 0, err
    assert abs(json.loads(out)["best"]["T"] - POLAR_P0_T) < 1e-4


# ----------------------------------------------------- class 3: non-finite numbers

@pytest.mark.parametrize("potential, fragment", [
    ("(1e309 - 1e309)*q1", "overflows a double"),
    ("1e309*q1", "overflows a double"),
    ("(1e308*10 - 1e308*10)*q1", "overflows a double"),
    ("exp(1000)*q1", "overflows a double"),
    ("q1/0", "division by zero"),
    ("atan2(0, 0)*q1", "non-finite value (nan)"),
    ("log(q1 - q1)", "non-finite value (zoo)"),
    ("sqrt(-1)*q1", "not a real number"),
])
def test_non_finite_constants_are_refused(tmp_path, capsys, potential, fragment):
    code, out, err = cli(capsys, "derive", polar_file(tmp_path, potential=potential))
    assert code == 2
    one_line(err, "[energy].potential", fragment)


def test_derived_equations_must_be_finite():
    from dyngen.expressions import check_finite_equations

    q = sp.Symbol("q", real=True)
    check_finite_equations("m.toml: [energy]", sp.Matrix([[1 + q]]), sp.Matrix([q]))
    with pytest.raises(ModelError, match=r"m.toml: \[energy\]: the derived bias N contains non-finite values \(nan\)"):
        check_finite_equations("m.toml: [energy]", sp.Matrix([[1]]), sp.Matrix([sp.nan * q]))
    with pytest.raises(ModelError, match="mass matrix M contains non-finite values"):
        check_finite_equations("m.toml: [energy]", sp.Matrix([[sp.zoo]]), sp.Matrix([q]))


# ------------------------------------------------------- class 4: expression bombs

NAMES = {"x": sp.Symbol("x", real=True), "y": sp.Symbol("y", real=True)}


@pytest.mark.parametrize("text, fragment", [
    ("9**9**9**9", "exceeds the limit"),
    ("10**100000", "exceeds the limit"),
    ("x**(10**6)", "exceeds the limit |exponent| <= 100"),
    ("(1/2)**(10**9)", "exceeds the limit"),
    ("-" * 10_000 + "x", "too deeply nested"),
    ("- " * 10_000 + "x", "too deeply nested"),
    ("x" + "**x" * 3000, "too deeply nested"),
    ("sin(" * 120 + "x" + ")" * 120, "nested deeper than 100 levels"),
    ("(" * 300 + "x" + ")" * 300, "too deeply nested"),
    ("1" * 5000, "4300 digits"),
    ("x+" * 60_000 + "x", "longer than the limit of 100000"),
], ids=lambda v: v[:20] if isinstance(v, str) else v)
def test_expression_bombs_are_refused_fast(text, fragment):
    t0 = time.perf_counter()
    with pytest.raises(ExpressionError) as info:
        parse_expression(text, NAMES)
    assert time.perf_counter() - t0 < 1.0
    message = str(info.value)
    assert fragment in message and "\n" not in message
    assert len(message) < 420  # quotes at most ~200 characters of the expression


def test_long_sums_and_deep_nesting_are_translated():
    terms = [f"{k}*x**{k % 5}" for k in range(1500)]  # 15 KB, a RecursionError before
    expr = parse_expression(" + ".join(terms), NAMES)
    x = NAMES["x"]
    expected = sum(k * 0.5 ** (k % 5) for k in range(1500))
    assert float(expr.subs(x, 0.5)) == pytest.approx(expected, rel=1e-12)
    nested = parse_expression("sin(" * 95 + "x" + ")" * 95, NAMES)
    value = 0.5
    for _ in range(95):
        value = math.sin(value)
    assert float(nested.subs(x, 0.5)) == pytest.approx(value, rel=1e-12)
    assert parse_expression("-(" * 90 + "x" + ")" * 90, NAMES) == x  # an even number of signs


def test_derivation_budget_names_its_variable(monkeypatch):
    from dyngen.budget import BudgetExceeded
    from dyngen.derive import derive
    from dyngen.model import make_model

    model = make_model("slow", ["q1"], kinetic="q1_dot**2/2", potential="sin(" * 40 + "q1" + ")" * 40,
                       upper=[1.0], lower=[-1.0], start=[0.1], target=[0.2])
    monkeypatch.setenv("DYNGEN_DERIVE_BUDGET", "0.01")
    t0 = time.perf_counter()
    with pytest.raises(BudgetExceeded, match=r"derivation of slow exceeded its time budget of 0.01 s; "
                                             r"raise it with DYNGEN_DERIVE_BUDGET=<seconds>"):
        derive(model)
    assert time.perf_counter() - t0 < 0.5
    monkeypatch.setenv("DYNGEN_DERIVE_BUDGET", "soon")
    with pytest.raises(Exception, match=r"DYNGEN_DERIVE_BUDGET='soon': expected a number of seconds"):
        derive(model)
    # Outside the main thread nothing is interrupted: the derivation completes, correctly.
    monkeypatch.setenv("DYNGEN_DERIVE_BUDGET", "0.01")
    result = {}
    worker = threading.Thread(target=lambda: result.setdefault("eom", derive(model)))
    worker.start()
    worker.join()
    assert result["eom"].mass_matrix[0, 0] == 1


# -------------------------------------------------------- class 5: solver settings

SHOOT = ["shoot", "polar", "--order", "1,2", "--start", "1.0005"]
OPT = ["optimize", "polar", "--orders", "1,2"]


@pytest.mark.parametrize("argv, flag", [
    (SHOOT + ["--tol", "inf"], "--tol"), (SHOOT + ["--tol", "0"], "--tol"), (SHOOT + ["--tol", "nan"], "--tol"),
    (SHOOT + ["--tol", "-1e-6"], "--tol"), (SHOOT + ["--max-iterations", "-5"], "--max-iterations"),
    (SHOOT + ["--atol", "1e-300"], "--atol"), (SHOOT + ["--rtol", "0.5"], "--rtol"),
    (SHOOT + ["--t-max", "inf"], "--t-max"), (SHOOT[:3] + ["--order=", "--start", "1"], "--order"),
    (OPT + ["--scan-points", "0"], "--scan-points"), (OPT + ["--scan-points", "1"], "--scan-points"),
    (OPT + ["--scan-points", "-3"], "--scan-points"), (OPT + ["--workers", "0"], "--workers"),
    (OPT[:2] + ["--orders", ""], "--orders"), (OPT + ["--tol", "inf"], "--tol"),
    (["crosscheck", "polar", "--intervals", "0"], "--intervals"),
    (["bench", "--select", "("], "--select"),
])
def test_bad_settings_are_one_line_naming_the_flag(capsys, argv, flag):
    code, out, err = cli(capsys, *argv)
    assert code == 2 and out == ""
    one_line(err, flag)


def test_bad_settings_from_python():
    from dyngen.shoot import ShootConfig
    from dyngen.synthesize import SynthesisConfig

    for bad in (math.inf, 0.0, -1.0, math.nan):
        with pytest.raises(ShootingError, match="`tol`"):
            ShootConfig(tol=bad)
    with pytest.raises(ValueError, match="`scan_points`"):
        SynthesisConfig(scan_points=1)


@pytest.mark.parametrize("method", ["bisection", "newton"])
@pytest.mark.parametrize("tol", [1e-4, 1e-8, 1e-12])
def test_every_method_honours_tol(capsys, method, tol):
    """converged <=> the reported residual is within --tol; the same motion as Newton's."""
    code, out, err = cli(capsys, *SHOOT, "--method", method, "--tol", tol, "--json")
    doc = json.loads(out)
    assert code == 0, err
    assert doc["status"] == "converged"
    assert max(abs(r) for r in doc["residual"]) <= tol
    assert doc["T"] == pytest.approx(POLAR_P0_T, abs=1e-4)


def test_bisection_and_newton_agree_at_a_tight_tol(capsys):
    """Two independent solvers of the same equation F(q^s) = q^f: the same motion."""
    T = {}
    for method in ("bisection", "newton"):
        code, out, err = cli(capsys, *SHOOT, "--method", method, "--tol", "1e-12", "--json")
        assert code == 0, err
        T[method] = json.loads(out)["T"]
    assert abs(T["bisection"] - T["newton"]) < 1e-9


def test_status_follows_the_evidence(compiled_models):
    from dyngen.shoot import ShootConfig, shoot

    polar = compiled_models("polar")
    for method in ("newton", "bisection"):
        for tol in (1e-14, 1e-9):
            res = shoot(polar, (0, 1), (1.0005,), config=ShootConfig(method=method, tol=tol, max_iterations=4))
            assert res.success == (res.max_residual <= tol), (method, tol, res.status, res.max_residual)


# ------------------------------------------------------ class 6: unwritable outputs

SIMULATE = ["simulate", "polar", "--order", "1,2", "--start", "1.011", "--switch", "1.151,0.326"]


def test_unwritable_plot_keeps_the_result(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    code, out, err = cli(capsys, *SIMULATE, "--plot", blocker / "x.png")
    assert code == 2  # the result printed, then the output error
    assert "T = 2.12" in out  # the paper's row 7: T = 2.121 s, printed before the error
    one_line(err, "--plot", "cannot write")
    code, out, err = cli(capsys, *SIMULATE, "--plot", blocker / "x.png", "--json")
    assert code == 2  # the result printed, then the output error
    doc = json.loads(out)
    assert abs(doc["T"] - 2.121) < 1e-3 and doc["figures"] == []
    one_line(err, "--plot")


def test_plot_into_an_existing_directory_prints_the_path_written(tmp_path, capsys):
    code, out, err = cli(capsys, *SIMULATE, "--plot", tmp_path)
    assert code == 0, err
    written = Path(out.strip().splitlines()[-1].removeprefix("figure: "))
    assert written == tmp_path / "polar_motion.png" and written.stat().st_size > 10_000
    code, out, err = cli(capsys, *SIMULATE, "--plot", tmp_path / "motion.gif")
    assert code == 2 and out == ""
    one_line(err, "--plot", "unknown extension '.gif'")


def test_inputs_are_never_overwritten(tmp_path, capsys):
    model = polar_file(tmp_path, filename="model.csv")  # a model file whose name looks like an output
    before = model.read_text()
    code, out, err = cli(capsys, "optimize", model, "--orders", "1,2", "--csv", model)
    assert code == 2
    one_line(err, "--csv", "is an input")
    assert model.read_text() == before


def test_output_directory_that_is_a_file(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    code, out, err = cli(capsys, "bench", "--output", blocker)
    assert code == 2 and out == ""
    one_line(err, "--output", "is a file")
    code, out, err = cli(capsys, "bench", "--output", blocker / "sub")
    assert code == 2
    one_line(err, "--output", "not writable")
    code, out, err = cli(capsys, "derive", "polar", "--output", blocker)
    assert code == 2
    one_line(err, "--output", "is a file")
    code, out, err = cli(capsys, "derive", "polar", "--output", blocker / "sub", "--json")
    assert code == 2  # the result printed, then the output error
    assert json.loads(out)["coordinates"] == ["q1", "q2"] and json.loads(out)["sources_written"] == []
    one_line(err, "--output", "cannot write")


# ----------------------------------------- fuzzing: the parser against a plain evaluator

class _Undefined(Exception):
    """The plain evaluator has no real value here (overflow, domain, division by zero)."""


class _Underflow(Exception):
    """A product or power underflowed in floats (exact arithmetic keeps a nonzero value)."""


def _plain(tree, point, scale):
    """Evaluate a generated tree in floats, recursively (trees are small); scale[0] records the
    largest magnitude seen, for the comparison's tolerance."""
    kind = tree[0]
    try:
        a = b = None
        if kind == "num":
            value = float(tree[1])
        elif kind == "var":
            value = point[tree[1]]
        elif kind == "neg":
            value = -_plain(tree[1], point, scale)
        elif kind == "fun":
            value = {"sin": math.sin, "cos": math.cos, "exp": math.exp, "sqrt": math.sqrt,
                     "log": math.log, "atan": math.atan}[tree[1]](_plain(tree[2], point, scale))
        else:
            a, b = _plain(tree[1], point, scale), _plain(tree[2], point, scale)
            value = {"+": a + b, "-": a - b, "*": a * b}.get(kind) if kind in "+-*" else (
                a / b if kind == "/" else math.pow(a, b))
    except (OverflowError, ValueError, ZeroDivisionError):
        raise _Undefined from None
    if not math.isfinite(value):
        raise _Undefined
    if kind in ("*", "/", "pow") and 0 < abs(value) < 1e-290 or (value == 0 and kind in ("*", "/") and a and b) \
            or (value == 0 and kind == "pow" and a):
        raise _Underflow  # floats lose what exact arithmetic keeps: no comparison possible
    scale[0] = max(scale[0], abs(value))
    return value


def _text(tree) -> str:
    kind = tree[0]
    if kind == "num":
        return repr(tree[1]) if math.copysign(1.0, tree[1]) > 0 else f"({tree[1]!r})"
    if kind == "var":
        return tree[1]
    if kind == "neg":
        return f"(-{_text(tree[1])})"
    if kind == "fun":
        return f"{tree[1]}({_text(tree[2])})"
    return f"({_text(tree[1])} {'**' if kind == 'pow' else kind} {_text(tree[2])})"


_leaves = st.one_of(
    st.tuples(st.just("num"), st.integers(-20, 20)),
    st.tuples(st.just("num"), st.floats(-1e3, 1e3, allow_nan=False).map(lambda v: round(v, 3))),
    st.tuples(st.just("num"), st.sampled_from([1e308, 1e-300, 1e200, 0.0])),
    st.tuples(st.just("var"), st.sampled_from(["x", "y"])),
)
def _extend(sub):
    return st.one_of(
        st.tuples(st.sampled_from(["+", "-", "*", "/"]), sub, sub),
        st.tuples(st.just("pow"), sub, st.one_of(st.tuples(st.just("num"), st.integers(-6, 6)), sub)),
        st.tuples(st.just("neg"), sub),
        st.tuples(st.just("fun"), st.sampled_from(["sin", "cos", "exp", "sqrt", "log", "atan"]), sub))


_trees = st.recursive(_leaves, _extend, max_leaves=25)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tree=_trees)
def test_parser_agrees_with_a_plain_evaluator_or_refuses(tree):
    text = _text(tree)
    point = {"x": 0.75, "y": 1.25}
    t0 = time.perf_counter()
    try:
        expr = parse_expression(text, NAMES)
    except ExpressionError:
        assert time.perf_counter() - t0 < 2.0
        return
    assert time.perf_counter() - t0 < 2.0
    scale = [1.0]
    try:
        expected = _plain(tree, point, scale)
    except _Undefined:
        if "'var'" not in repr(tree):  # a constant without a real value must have been refused
            raise AssertionError(f"accepted {text} = {expr}")
        return
    except _Underflow:
        return
    value = complex(expr.xreplace({NAMES[k]: sp.Float(v) for k, v in point.items()}).evalf(30))
    assert abs(value.imag) <= 1e-9 * scale[0]
    assert abs(value.real - expected) <= 1e-9 * scale[0], (text, value, expected)


def test_non_ascii_in_expressions_is_refused():
    """Python reads the ligature fi as fi: a declared parameter fi must not be reached that way."""
    with pytest.raises(ExpressionError, match=r"non-ASCII character '\ufb01' at column 1"):
        parse_expression("\ufb01*x", {**NAMES, "fi": sp.Symbol("fi", real=True)})


def test_long_values_are_quoted_short(tmp_path, capsys):
    path = polar_file(tmp_path)
    path.write_text(path.read_text().replace("upper = [600.0, 500.0]", "upper = [" + ", ".join(['"x"'] * 20000) + "]"))
    code, out, err = cli(capsys, "derive", path)
    assert code == 2
    assert len(one_line(err, "[actuators].upper: expected a list of numbers")) < 600


def test_integrator_ranges_hold_from_python_too():
    from dyngen.shoot import ShootConfig
    from dyngen.simulate import SimulateConfig

    with pytest.raises(ShootingError, match=r"`simulate.atol`: expected a number in \[1e-16"):
        ShootConfig(simulate=SimulateConfig(atol=1e-300))


def test_python_api_numbers_are_checked():
    from dyngen.model import make_model

    common = dict(upper=[1.0], lower=[-1.0], start=[0.0], target=[1.0], kinetic="q1_dot**2/2")
    for key, value, fragment in (("start", [math.nan], r"\[task\].start: values must be finite"),
                                 ("upper", [math.inf], r"\[actuators\].upper: values must be finite"),
                                 ("upper", ["a"], r"\[actuators\].upper: expected a list of numbers")):
        with pytest.raises(ModelError, match=fragment):
            make_model("m", ["q1"], **dict(common, **{key: value}))


def test_derivation_budget_from_the_command_line(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("DYNGEN_DERIVE_BUDGET", "0.01")
    path = polar_file(tmp_path, potential="sin(" * 40 + "q1" + ")" * 40)
    code, out, err = cli(capsys, "derive", path)
    assert code == 2 and out == ""
    one_line(err, "derivation of hostile exceeded its time budget of 0.01 s", "DYNGEN_DERIVE_BUDGET=<seconds>")
