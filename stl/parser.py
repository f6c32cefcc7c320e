"""Text to formula.

Grammar (loosest binding first; the precedence of rtamt's grammar, checked against it)::

    formula     := or ( ('->' | 'implies') or )*                          left-assoc
    or          := and ( ('|' | 'or') and )*
    and         := until ( ('&' | 'and') until )*
    until       := unary ( ('U' | 'until' | 'S' | 'since') interval? unary )*   left-assoc
    unary       := ('!' | 'not') unary
                 | ('G' | 'always' | 'F' | 'eventually') interval? unary
                 | ('O' | 'once' | 'H' | 'historically') interval? unary      past time
                 | '(' formula ')'
                 | SIGNAL ('>' | '>=' | '<' | '<=') expr
    interval    := '[' INT (',' | ':') (INT | 'inf') ']'                   in steps
    expr        := arithmetic of numbers, + - * /, unary -, cos(), sin(), pi, and the
                   postfix unit deg (5deg == 5*pi/180), folded to one constant

Numbers are ASCII digits. Formulas nest at most ``MAX_DEPTH`` levels (parentheses and
prefix operators); a chain of more than 16 ``&`` (or ``|``) operands becomes a balanced tree
(the same robustness: min and max are associative), so long flat conjunctions parse and
evaluate without deep recursion.

Past-time operators (rtamt's): ``O[a,b] phi`` (once: phi at some step of ``[t-b, t-a]``),
``H[a,b] phi`` (historically: at every such step), ``phi S[a,b] psi`` (since: psi at some such
step t', and phi from after t' to t); steps before the trace's start do not exist.

So the prefix operators ``not``, ``G``, ``F``, ``O`` and ``H`` bind tightest (``G a & b`` is
``(G a) & b``), then ``U`` and ``S``, then ``and``, ``or`` and ``->``. When in doubt, use
parentheses: ``str(formula)`` always does, and parses back to an equal formula.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import NoReturn

from stl.errors import STLSyntaxError
from stl.formula import (
    Always,
    And,
    Comparison,
    Eventually,
    Formula,
    Historically,
    Implies,
    Not,
    Once,
    Or,
    Since,
    Until,
)

_TOKEN = re.compile(
    r"\s*(?:(?P<num>[0-9]+\.?[0-9]*(?:[eE][+-]?[0-9]+)?|\.[0-9]+(?:[eE][+-]?[0-9]+)?)"
    r"|(?P<id>[A-Za-z_][A-Za-z_0-9.]*)"
    r"|(?P<op>->|>=|<=|&&|\|\||[><!&|()\[\],:+\-*/]))"
)
_KEYWORDS = {
    "G": "G", "always": "G", "F": "F", "eventually": "F", "U": "U", "until": "U",
    "O": "O", "once": "O", "H": "H", "historically": "H", "S": "S", "since": "S",
    "not": "!", "and": "&", "or": "|", "implies": "->",
    "cos": "cos", "sin": "sin", "pi": "pi", "deg": "deg", "inf": "inf",
}
_ALIASES = {"&&": "&", "||": "|"}
MAX_DEPTH = 100  # nesting levels of a formula (parentheses and prefix operators)
_BALANCE_OVER = 16  # operands of one & or | chain beyond which the chain is built balanced


def _chain(op, items: list):
    """``items[0] op items[1] op ...``: left-associated, or balanced for long chains."""
    if len(items) <= _BALANCE_OVER:
        out = items[0]
        for f in items[1:]:
            out = op(out, f)
        return out

    def balanced(xs):
        return xs[0] if len(xs) == 1 else op(balanced(xs[: len(xs) // 2]), balanced(xs[len(xs) // 2 :]))

    return balanced(items)


@dataclass
class _Tok:
    kind: str  # 'num', 'id', or the operator / keyword itself
    text: str
    col: int  # 1-based


def _tokenize(text: str) -> list[_Tok]:
    out, pos = [], 0
    while pos < len(text):
        if text[pos:].strip() == "":
            break
        m = _TOKEN.match(text, pos)
        if not m or m.end() == pos:
            col = pos + 1 + (len(text[pos:]) - len(text[pos:].lstrip()))
            raise STLSyntaxError(f"unexpected character {text[col - 1]!r}", text, col)
        kind = m.lastgroup
        assert kind is not None  # every alternative of _TOKEN is a named group
        val = m.group(kind)
        col = m.start(kind) + 1
        if kind == "id" and val in _KEYWORDS:
            kind = _KEYWORDS[val]
        elif kind == "op":
            kind = _ALIASES.get(val, val)
        out.append(_Tok(kind, val, col))
        pos = m.end()
    out.append(_Tok("end", "", len(text) + 1))
    return out


def _depth(f: Formula) -> int:
    """The formula tree's depth, without recursion."""
    deepest, todo = 0, [(f, 1)]
    while todo:
        g, d = todo.pop()
        deepest = max(deepest, d)
        todo.extend((c, d + 1) for c in g.children)
    return deepest


