"""The process's thread settings, set in one place by every entry point (the command line, its
worker processes, the benchmarks), never by a library constructor.

``environ()`` must run before numpy, torch or robosuite are imported (the BLAS and OpenMP
pools read their variables once, at load): one BLAS thread, because with robosuite's imports
loaded OpenBLAS's threads made a batched 7x7 inverse take 67 ms instead of 0.2 ms here.
``torch_threads(n)`` sets torch's pool: one per process in an evaluation (its processes are the
parallelism; several threads each over two cores only contend). A variable the user set is
kept.

The same call pins the instruction set of the numerical kernels (``KERNELS``), so that a seed gives
the same episode on any x86-64 CPU with AVX2, AVX-512 or not: torch's vectorized kernels
(``ATEN_CPU_CAPABILITY``) and OpenBLAS's (numpy's, under robosuite's controller:
``OPENBLAS_CORETYPE``) otherwise pick AVX-512 code where the CPU has it, and episodes then part
after about 50 steps. Pinned, an AVX-512 machine reproduced every one of 20 episodes committed on
an AVX2 machine (none without; RESULTS.md, "Reproducibility"). MKL's and numba's choices made no
difference there and are left alone. ``DIFFSIM_GUIDE_KERNELS=native`` keeps every library's own
choice; a CPU without AVX2 keeps it too.
"""

from __future__ import annotations

import os

DEFAULTS = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


KERNELS = {"ATEN_CPU_CAPABILITY": "avx2", "OPENBLAS_CORETYPE": "Haswell"}


def environ() -> None:
    for key, value in DEFAULTS.items():
        os.environ.setdefault(key, value)
    if os.environ.get("DIFFSIM_GUIDE_KERNELS", "avx2") == "avx2" and _has_avx2():
        for key, value in KERNELS.items():
            os.environ.setdefault(key, value)


def _has_avx2() -> bool:
    """Whether this CPU runs AVX2 code (Linux's /proc/cpuinfo; elsewhere: not known, not pinned)."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx2" in line for line in f)
    except OSError:
        return False


def torch_threads(n: int = 1) -> None:
    import torch

    if torch.get_num_threads() != n:
        torch.set_num_threads(n)
