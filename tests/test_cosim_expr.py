"""Numbers as people type them (cosim/core/expr.py): what is read, and what is refused in one
line instead of a RecursionError (issue 24, case 9)."""
import math

import pytest

from cosim.core import expr


@pytest.mark.parametrize("text, value", [
    ("pi/3", math.pi / 3), ("2**-10", 2.0 ** -10), ("-inf", -math.inf), (" 1/3 ", 1 / 3),
    ("-" * 199 + "1", -1.0),                      # the longest chain of signs accepted
    ("+".join(["1"] * 100), 100.0), ("(" * 99 + "1" + ")" * 99, 1.0),
])
def test_numbers_and_expressions_are_read(text, value):
    assert expr.evaluate(text) == value


@pytest.mark.parametrize("text, match", [
    ("+".join(["1"] * 3000), r"^'1\+1\+1.*'\.\.\. \(5999 characters\) is longer than the 200 "
                             r"characters a number or expression may have; give the number "
                             r"itself$"),
    ("-" * 3000 + "1", r"\(3001 characters\) is longer than the 200 characters"),
    ("(" * 150 + "1" + ")" * 150, r"\(301 characters\) is longer than the 200"),
    ("(-8)**0.5", r"^'\(-8\)\*\*0.5' is not a real number$"),
    ("9**9**9", r"is not a number or an expression of numbers"),
    ("__import__('os')", r"is not a number or an expression of numbers"),
])
def test_what_is_not_a_number_is_refused_with_a_value_error(text, match):
    with pytest.raises(ValueError, match=match):
        expr.evaluate(text)
