"""Safe parsing of model expressions into sympy, without eval of Python; the rules for names.

Only numbers, declared names, ``+ - * / **``, unary minus and a fixed set of elementary
functions are accepted. Anything else (attribute access, subscripts, lambdas, keyword
arguments, strings, comparisons, ``__import__``) is rejected with a one-line message.

Hostile or careless text is stopped before sympy sees it. The limits (module constants):

- ``MAX_CHARS`` characters per expression and ``MAX_NODES`` syntax-tree nodes;
- ``MAX_DEPTH`` levels of nesting, where a chain of ``+``/``-`` or of ``*``/``/`` counts as
  one level (a sum of thousands of terms is fine; the translation is iterative);
- every constant subexpression must be a finite real double: ``1e309``, ``1/0``,
  ``exp(1000)`` or ``sqrt(-1)`` are rejected;
- a constant exponent must satisfy ``|e| <= MAX_EXPONENT`` (``MAX_CONSTANT_EXPONENT`` when
  the base is a constant too, whose power must then be a finite double), so ``9**9**9**9``
  and ``10**100000`` are refused at once instead of being computed exactly.

Messages quote at most ``QUOTE_CHARS`` characters of the offending expression.
"""
from __future__ import annotations

import ast
import keyword
import math
import re
import unicodedata
from typing import Iterable, Mapping

import sympy as sp

FUNCTIONS: dict[str, object] = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
    "atan": sp.atan, "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs, "Abs": sp.Abs,
    "sign": sp.sign,
}
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}
# Float versions of FUNCTIONS, for the constant checks (raise on overflow or a domain error).
_FLOAT_FUNCTIONS = {
    "sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
    "atan": math.atan, "atan2": math.atan2, "sinh": math.sinh, "cosh": math.cosh, "tanh": math.tanh,
    "exp": math.exp, "log": math.log, "sqrt": math.sqrt, "abs": abs, "Abs": abs,
    "sign": lambda v: float((v > 0) - (v < 0)),
}

MAX_CHARS = 100_000
MAX_NODES = 50_000
MAX_DEPTH = 100
MAX_EXPONENT = 100
MAX_CONSTANT_EXPONENT = 1100  # beyond it a constant power over- or underflows a double
QUOTE_CHARS = 200
MAX_NAME_LENGTH = 64

# Names an expression or the generated code gives a meaning of its own: the functions and
# constants above, what sympy prints for its special numbers, C and Python keywords.
SYMPY_ATOMS = {"oo", "nan", "zoo", "inf"}  # E and I stay usable (Young's modulus, inertia)
C_KEYWORDS = {
    "auto", "break", "case", "char", "const", "continue", "default", "do", "double", "else", "enum",
    "extern", "float", "for", "goto", "if", "inline", "int", "long", "register", "restrict", "return",
    "short", "signed", "sizeof", "static", "struct", "switch", "typedef", "union", "unsigned", "void",
    "volatile", "while", "alignas", "alignof", "bool", "constexpr", "false", "nullptr",
    "static_assert", "thread_local", "true", "typeof", "typeof_unqual",
}
RESERVED_NAMES = frozenset(FUNCTIONS) | frozenset(CONSTANTS) | SYMPY_ATOMS | C_KEYWORDS | frozenset(keyword.kwlist)
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


_NONFINITE = {sp.nan, sp.oo, -sp.oo, sp.zoo}


class ExpressionError(ValueError):
    """An expression is not valid; the message says why (without location)."""


def quote(text: str, limit: int = QUOTE_CHARS) -> str:
    """``repr`` of ``text``, shortened to about ``limit`` characters for messages."""
    text = str(text)
    if len(text) <= limit:
        return repr(text)
    return repr(text[:limit]) + f"... ({len(text)} characters)"


