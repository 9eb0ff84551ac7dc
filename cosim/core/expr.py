"""Numbers as people type them: a float literal or a small arithmetic expression of numbers,
``pi``, ``e``, ``inf`` and ``nan`` (``pi/3``, ``3/pi``, ``1/3``, ``-inf``, ``2**-10``).

At most :data:`MAX_LENGTH` characters: a longer text is refused before it is parsed (Python's
parser recurses once per operator, and 3,000 of them exhaust its stack).

No dependency beyond the standard library, so that the libcosim runner (its own process,
without FMPy) reads values exactly as the master does.
"""
from __future__ import annotations

import ast
import math
import operator as _op

NAMES = {"pi": math.pi, "e": math.e, "inf": math.inf, "nan": math.nan}
#: the longest text read as an expression [characters]
MAX_LENGTH = 200
_OPS = {ast.Add: _op.add, ast.Sub: _op.sub, ast.Mult: _op.mul, ast.Div: _op.truediv,
        ast.Pow: _op.pow, ast.USub: _op.neg, ast.UAdd: _op.pos}


def shown(text) -> str:
    """``text`` quoted for a message, cut to 40 characters (a 6,000-character value would
    make the message unreadable)."""
    text = str(text)
    return repr(text) if len(text) <= 40 else f"{text[:40]!r}... ({len(text)} characters)"


def too_long(text):
    """The refusal of a ``text`` longer than :data:`MAX_LENGTH` characters, else None."""
    if len(str(text).strip()) > MAX_LENGTH:
        return (f"{shown(text)} is longer than the {MAX_LENGTH} characters a number or "
                "expression may have; give the number itself")
    return None


def evaluate(text: str) -> float:
    """The value of ``text``; ValueError when it is not such an expression (or is longer than
    :data:`MAX_LENGTH` characters, overflows, divides by zero or is not a real number)."""
    refusal = too_long(text)
    if refusal:
        raise ValueError(refusal)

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
        raise ValueError(f"{shown(text)} is not a number or an expression of numbers")
    try:
        value = ev(ast.parse(str(text).strip(), mode="eval"))
    except (SyntaxError, ZeroDivisionError, OverflowError, TypeError, RecursionError,
            MemoryError) as err:
        raise ValueError(f"{shown(text)} is not a number or an expression of numbers") from err
    if not isinstance(value, float):          # (-8)**0.5 is complex
        raise ValueError(f"{shown(text)} is not a real number")
    return value
