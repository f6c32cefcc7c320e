"""Where a run ran: what ``setup.json`` records beside the configuration, so that a number can
be traced to the machine, the packages and the threads that made it.

The same seed on the same platform, lock and thread settings gives the same episode; on
another CPU (other vector kernels in torch and BLAS, another host compile of numba) the
aggregates agree within their intervals while single episodes may end at other steps. So a
run records everything that can change a number, and a resumed run that finds another
platform says so (``compare``) and records both.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

from eval.threads import KERNELS

# every package whose version can change a number of this project's
PACKAGES = ("torch", "numpy", "scipy", "mujoco", "robosuite", "numba", "llvmlite", "diffusers", "h5py",
            "warp-lang", "mujoco-warp", "mujoco-mjx", "jax", "jaxlib")
# the environment variables that set the thread pools of torch, OpenMP, MKL, OpenBLAS and numba
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")
# the CPU features that choose vector kernels (torch, OpenBLAS and numba dispatch on them)
CPU_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512_vnni", "amx_tile", "neon", "sve")


def commit() -> str | None:
    """The checkout's commit (None outside a git checkout)."""
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


SOURCE = ("diffsim_guide", "learned_wm", "stl", "eval", "pyproject.toml", "requirements.lock")  # what makes an episode


def dirty() -> list[str] | None:
    """The source files that differ from the commit (``git status``, untracked ones too), at most
    20: a run made from a changed tree says so beside its commit. None outside a git checkout."""
    root = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(["git", "status", "--porcelain", "--", *SOURCE], capture_output=True, text=True,
                             timeout=10, cwd=root)
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    return sorted(line[3:] for line in out.stdout.splitlines() if line.strip())[:20]


def cpu() -> dict:
    """The CPU's model and the vector features among ``CPU_FLAGS`` it has (Linux: /proc/cpuinfo)."""
    model, flags = platform.processor() or platform.machine(), set()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("model name", "Model", "cpu model") and value.strip():
            model = value.strip()
        elif key in ("flags", "Features"):
            flags |= set(value.split())
    return {"model": model, "flags": sorted(f for f in CPU_FLAGS if f in flags), "count": os.cpu_count()}


def gpu() -> str | None:
    """The CUDA device torch sees, if any."""
    try:
        import torch

        return torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except (ImportError, RuntimeError):
        return None


def versions() -> dict:
    """{package: version or None (not installed)} for ``PACKAGES``."""
    out = {}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def threads() -> dict:
    """The thread settings in force: torch's intra- and inter-op pools and the variables, and the
    kernels' instruction set (``eval.threads.KERNELS``)."""
    import torch

    return {"torch": torch.get_num_threads(), "torch_interop": torch.get_num_interop_threads(),
            **{k: os.environ.get(k) for k in THREAD_VARIABLES},
            "kernels": {k: os.environ.get(k) for k in ("DIFFSIM_GUIDE_KERNELS", *KERNELS)}}


def environment() -> dict:
    """Everything above, as ``setup.json``'s ``environment``."""
    return {"python": sys.version.split()[0], "platform": platform.platform(), "cpu": cpu(), "gpu": gpu(),
            "packages": versions(), "threads": threads()}


def compare(old: dict | None, new: dict) -> list[str]:
    """What differs between two ``environment()`` records, in words (empty: the same)."""
    if not old:
        return ["the stored run records no environment"]
    out = []
    for key in ("python", "platform", "gpu"):
        if old.get(key) != new.get(key):
            out.append(f"{key} {old.get(key)} there, {new.get(key)} here")
    if old.get("cpu", {}).get("model") != new["cpu"]["model"] or old.get("cpu", {}).get("flags") != new["cpu"]["flags"]:
        out.append(f"CPU {old.get('cpu', {}).get('model')} there, {new['cpu']['model']} here")
    pk_old, pk_new = old.get("packages", {}), new["packages"]
    out += [f"{k} {pk_old.get(k)} there, {pk_new.get(k)} here" for k in PACKAGES if pk_old.get(k) != pk_new.get(k)]
    if old.get("threads") != new.get("threads"):
        out.append("other thread settings")
    return out
