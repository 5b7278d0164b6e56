"""sympy expressions -> CasADi SX, on the shared expression DAG (no tree walks).

Used by :mod:`dyngen.derive` (to evaluate M at the task's start) and by
:mod:`dyngen.codegen` (the closed-form functions); neither imports the other.
"""
from __future__ import annotations

from functools import lru_cache

import sympy as sp

from .errors import CodegenError

@lru_cache(maxsize=1)
def _unary() -> dict:
    import casadi as ca

    return {
        sp.sin: ca.sin, sp.cos: ca.cos, sp.tan: ca.tan, sp.asin: ca.asin, sp.acos: ca.acos,
        sp.atan: ca.atan, sp.sinh: ca.sinh, sp.cosh: ca.cosh, sp.tanh: ca.tanh, sp.exp: ca.exp,
        sp.log: ca.log, sp.Abs: ca.fabs, sp.sign: ca.sign,
    }


def sympy_to_casadi(exprs: list[sp.Expr], symbols: dict[sp.Symbol, object]) -> list:
    """Translate sympy expressions to CasADi SX, sharing common subtrees.

    ``symbols`` maps every free symbol to an SX variable or a number. Iterative (no
    recursion limit) and memoized on sympy nodes, so DAG-shaped expressions from the
    recursive formulation stay linear in size.
    """
    memo: dict = {}
    roots = [sp.sympify(e) for e in exprs]
    for node in postorder(roots):
        memo[node] = _node_to_casadi(node, memo, symbols)
    return [memo[r] for r in roots]


def _node_to_casadi(node: sp.Basic, memo: dict, symbols: dict):
    import casadi as ca

    if node.is_Symbol:
        if node not in symbols:
            raise CodegenError(f"symbol {node} has no value")
        return ca.SX(symbols[node]) if isinstance(symbols[node], (int, float)) else symbols[node]
    if node.is_Number or node is sp.pi or node is sp.E:
        return ca.SX(float(node))
    args = [memo[a] for a in node.args]
    if node.is_Add:
        total = args[0]
        for a in args[1:]:
            total = total + a
        return total
    if node.is_Mul:
        prod = args[0]
        for a in args[1:]:
            prod = prod * a
        return prod
    if node.is_Pow:
        base, expo = node.args
        if expo == sp.Rational(1, 2):
            return ca.sqrt(args[0])
        if expo.is_Integer and abs(int(expo)) <= 4:
            k = abs(int(expo))
            value = args[0] if k == 1 else (args[0] * args[0] if k == 2 else ca.power(args[0], k))
            return 1 / value if int(expo) < 0 else value
        return ca.power(args[0], args[1])
    if node.func == sp.atan2:
        return ca.atan2(args[0], args[1])
    if node.func in _unary():
        return _unary()[node.func](args[0])
    raise CodegenError(f"cannot translate {node.func.__name__} to CasADi (in {node})")


def postorder(exprs):
    """Every distinct node of the expressions, children before parents, each once.

    Iterative and linear in the size of the shared DAG (printing or ``subs`` would walk the
    trees, which grow exponentially with the links of a serial arm)."""
    seen: set = set()
    for root in exprs:
        stack = [(sp.sympify(root), False)]
        while stack:
            node, expanded = stack.pop()
            if expanded:
                yield node
                continue
            if node in seen:
                continue
            seen.add(node)
            stack.append((node, True))
            stack.extend((a, False) for a in reversed(node.args) if a not in seen)


def casadi_to_sympy(function, inputs: list[list[sp.Symbol]]) -> list[list[sp.Expr]]:
    """The outputs of an SX ``casadi.Function`` as sympy expressions, one list per output.

    ``inputs`` gives a sympy symbol per nonzero of each input. Walks the function's
    instruction list once, so shared subexpressions stay shared (linear in its size).
    """
    import casadi as ca

    def add(a, b):  # unevaluated (no assumption queries) unless both are numbers
        return a + b if a.is_Number and b.is_Number else sp.Add(a, b, evaluate=False)

    def mul(a, b):
        return a * b if a.is_Number and b.is_Number else sp.Mul(a, b, evaluate=False)

    def neg(a):
        return -a if a.is_Number else sp.Mul(sp.Integer(-1), a, evaluate=False)

    def power(a, b):
        return a ** b if a.is_Number and b.is_Number else sp.Pow(a, b, evaluate=False)

    binary = {ca.OP_ADD: add, ca.OP_SUB: lambda a, b: add(a, neg(b)), ca.OP_MUL: mul,
              ca.OP_DIV: lambda a, b: mul(a, power(b, sp.Integer(-1))),
              ca.OP_POW: power, ca.OP_CONSTPOW: power,
              ca.OP_ATAN2: sp.atan2, ca.OP_FMIN: sp.Min, ca.OP_FMAX: sp.Max}
    unary = {ca.OP_NEG: neg, ca.OP_SQ: lambda a: power(a, sp.Integer(2)), ca.OP_TWICE: lambda a: mul(sp.Integer(2), a),
             ca.OP_SIN: sp.sin, ca.OP_COS: sp.cos, ca.OP_TAN: sp.tan, ca.OP_SQRT: sp.sqrt,
             ca.OP_EXP: sp.exp, ca.OP_LOG: sp.log, ca.OP_SIGN: sp.sign, ca.OP_FABS: sp.Abs,
             ca.OP_INV: lambda a: power(a, sp.Integer(-1)), ca.OP_ASSIGN: lambda a: a}
    work: dict[int, sp.Expr] = {}
    out = [[sp.Integer(0)] * function.nnz_out(i) for i in range(function.n_out())]
    for k in range(function.n_instructions()):
        op = function.instruction_id(k)
        o, i = function.instruction_output(k), function.instruction_input(k)
        if op == ca.OP_CONST:
            x = function.instruction_constant(k)
            work[o[0]] = sp.Integer(int(x)) if float(x).is_integer() else sp.Float(x)
        elif op == ca.OP_INPUT:
            work[o[0]] = inputs[i[0]][i[1]]
        elif op == ca.OP_OUTPUT:
            out[o[0]][o[1]] = work[i[0]]
        elif op in binary:
            work[o[0]] = binary[op](work[i[0]], work[i[1]])
        elif op in unary:
            work[o[0]] = unary[op](work[i[0]])
        else:
            raise CodegenError(f"cannot translate CasADi operation {op} of {function.name()} to sympy")
    return out
