"""The task registry: every folder here is a task whose package exports ``TASK`` (an object
implementing ``diffsim_guide.types.Task``). ``README.md`` says what a task provides.

Only the command line looks tasks up by name; the runner, the reports and the checks receive
the ``Task`` object itself.
"""

from __future__ import annotations

import importlib
import pkgutil

DEFAULT = "can"


def names() -> tuple[str, ...]:
    return tuple(sorted(m.name for m in pkgutil.iter_modules(__path__) if m.ispkg))


def get_task(name: str):
    if name not in names():
        raise ValueError(f"unknown task {name!r}; tasks: {', '.join(names())}")
    return importlib.import_module(f"{__name__}.{name}").TASK
