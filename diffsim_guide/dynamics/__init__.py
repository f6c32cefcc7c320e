"""The dynamics registry: every backend behind the ``Dynamics`` protocol, found by name.

A backend is one module in this package that calls ``register``; the package imports each of
its modules the first time a name is looked up, so adding a backend is adding a file. The
command line and the runner find backends only here (``make_dynamics``, ``available``); a
simulator backend also names its engine (``make_engine``, ``engines``), which the fidelity
check uses without the rest of the backend.

    dyn = make_dynamics("learned", task, wm="checkpoints/wm.pt")   # or sim=SimConfig(...) for a simulator
    dyn.begin_episode(env); start = dyn.start(env)   # once per episode; at every chunk
    signals = dyn.rollout(start, actions)            # actions [B, H, A] -> {name: [B, H]}
"""

from __future__ import annotations

import importlib
import pkgutil
from dataclasses import dataclass
from typing import Callable

from diffsim_guide.types import Dynamics, Scene, SetupError, SimConfig, Task


@dataclass(frozen=True)
class Backend:
    name: str
    make: Callable[..., Dynamics]  # (task, wm: str | None, sim: SimConfig) -> a Dynamics
    engine: Callable | None = None  # (scene, **options) -> an Engine, for simulator backends
    requires: str = ""  # what to install when it cannot be built (for the error message)
    check: Callable[[], None] | None = None  # raises ImportError when its dependencies are missing


_REGISTRY: dict[str, Backend] = {}
_loaded = False


def register(name: str, make, engine=None, requires: str = "", check=None) -> None:
    _REGISTRY[name] = Backend(name, make, engine, requires, check)


def _load() -> None:
    global _loaded
    if not _loaded:
        for info in pkgutil.iter_modules(__path__):
            importlib.import_module(f"{__name__}.{info.name}")
        _loaded = True


def available() -> tuple[str, ...]:
    _load()
    return tuple(sorted(_REGISTRY))


def engines() -> tuple[str, ...]:
    """The backends that have a simulator engine."""
    _load()
    return tuple(sorted(n for n, b in _REGISTRY.items() if b.engine is not None))


def backend(name: str) -> Backend:
    _load()
    if name not in _REGISTRY:
        raise ValueError(f"unknown dynamics {name!r}; available: {', '.join(available())}")
    return _REGISTRY[name]


def check_available(name: str) -> None:
    """Raise a RuntimeError saying what to install when backend ``name`` cannot be built here."""
    b = backend(name)
    if b.check is not None:
        try:
            b.check()
        except ImportError as e:
            raise SetupError(f"the {name} dynamics cannot be used here ({e}): {b.requires}") from None


def make_dynamics(name: str, task: Task, wm: str | None = None, sim: SimConfig | None = None) -> Dynamics:
    """The backend called ``name`` for ``task``: ``wm`` the world model's checkpoint (the learned
    backend), ``sim`` the simulator backends' options (default ``SimConfig()``)."""
    check_available(name)
    return backend(name).make(task, wm, sim or SimConfig())


def check_engine(name: str) -> None:
    """Refuse a backend ``name`` without a simulator engine, or one that cannot be built here."""
    if backend(name).engine is None:
        raise ValueError(f"the {name} dynamics has no simulator engine; engines: {', '.join(engines())}")
    check_available(name)


def make_engine(name: str, scene: Scene, **options):
    """The simulator engine of backend ``name`` over ``scene``."""
    check_engine(name)
    engine = backend(name).engine
    assert engine is not None  # check_engine refused a backend without one
    return engine(scene, **options)