class _Parser:
    def __init__(self, text: str):
        self.text = text
        self.toks = _tokenize(text)
        self.i = 0
        self.depth = 0

    # -- helpers
    @property
    def tok(self) -> _Tok:
        return self.toks[self.i]

    def take(self) -> _Tok:
        t = self.toks[self.i]
        self.i += 1
        return t

    def error(self, msg: str, tok: _Tok | None = None) -> NoReturn:
        tok = tok or self.tok
        found = "end of formula" if tok.kind == "end" else repr(tok.text)
        raise STLSyntaxError(f"{msg}, found {found}", self.text, tok.col)

    def expect(self, kind: str, what: str) -> _Tok:
        if self.tok.kind != kind:
            self.error(f"expected {what}")
        return self.take()

    # -- grammar
    def parse(self) -> Formula:
        f = self.implies()
        if self.tok.kind != "end":
            self.error("expected an operator or the end of the formula")
        if _depth(f) > 2 * MAX_DEPTH:  # long chains of '->' or 'U' nest without parentheses
            raise STLSyntaxError(f"formula nested deeper than {2 * MAX_DEPTH} operators (a chain of '->' or 'U' "
                                 "that long?)", self.text, 1)
        return f

    def implies(self) -> Formula:
        left = self.or_()
        while self.tok.kind == "->":
            self.take()
            left = Implies(left, self.or_())
        return left

    def or_(self) -> Formula:
        items = [self.and_()]
        while self.tok.kind == "|":
            self.take()
            items.append(self.and_())
        return _chain(Or, items)

    def and_(self) -> Formula:
        items = [self.until()]
        while self.tok.kind == "&":
            self.take()
            items.append(self.until())
        return _chain(And, items)

    def deeper(self):
        """Enter one nesting level (a parenthesis or a prefix operator) at the current token."""
        self.depth += 1
        if self.depth > MAX_DEPTH:
            self.error(f"formula nested deeper than {MAX_DEPTH} levels")

    def until(self) -> Formula:
        left = self.unary()
        while self.tok.kind in ("U", "S"):
            op = Until if self.take().kind == "U" else Since
            a, b = self.interval()
            left = op(left, self.unary(), a, b)
        return left

    def unary(self) -> Formula:
        t = self.tok
        if t.kind in ("!", "G", "F", "O", "H", "("):
            self.deeper()
            try:
                return self._nested(t)
            finally:
                self.depth -= 1
        return self.atom()

    def _nested(self, t: _Tok) -> Formula:
        self.take()
        if t.kind == "!":
            return Not(self.unary())
        if t.kind in ("G", "F", "O", "H"):
            a, b = self.interval()
            op = {"G": Always, "F": Eventually, "O": Once, "H": Historically}[t.kind]
            return op(self.unary(), a, b)
        f = self.implies()
        self.expect(")", "')'")
        return f

    def atom(self) -> Formula:
        t = self.tok
        if t.kind == "id":
            name = self.take().text
            if self.tok.kind not in (">", ">=", "<", "<="):
                self.error(f"expected a comparison (> >= < <=) after signal {name!r}")
            op = self.take().kind
            start = self.tok
            value = self.expr()
            if not math.isfinite(value):
                self.error("comparison needs a finite number", start)
            return Comparison(name, op, value)
        self.error("expected a signal, '(', 'not' or a temporal operator (G F O H)")

    def interval(self) -> tuple[int, float]:
        if self.tok.kind != "[":
            return 0, math.inf
        self.take()
        a_tok = self.expect("num", "an integer interval start")
        if self.tok.kind not in (",", ":"):
            self.error("expected ',' in the interval")
        self.take()
        if self.tok.kind == "inf":
            self.take()
            b: float = math.inf
            b_tok = None
        else:
            b_tok = self.expect("num", "an integer interval end or 'inf'")
        self.expect("]", "']'")
        for tk in (a_tok, b_tok):
            if tk is not None and not float(tk.text).is_integer():
                self.error("interval bounds are integer steps", tk)
        a = int(float(a_tok.text))
        if b_tok is not None:
            b = int(float(b_tok.text))
            if b < a:
                self.error(f"empty interval [{a},{b}]", b_tok)
        return a, b

    # arithmetic, folded to a constant
    def expr(self) -> float:
        v = self.term()
        while self.tok.kind in ("+", "-"):
            v = v + self.term() if self.take().kind == "+" else v - self.term()
        return v

    def term(self) -> float:
        v = self.factor()
        while self.tok.kind in ("*", "/"):
            op = self.take()
            w = self.factor()
            if op.kind == "/" and w == 0:
                self.error("division by zero", op)
            v = v * w if op.kind == "*" else v / w
        return v

    def factor(self) -> float:
        if self.tok.kind in ("+", "-"):
            self.deeper()
            sign = -1.0 if self.take().kind == "-" else 1.0
            v = sign * self.factor()
            self.depth -= 1
            return v
        v = self.primary()
        if self.tok.kind == "deg":
            self.take()
            v = v * math.pi / 180.0
        return v

    def primary(self) -> float:
        t = self.tok
        if t.kind == "num":
            self.take()
            return float(t.text)
        if t.kind == "pi":
            self.take()
            return math.pi
        if t.kind in ("cos", "sin", "("):
            self.deeper()
            self.take()
            if t.kind != "(":
                self.expect("(", f"'(' after {t.text}")
            v = self.expr()
            self.expect(")", "')'")
            self.depth -= 1
            if t.kind == "(":
                return v
            if not math.isfinite(v):
                self.error(f"{t.text}() of a number too large to represent", t)
            return math.cos(v) if t.kind == "cos" else math.sin(v)
        self.error("expected a number, 'pi', 'cos(' or 'sin('")


def parse(text: str) -> Formula:
    """Parse an STL formula, e.g. ``parse("G(can_rzz > cos(5deg))")``.

    Raises ``STLSyntaxError`` (a ``ValueError``) naming the column of the first error.
    """
    if not isinstance(text, str):
        raise TypeError(f"parse() takes a string, got {type(text).__name__}")
    return _Parser(text).parse()