def name_problem(name: object) -> str | None:
    """Why ``name`` cannot name a coordinate, parameter or model; None if it can.

    A name must be an ASCII C identifier (``[A-Za-z_][A-Za-z0-9_]*``) of at most
    ``MAX_NAME_LENGTH`` characters, must not start with ``_`` or contain ``__`` (reserved in
    C), must not change under Unicode NFKC normalisation, and must not be a reserved name
    (``RESERVED_NAMES``: the expression functions and constants, sympy's printed atoms, C and
    Python keywords).
    """
    if not isinstance(name, str):
        return f"expected a name (string), got {type(name).__name__}"
    shown = quote(name, 80)
    if unicodedata.normalize("NFKC", name) != name:
        return (f"{shown} reads as {unicodedata.normalize('NFKC', name)!r} after Unicode NFKC "
                "normalisation; write it in plain ASCII")
    if not _C_IDENTIFIER.match(name):
        return f"{shown} is not a C identifier (ASCII letters, digits and '_', not starting with a digit)"
    if len(name) > MAX_NAME_LENGTH:
        return f"{shown} is longer than {MAX_NAME_LENGTH} characters"
    if name.startswith("_") or "__" in name:
        return f"{shown}: names starting with '_' or containing '__' are reserved"
    if name in RESERVED_NAMES:
        return f"{shown} is reserved (a function, constant or keyword)"
    return None


def parse_expression(text: str, names: Mapping[str, sp.Symbol]) -> sp.Expr:
    """Parse ``text`` into a sympy expression over ``names`` (name -> symbol).

    Raises
    ------
    ExpressionError
        On a syntax error, an unknown name, any construct beyond arithmetic and the
        elementary functions in ``FUNCTIONS``, or an expression beyond the limits of the
        module docstring.
    """
    if not isinstance(text, (str, int, float)) or isinstance(text, bool):
        raise ExpressionError(f"expected an expression string, got {type(text).__name__}")
    if isinstance(text, (int, float)):
        if not math.isfinite(text) or abs(text) > 1e308:
            raise ExpressionError(f"a number must be finite, got {text!r}")
        return sp.Float(text) if isinstance(text, float) else sp.Integer(text)
    if len(text) > MAX_CHARS:
        raise ExpressionError(f"expression of {len(text)} characters is longer than the limit of {MAX_CHARS}: "
                              f"{quote(text)}")
    if not text.isascii():  # Python would NFKC-normalise identifiers: the ligature fi would read as fi
        column, char = next((k, c) for k, c in enumerate(text) if not c.isascii())
        raise ExpressionError(f"non-ASCII character {char!r} at column {column + 1} in {quote(text)}; "
                              "write expressions in plain ASCII")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        if "too many nested" in str(exc):
            raise ExpressionError(f"too deeply nested (parentheses) in {quote(text)}") from None
        raise ExpressionError(f"syntax error ({exc.msg[:100]}) in {quote(text)} at column {exc.offset}") from None
    except (MemoryError, RecursionError):  # the parser's own stack: long chains of unary signs or **
        raise ExpressionError(f"too deeply nested for the parser (e.g. a long chain of signs or **) in "
                              f"{quote(text)}") from None
    except ValueError as exc:  # e.g. an integer literal of more than 4300 digits
        raise ExpressionError(f"{exc} in {quote(text)}") from None
    expr = _Translator(names, text).run(tree.body)
    bad = nonfinite_atoms([expr])
    if bad:
        raise ExpressionError(f"evaluates to a non-finite value ({', '.join(bad)}) in {quote(text)}")
    return expr


def nonfinite_atoms(exprs: Iterable) -> list[str]:
    """The non-finite numbers (``nan``, ``oo``, ``-oo``, ``zoo``) inside the expressions.

    Walks the shared expression graph once per node, iteratively (serial-arm equations are
    DAGs that would be exponential as trees)."""
    found: set[str] = set()
    seen: set = set()
    stack = [sp.sympify(e) for e in exprs]
    while stack:
        node = stack.pop()
        if node in seen:
            continue
        seen.add(node)
        if node.is_Number or node is sp.zoo:
            if node in _NONFINITE or (node.is_Float and not math.isfinite(float(node))):
                found.add(str(node))
            continue
        stack.extend(node.args)
    return sorted(found)


