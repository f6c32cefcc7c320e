"""Strict JSON for every file the project writes: a non-finite number is written as ``null``
(no bare ``NaN`` or ``Infinity``, which strict readers refuse). ``null`` in a number's place
means "not defined here": a maximum over an empty window, a robustness no chunk measured."""

from __future__ import annotations

import json
import math


def finite(o):
    """``o`` with every non-finite float (and numpy scalar or array entry) as None."""
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite(v) for v in o]
    if hasattr(o, "tolist"):  # numpy scalars and arrays
        return finite(o.tolist())
    return o


def dumps(o, indent: int | None = None) -> str:
    return json.dumps(finite(o), indent=indent, allow_nan=False)
