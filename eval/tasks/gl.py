"""The offscreen GL backend for MuJoCo's rendering, chosen once before MuJoCo is imported: what
the user set, else EGL where an NVIDIA device is and OSMesa elsewhere. Below the harness, so that
the robosuite layer (``robosuite_env.quiet_robosuite``) and the videos (``eval.render``) choose alike."""

from __future__ import annotations

import ctypes.util
import os
import sys

from diffsim_guide.types import SetupError

LIBRARIES = {"osmesa": ("OSMesa", "libosmesa6"), "egl": ("EGL", "libegl1")}


def choose_backend() -> str:
    """Set ``MUJOCO_GL`` (and PyOpenGL's platform) for offscreen rendering and return it. Call
    before anything imports MuJoCo, which reads it once, at import (robosuite too). A value the
    user set is kept; otherwise EGL where an NVIDIA device is, else OSMesa, else EGL (Mesa's
    software EGL). A one-line RuntimeError names the package when neither library is there, or
    says what to set when MuJoCo was imported first with an onscreen backend."""
    if "mujoco" in sys.modules:  # too late to choose: use what it took, if it renders offscreen
        import mujoco

        taken = getattr(mujoco, "GLContext", None)
        gl = (taken.__module__.rsplit(".", 1)[-1] if taken is not None else "")
        if gl not in LIBRARIES:
            raise RuntimeError(f"MuJoCo was imported before the GL backend was chosen (it took {gl or 'none'}): "
                               "set MUJOCO_GL=osmesa (or egl) in the environment")
        return gl
    gl = os.environ.get("MUJOCO_GL", "").strip().lower()
    if gl in ("", "enable", "enabled", "on", "true", "1", "glfw"):  # onscreen: no display on these machines
        order = ("egl", "osmesa") if os.path.exists("/dev/nvidia0") else ("osmesa", "egl")
        found = [b for b in order if ctypes.util.find_library(LIBRARIES[b][0])]
        if not found:
            raise SetupError("no offscreen GL library for --video: install OSMesa (Debian: apt-get install "
                               "libosmesa6) or EGL (libegl1), or set MUJOCO_GL")
        gl = found[0]
    os.environ["MUJOCO_GL"] = gl
    if gl in LIBRARIES:
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)
    return gl
