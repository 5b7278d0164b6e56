"""Safe parsing of model expressions into sympy, without eval of Python.

Only numbers, declared names, ``+ - * / **``, unary minus and a fixed set of elementary
functions are accepted. Anything else (attribute access, subscripts, lambdas, keyword
arguments, strings, comparisons, ``__import__``) is rejected with a one-line message.
"""
from __future__ import annotations

import ast
from typing import Mapping

import sympy as sp

FUNCTIONS: dict[str, object] = {
    "sin": sp.sin, "cos": sp.cos, "tan": sp.tan, "asin": sp.asin, "acos": sp.acos,
    "atan": sp.atan, "atan2": sp.atan2, "sinh": sp.sinh, "cosh": sp.cosh, "tanh": sp.tanh,
    "exp": sp.exp, "log": sp.log, "sqrt": sp.sqrt, "abs": sp.Abs, "Abs": sp.Abs,
    "sign": sp.sign,
}
CONSTANTS: dict[str, sp.Expr] = {"pi": sp.pi}

_BINARY = {
    ast.Add: lambda a, b: a + b,
    ast.Sub: lambda a, b: a - b,
    ast.Mult: lambda a, b: a * b,
    ast.Div: lambda a, b: a / b,
    ast.Pow: lambda a, b: a ** b,
}


class ExpressionError(ValueError):
    """An expression is not valid; the message says why (without location)."""


def parse_expression(text: str, names: Mapping[str, sp.Symbol]) -> sp.Expr:
    """Parse ``text`` into a sympy expression over ``names`` (name -> symbol).

    Raises
    ------
    ExpressionError
        On a syntax error, an unknown name or any construct beyond arithmetic and the
        elementary functions in ``FUNCTIONS``.
    """
    if not isinstance(text, (str, int, float)) or isinstance(text, bool):
        raise ExpressionError(f"expected an expression string, got {type(text).__name__}")
    if isinstance(text, (int, float)):
        return sp.Float(text) if isinstance(text, float) else sp.Integer(text)
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError as exc:
        raise ExpressionError(f"syntax error in {text!r} at column {exc.offset}") from None
    return _convert(tree.body, names, text)


def _convert(node: ast.AST, names: Mapping[str, sp.Symbol], text: str) -> sp.Expr:
    if isinstance(node, ast.Constant):
        if isinstance(node.value, bool) or not isinstance(node.value, (int, float)):
            raise ExpressionError(f"only numeric constants are allowed, got {node.value!r} in {text!r}")
        return sp.Integer(node.value) if isinstance(node.value, int) else sp.Float(node.value)
    if isinstance(node, ast.Name):
        if node.id in names:
            return names[node.id]
        if node.id in CONSTANTS:
            return CONSTANTS[node.id]
        raise ExpressionError(f"unknown name {node.id!r} in {text!r}")
    if isinstance(node, ast.BinOp) and type(node.op) in _BINARY:
        return _BINARY[type(node.op)](_convert(node.left, names, text), _convert(node.right, names, text))
    if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        operand = _convert(node.operand, names, text)
        return -operand if isinstance(node.op, ast.USub) else operand
    if isinstance(node, ast.Call):
        if not isinstance(node.func, ast.Name) or node.func.id not in FUNCTIONS:
            what = node.func.id if isinstance(node.func, ast.Name) else ast.unparse(node.func)
            raise ExpressionError(f"function {what!r} is not allowed in {text!r} "
                                  f"(allowed: {', '.join(sorted(FUNCTIONS))})")
        if node.keywords:
            raise ExpressionError(f"keyword arguments are not allowed in {text!r}")
        args = [_convert(a, names, text) for a in node.args]
        try:
            return FUNCTIONS[node.func.id](*args)
        except TypeError:
            raise ExpressionError(f"wrong number of arguments to {node.func.id!r} in {text!r}") from None
    raise ExpressionError(f"{type(node).__name__} is not allowed in {text!r}; "
                          "use numbers, declared names, + - * / ** and elementary functions")
