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
    Historically,
    Implies,
    Not,
    Once,
    Or,
    Predicate,
    Since,
    Until,
    clauses,
    conjunction,
    held_antecedents,
    normalize,
)
from stl.parser import parse

__all__ = [
    "Always", "And", "Comparison", "Eventually", "Formula", "Held", "Historically", "HorizonError", "Implies",
    "MissingSignalError", "Not", "Once", "Or", "Predicate", "STLSyntaxError", "Since", "Until", "clauses", "conjunction",
    "held_antecedents", "normalize", "parse",
]
