"""The process's thread settings, set in one place by every entry point (the command line, its
worker processes, the benchmarks), never by a library constructor.

``environ()`` must run before numpy, torch or robosuite are imported (the BLAS and OpenMP
pools read their variables once, at load): one BLAS thread, because with robosuite's imports
loaded OpenBLAS's threads made a batched 7x7 inverse take 67 ms instead of 0.2 ms here.
``torch_threads(n)`` sets torch's pool: one per process in an evaluation (its processes are the
parallelism; several threads each over two cores only contend). A variable the user set is
kept.
"""

from __future__ import annotations

import os

DEFAULTS = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def environ() -> None:
    for key, value in DEFAULTS.items():
        os.environ.setdefault(key, value)


def torch_threads(n: int = 1) -> None:
    import torch

    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
