"""Numbers as people type them: a float literal or a small arithmetic expression of numbers,
``pi``, ``e``, ``inf`` and ``nan`` (``pi/3``, ``3/pi``, ``1/3``, ``-inf``, ``2**-10``).

No dependency beyond the standard library, so that the libcosim runner (its own process,
without FMPy) reads values exactly as the master does.
"""
from __future__ import annotations

import ast
import math
import operator as _op

NAMES = {"pi": math.pi, "e": math.e, "inf": math.inf, "nan": math.nan}
_OPS = {ast.Add: _op.add, ast.Sub: _op.sub, ast.Mult: _op.mul, ast.Div: _op.truediv,
        ast.Pow: _op.pow, ast.USub: _op.neg, ast.UAdd: _op.pos}


def evaluate(text: str) -> float:
    """The value of ``text``; ValueError when it is not such an expression (or overflows,
    or divides by zero)."""
    def ev(node):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) \
                and not isinstance(node.value, bool):
            return float(node.value)
        if isinstance(node, ast.Name) and node.id in NAMES:
            return NAMES[node.id]
        if isinstance(node, ast.BinOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.UnaryOp) and type(node.op) in _OPS:
            return _OPS[type(node.op)](ev(node.operand))
        raise ValueError(f"{text!r} is not a number or an expression of numbers")
    try:
        return ev(ast.parse(str(text).strip(), mode="eval"))
    except (SyntaxError, ZeroDivisionError, OverflowError, TypeError) as err:
        raise ValueError(f"{text!r} is not a number or an expression of numbers") from err
