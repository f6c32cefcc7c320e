"""Errors of the stl package: each says what is wrong and where."""

from __future__ import annotations


class STLSyntaxError(ValueError):
    """A malformed formula. ``column`` is 1-based; the message shows a caret under it, in an
    excerpt of at most ``SHOWN`` characters around it for a long formula."""

    SHOWN = 72

    def __init__(self, message: str, text: str, column: int):
        self.text = text
        self.column = column
        self.reason = message
        start = max(0, min(column - 1 - self.SHOWN // 2, len(text) - self.SHOWN))
        shown = text[start:start + self.SHOWN]
        left, right = ("..." if start > 0 else ""), ("..." if start + self.SHOWN < len(text) else "")
        caret = " " * (len(left) + column - 1 - start) + "^"
        super().__init__(f"{message} at column {column}\n  {left}{shown}{right}\n  {caret}")


class MissingSignalError(KeyError, ValueError):
    """The formula reads signals that were not given."""

    def __init__(self, missing, given):
        self.missing = list(missing)
        self.given = list(given)
        super().__init__(f"unknown signal(s) {self.missing}; known signals: {self.given}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class HorizonError(ValueError):
    """The formula needs more future than the trace (or the dynamics) provides."""