def _op_kind(node: ast.AST) -> str | None:
    """The associative chain a node belongs to: 'add' (+ -), 'mul' (* /) or None."""
    if isinstance(node, ast.BinOp):
        if isinstance(node.op, (ast.Add, ast.Sub)):
            return "add"
        if isinstance(node.op, (ast.Mult, ast.Div)):
            return "mul"
    return None


class _Translator:
    """Iterative translation of a Python syntax tree into sympy, with the limits checked on the
    syntax tree (before sympy builds anything) and the constant values tracked as floats."""

    def __init__(self, names: Mapping[str, sp.Symbol], text: str):
        self.names, self.text = names, text

    def fail(self, what: str):
        raise ExpressionError(f"{what} in {quote(self.text)}")

    def run(self, root: ast.AST) -> sp.Expr:
        self._check_shape(root)
        # Post-order over "chain" nodes: a maximal +/- or */ chain is one node with many operands.
        results: dict[int, tuple[sp.Expr, float | None]] = {}
        stack: list[tuple[ast.AST, bool]] = [(root, False)]
        while stack:
            node, ready = stack.pop()
            children = self._children(node)
            if not ready:
                stack.append((node, True))
                stack.extend((c, False) for c, _ in reversed(children) if id(c) not in results)
                continue
            results[id(node)] = self._build(node, [(results[id(c)], tag) for c, tag in children])
        return results[id(root)][0]

    def _check_shape(self, root: ast.AST) -> None:
        """Node count and chain-collapsed depth, iteratively."""
        count = 0
        stack = [(root, 1)]
        while stack:
            node, depth = stack.pop()
            count += 1
            if count > MAX_NODES:
                self.fail(f"more than {MAX_NODES} syntax nodes")
            if depth > MAX_DEPTH:
                self.fail(f"nested deeper than {MAX_DEPTH} levels")
            kind = _op_kind(node)
            for child in ast.iter_child_nodes(node):
                if isinstance(child, (ast.expr_context, ast.operator, ast.unaryop)) or (
                        isinstance(node, ast.Call) and child is node.func):
                    continue
                same = kind is not None and _op_kind(child) == kind
                stack.append((child, depth if same else depth + 1))

    def _children(self, node: ast.AST) -> list[tuple[ast.AST, object]]:
        """Operands to translate first, each with a tag (sign or power of a chain operand)."""
        kind = _op_kind(node)
        if kind is not None:
            # Flatten the left spine (a + b - c parses as ((a + b) - c)); a parenthesised right
            # operand is a chain of its own, so constants are combined in the written order.
            operands: list[tuple[ast.AST, object]] = []
            current = node
            while _op_kind(current) == kind:
                inverse = isinstance(current.op, (ast.Sub, ast.Div))
                operands.append((current.right, -1 if inverse else 1))
                current = current.left
            operands.append((current, 1))
            return operands[::-1]
        if isinstance(node, ast.BinOp):
            return [(node.left, None), (node.right, None)]
        if isinstance(node, ast.UnaryOp):
            return [(node.operand, None)]
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS \
                and not node.keywords:
            return [(a, None) for a in node.args]
        return []

    def _build(self, node: ast.AST, args: list) -> tuple[sp.Expr, float | None]:
        kind = _op_kind(node)
        if kind == "add":
            terms = [e if sign > 0 else -e for (e, _), sign in args]
            value = None
            if all(v is not None for (_, v), _ in args):
                try:
                    value = self._finite(math.fsum(v if sign > 0 else -v for (_, v), sign in args))
                except OverflowError:
                    self.fail("a constant subexpression overflows a double")
            return sp.Add(*terms), value
        if kind == "mul":
            factors, value = [], 1.0
            for (e, v), power in args:
                if power < 0:
                    if v == 0.0 or e == 0:
                        self.fail("division by zero")
                    factors.append(1 / e)
                else:
                    factors.append(e)
                if value is not None and v is not None:
                    value = self._finite(value / v if power < 0 else value * v)
                else:
                    value = None
            return sp.Mul(*factors), value
        args = [result for result, _ in args]  # outside a chain the tags are None
        if isinstance(node, ast.Constant):
            return self._constant(node)
        if isinstance(node, ast.Name):
            if node.id in self.names:
                return self.names[node.id], None
            if node.id in CONSTANTS:
                return CONSTANTS[node.id], float(CONSTANTS[node.id])
            self.fail(f"unknown name {node.id!r}")
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Pow):
            return self._power(*args)
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            (e, v), = args
            if isinstance(node.op, ast.USub):
                return -e, None if v is None else -v
            return e, v
        if isinstance(node, ast.Call):
            return self._call(node, args)
        self.fail(f"{type(node).__name__} is not allowed; use numbers, declared names, + - * / ** "
                  "and elementary functions")

    def _finite(self, value: float) -> float:
        if not math.isfinite(value):
            self.fail("a constant subexpression overflows a double")
        return value

    def _constant(self, node: ast.Constant) -> tuple[sp.Expr, float]:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(f"only numeric constants are allowed, got {quote(repr(value), 60)}")
        if isinstance(value, float):
            if not math.isfinite(value):
                self.fail("a numeric literal overflows a double (its magnitude is above 1.8e308)")
            return sp.Float(value), value
        if abs(value) > 1e308:
            self.fail("an integer literal overflows a double (its magnitude is above 1e308)")
        return sp.Integer(value), float(value)

    def _power(self, base, exponent) -> tuple[sp.Expr, float | None]:
        (b, bv), (e, ev) = base, exponent
        limit = MAX_EXPONENT if bv is None else MAX_CONSTANT_EXPONENT
        if ev is not None and abs(ev) > limit:
            self.fail(f"the exponent {ev:.6g} exceeds the limit |exponent| <= {limit}"
                      + ("" if bv is None else " of a constant power"))
        value = None
        if bv is not None and ev is not None:
            try:
                value = self._finite(math.pow(bv, ev))
            except OverflowError:
                self.fail("a constant power overflows a double")
            except (ValueError, ZeroDivisionError):
                self.fail(f"the constant power {bv:g}**{ev:g} is not a real number")
        return b ** e, value

    def _call(self, node: ast.Call, args) -> tuple[sp.Expr, float | None]:
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            self.fail(f"function {quote(what, 60)} is not allowed (allowed: {', '.join(sorted(FUNCTIONS))})")
        if node.keywords:
            self.fail("keyword arguments are not allowed")
        name = node.func.id
        exprs = [e for e, _ in args]
        try:
            result = FUNCTIONS[name](*exprs)
        except TypeError:
            self.fail(f"wrong number of arguments to {name!r}")
        values = [v for _, v in args]
        value = None
        if all(v is not None for v in values):
            try:
                value = self._finite(float(_FLOAT_FUNCTIONS[name](*values)))
            except OverflowError:
                self.fail(f"the constant {name}(...) overflows a double")
            except (ValueError, ZeroDivisionError):
                self.fail(f"the constant {name}(...) is not a real number (outside its domain)")
        return result, value


def check_finite_equations(where: str, mass_matrix, bias) -> None:
    """Raise :class:`dyngen.errors.ModelError` if the derived M or N contains nan, oo or zoo.

    ``where`` starts the message (file and field). Called at the end of the derivation, so a
    model whose expressions are finite one by one but whose derivatives are not (``sqrt(q1)``
    differentiated at a singular form, ``0*oo``) is refused instead of simulated."""
    from .errors import ModelError

    for label, exprs in (("mass matrix M", mass_matrix), ("bias N", bias)):
        bad = nonfinite_atoms(list(exprs))
        if bad:
            raise ModelError(f"{where}: the derived {label} contains non-finite values ({', '.join(bad)}); "
                             "check the expressions for divisions by zero or overflowing constants")
