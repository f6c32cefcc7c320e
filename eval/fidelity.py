"""The simulator backend against robosuite's own ``env.step``: the fidelity check.

From a live state (a demonstration seed's episode advanced by some recorded actions), one
random 16-step chunk is applied by robosuite and by the engine. Both states are read through
the same observation function on fresh kinematics; the largest deviation of the can's and the
end effector's position (m) and rotation (rad) is reported per step.

The check also reports a floor: robosuite against itself, restarted from the same state with
one joint velocity changed by 1e-12. Under contact with random actions the scene is chaotic,
and rounding-level differences grow to about 1e-4 m in 16 steps. No reimplementation can
match robosuite more closely than that floor there, whatever its arithmetic.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

from diffsim_guide.sim.mujoco_engine import MujocoEngine
from eval.can_env import CanEnv
from eval.scene import export_scene, sim_start
from eval.signals import SLICES

KEYS = ("can_pos_m", "can_rot_rad", "eef_pos_m", "eef_rot_rad")


def _deviation(a: np.ndarray, b: np.ndarray) -> dict:
    """a, b: state vectors [H, D] -> per step deviations [H] for each key."""
    obj_a, obj_b = a[:, SLICES["object"]], b[:, SLICES["object"]]
    qa, qb = a[:, SLICES["robot0_eef_quat"]], b[:, SLICES["robot0_eef_quat"]]
    rot = lambda q1, q2: (Rotation.from_quat(q1).inv() * Rotation.from_quat(q2)).magnitude()  # noqa: E731
    return {
        "can_pos_m": np.abs(obj_a[:, :3] - obj_b[:, :3]).max(1),
        "can_rot_rad": rot(obj_a[:, 3:7], obj_b[:, 3:7]),
        "eef_pos_m": np.abs(a[:, SLICES["robot0_eef_pos"]] - b[:, SLICES["robot0_eef_pos"]]).max(1),
        "eef_rot_rad": rot(qa, qb),
    }


def check_fidelity(starts, horizon: int = 16, seed: int = 0, threads: int = 1, env: CanEnv | None = None) -> dict:
    """``starts``: list of (episode seed, actions [T, 7] to replay before the check)."""
    env = env or CanEnv()
    rng = np.random.default_rng(seed)
    worst = {k: np.zeros(horizon) for k in KEYS}
    floor = {k: np.zeros(horizon) for k in KEYS}
    per_state = []
    t_rs = t_sim = 0.0
    for ep_seed, prefix in tqdm(starts, desc="check-sim", unit="state"):
        env.reset(ep_seed)
        for a in prefix:
            env.step(a)
        scene = export_scene(env)
        engine = MujocoEngine(scene, threads=threads)
        start, saved = sim_start(env), env.get_state()
        actions = rng.uniform(-1, 1, (horizon, 7))
        t = time.perf_counter()
        sim = engine.rollout(start, actions[None])[0]
        t_sim += time.perf_counter() - t
        m, scratch = scene.model, mujoco.MjData(scene.model)

        def robosuite_chunk(nudge: float):
            env.set_state(saved)
            env.env.sim.data._data.qvel[scene.controller.qvel_idx[0]] += nudge
            out = []
            for a in actions:
                env.step(a)
                d = env.env.sim.data._data
                scratch.qpos[:], scratch.qvel[:] = d.qpos, d.qvel
                mujoco.mj_kinematics(m, scratch)
                out.append(scene.observe(m, scratch))
            return np.array(out)

        t = time.perf_counter()
        ref = robosuite_chunk(0.0)
        t_rs += time.perf_counter() - t
        nudged = robosuite_chunk(1e-12)
        dev, fl = _deviation(ref, sim), _deviation(ref, nudged)
        for k in KEYS:
            worst[k] = np.maximum(worst[k], dev[k])
            floor[k] = np.maximum(floor[k], fl[k])
        per_state.append({"seed": int(ep_seed), "t": len(prefix), **{k: float(dev[k].max()) for k in KEYS},
                          **{f"floor_{k}": float(fl[k].max()) for k in KEYS}})
    n = len(starts)
    within = lambda tol: float(np.mean([max(r["can_pos_m"], r["eef_pos_m"]) < tol and max(r["can_rot_rad"], r["eef_rot_rad"]) < tol  # noqa: E731
                                         for r in per_state]))
    return {"states": n, "horizon": horizon, "max_per_step": {k: v.tolist() for k, v in worst.items()},
            "max": {k: float(v.max()) for k, v in worst.items()},
            "floor_max": {k: float(v.max()) for k, v in floor.items()},
            "median": {k: float(np.median([r[k] for r in per_state])) for k in KEYS},
            "floor_median": {k: float(np.median([r[f"floor_{k}"] for r in per_state])) for k in KEYS},
            "fraction_within_1e-4": within(1e-4), "per_state": per_state,
            "robosuite_s_per_chunk": t_rs / max(n, 1), "engine_s_per_chunk": t_sim / max(n, 1)}


def demo_starts(episodes, n: int, seed: int = 0):
    """n (seed, action prefix) pairs spread over the demonstrations' steps."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ep = episodes[i % len(episodes)]
        t = int(rng.integers(0, max(1, ep.num_samples - 16)))
        out.append((int(ep.attrs["seed"]), ep.actions[:t]))
    return out
