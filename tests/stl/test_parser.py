"""The text parser: grammar, constants, round trip and errors."""

import math

import pytest

import stl
from stl import Always, Comparison, Eventually, Predicate, Until


def test_constants_fold():
    f = stl.parse("G(can_rzz > cos(5deg))")
    assert f == Always(Comparison("can_rzz", ">", math.cos(math.radians(5))))
    assert stl.parse("x < 2*pi/4 - -1").value == pytest.approx(math.pi / 2 + 1)
    assert stl.parse("x >= sin(30 deg)").value == pytest.approx(0.5)


def test_keywords_and_symbols_agree():
    a = stl.parse("always[0,5] (x > 1 and not y < 2) -> eventually[1,inf] z <= 0")
    b = stl.parse("G[0:5] (x > 1 & !y < 2) -> F[1,inf] z <= 0")
    assert a == b


def test_precedence():
    # prefix operators bind tightest, then U, &, |, ->
    assert stl.parse("G x > 0 & y > 0") == Always(Comparison("x", ">", 0)) & Comparison("y", ">", 0)
    assert stl.parse("x > 0 U y > 0 & z > 0") == Until(Comparison("x", ">", 0), Comparison("y", ">", 0)) & Comparison("z", ">", 0)
    assert stl.parse("a > 0 | b > 0 & c > 0") == Comparison("a", ">", 0) | (Comparison("b", ">", 0) & Comparison("c", ">", 0))


def test_python_builder_round_trip():
    x, y = Predicate("x"), Predicate("y")
    f = Always((x > 0.996) & ~(y <= 1), 0, 15) | Eventually(y > 0, 2, math.inf) >> Until(x < 1, y > 2, 1, 4)
    assert stl.parse(str(f)) == f
    assert f.signals == {"x", "y"}


def test_horizon():
    assert stl.parse("G[0,15](x > 0)").horizon == 15
    assert stl.parse("F[2,5] G[0,3] x > 0").horizon == 8
    assert stl.parse("(x > 0) U[1,4] F[0,2] y > 0").horizon == 6
    assert stl.parse("G(x > 0)").horizon == math.inf


@pytest.mark.parametrize(
    "text, column",
    [("G(x > 3 & )", 11), ("G(x 3)", 5), ("x > ", 5), ("G[0,a](x>0)", 5), ("x > 1 $", 7), ("G[5,2] x > 0", 5), ("(x > 0", 7)],
)
def test_errors_name_the_column(text, column):
    with pytest.raises(stl.STLSyntaxError) as e:
        stl.parse(text)
    assert e.value.column == column
    assert f"column {column}" in str(e.value)
    assert "^" in str(e.value)
    assert isinstance(e.value, ValueError)


def test_missing_signal_lists_known():
    import torch

    with pytest.raises(stl.MissingSignalError) as e:
        stl.parse("G(tilt < 5) & x > 0").robustness({"x": torch.zeros(3), "y": torch.zeros(3)})
    assert "tilt" in str(e.value) and "'x', 'y'" in str(e.value)


def test_long_formulas_parse_or_are_refused_clearly():
    import torch

    flat = stl.parse(" & ".join(f"(x < {i})" for i in range(1, 3001)))  # a balanced tree: no deep recursion
    assert flat.robustness({"x": torch.zeros(1, 4)}, bounds="weak").item() == 1.0
    assert stl.parse("G(x < " + " + ".join(["1"] * 3000) + ")").robustness({"x": torch.zeros(1, 2)}).item() == 3000.0
    for text, message in (("(" * 2000 + "x < 1" + ")" * 2000, "nested deeper than 100"),
                          ("G(x < " + "-" * 500 + "1)", "nested deeper than 100"),
                          (" -> ".join(["(x < 1)"] * 500), "nested deeper than 200")):
        with pytest.raises(stl.STLSyntaxError, match=message):
            stl.parse(text)
    # short chains keep their left-associated shape
    assert stl.parse("x > 1 & y > 2 & z > 3") == stl.And(stl.And(stl.parse("x > 1"), stl.parse("y > 2")), stl.parse("z > 3"))


@pytest.mark.parametrize("text, message, col", [
    ("G(x < cos(1e308*10))", "too large", 7),
    ("G(x < \u0665)", "unexpected character", 7),  # an Arabic-Indic five: ASCII digits only
    ("G(x < 1\u0665)", "unexpected character", 8),
])
def test_constants_and_digits_fail_with_a_column(text, message, col):
    with pytest.raises(stl.STLSyntaxError, match=message) as e:
        stl.parse(text)
    assert e.value.column == col


def test_past_time_operators_parse_in_both_spellings():
    from stl import Historically, Once, Since

    x, y = stl.Comparison("x", ">", 0.0), stl.Comparison("y", "<", 1.0)
    assert stl.parse("O[2,5](x > 0)") == stl.parse("once[2:5] x > 0") == Once(x, 2, 5)
    assert stl.parse("H(x > 0)") == stl.parse("historically (x > 0)") == Historically(x)
    assert stl.parse("x > 0 S[0,3] y < 1") == stl.parse("(x > 0) since[0,3] (y < 1)") == Since(x, y, 0, 3)
    assert stl.parse("H x > 0 & y < 1") == stl.And(Historically(x), y)  # prefix operators bind tightest
    assert Once(x, 0, 10).bounded_horizon == 0  # reads no future
    assert stl.parse("F[0,4] O[0,9] x > 0").bounded_horizon == 4


def test_a_malformed_past_operator_is_one_line_naming_the_column():
    cases = {"O[3,1](x > 0)": ("empty interval [3,1]", 5), "H[0,2]": ("a temporal operator (G F O H)", 7),
             "(x > 0) S": ("a temporal operator (G F O H)", 10)}
    for text, (what, col) in cases.items():
        with pytest.raises(stl.STLSyntaxError) as e:
            stl.parse(text)
        first = str(e.value).splitlines()[0]  # the message; then the formula and a caret under the column
        assert what in first and f"column {col}" in first, (text, first)
