"""Signal Temporal Logic: formulas, a text parser, exact and smooth robustness in torch.

    >>> import stl, torch
    >>> phi = stl.parse("G(can_tilt_deg < 5)")
    >>> phi.robustness({"can_tilt_deg": torch.tensor([[1.0, 2.0, 7.0]])})
    tensor([-2.])
"""

from stl.errors import HorizonError, MissingSignalError, STLSyntaxError
from stl.formula import (
    Always,
    And,
    Comparison,
    Eventually,
    Formula,
    Held,
    Implies,
    Not,
    Or,
    Predicate,
    Until,
    conjunction,
    held_antecedents,
    normalize,
)
from stl.parser import parse

__all__ = [
    "Always", "And", "Comparison", "Eventually", "Formula", "Held", "HorizonError", "Implies",
    "MissingSignalError", "Not", "Or", "Predicate", "STLSyntaxError", "Until", "conjunction",
    "held_antecedents", "normalize", "parse",
]
