"""What both survey scripts do to the scene before a candidate engine loads it."""

import mujoco
import numpy as np


def drop_cylinders(m: mujoco.MjModel) -> list[str]:
    """Switch off the collisions of the scene's cylinders (its one cylinder is the robot mount's
    pedestal, under the table; MJX and its ports have no cylinder-mesh or cylinder-box pair).
    Returns the bodies touched."""
    out = []
    for g in range(m.ngeom):
        if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_CYLINDER:
            m.geom_contype[g] = m.geom_conaffinity[g] = 0
            out.append(m.body(m.geom_bodyid[g]).name)
    return out


def case_start(cases, i: int) -> dict:
    """Case i's start: its qpos0, qvel0 and qacc0 (the solver's warm start)."""
    return {k: cases[k][i] for k in ("qpos0", "qvel0", "qacc0")}


def c_rollout(m: mujoco.MjModel, d: mujoco.MjData, start: dict, ctrl, each=None) -> mujoco.MjData:
    """MuJoCo C from ``start`` (``case_start``) under ``ctrl`` [substeps, nu], on ``d``;
    ``each(k, d)`` after every substep k. Returns ``d`` at the end."""
    mujoco.mj_resetData(m, d)
    d.qpos[:], d.qvel[:], d.qacc_warmstart[:] = start["qpos0"], start["qvel0"], start["qacc0"]
    for k, c in enumerate(ctrl):
        d.ctrl[:] = c
        mujoco.mj_step(m, d)
        if each is not None:
            each(k, d)
    return d


def c_replay(m: mujoco.MjModel, cases, n: int) -> float:
    """MuJoCo C replaying the recorded controls on ``m``: its largest qpos deviation from the
    recording (zero when ``m``'s changes do not matter to these cases)."""
    d, dev = mujoco.MjData(m), [0.0]
    for i in range(min(n, len(cases["seed"]))):
        ref = cases["qpos"][i]
        c_rollout(m, d, case_start(cases, i), cases["ctrl"][i], lambda k, d: dev.append(float(np.abs(d.qpos - ref[k]).max())))
    return max(dev)


def attempt(stage: str, fn):
    """(True, fn()), or (False, None) after printing the error that stopped ``stage``: each
    survey cell is the measurement or the message that stopped it."""
    try:
        return True, fn()
    except Exception as e:  # noqa: BLE001 - any failure is the cell's answer
        print(f"{stage} failed: {type(e).__name__}: {str(e)[:400]}")
        return False, None
