"""A simulator engine against the task's own environment: the fidelity check.

From a live state (a demonstration seed's episode advanced by some recorded actions), one
random chunk of the task's prediction horizon (16 steps for Can) is applied by the environment (robosuite, for Can) and by the engine.
Both states are read through the same observation function on fresh kinematics; the largest
deviations the task defines (``Task.pose_deviation``: for Can, the can's and the end
effector's position in m and rotation in rad) are reported per step.

The check also reports two floors: robosuite against itself, restarted from the same state
with one joint velocity changed by 1e-12 (``floor_*``), and with the arm's torques moved up by
one unit in the last place at every substep (``floor_ulp_*``), the difference any other code
for the same controller makes. Under contact with random actions the scene is chaotic (and
MuJoCo's solver, which stops at a tolerance, is discontinuous in its inputs), so that
rounding-level differences grow to about 1e-4 m in 16 steps. No reimplementation can match
robosuite more closely than those floors there, whatever its arithmetic.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from pathlib import Path

import mujoco
import numpy as np
from tqdm import tqdm

from diffsim_guide import plaindata
from diffsim_guide.dynamics import make_engine
from diffsim_guide.sim.mujoco_engine import fresh_state, model_hash
from diffsim_guide.types import SimState, Task


def record_cases(task: Task, starts, horizon: int, seed: int = 0, env=None) -> list[dict]:
    """The environment's side of the check, per start: the scene, the simulator start, a random
    chunk, the environment's states under it, under the 1e-12 nudge and under the one-ulp
    controls (the floors).

    ``starts``: list of (episode seed, actions [T, A] to replay before the check)."""
    env = env or task.make_env()
    rng = np.random.default_rng(seed)
    cases = []
    for ep_seed, prefix in tqdm(starts, desc="robosuite", unit="state"):
        env.reset(ep_seed)
        for a in prefix:
            env.step(a)
        scene = env.scene()
        start = saved = env.get_state()
        actions = rng.uniform(-1, 1, (horizon, task.action_dim))
        scratch = mujoco.MjData(scene.model)

        nudged = dataclasses.replace(saved, data=copy.copy(saved.data))
        nudged.data.qvel[0] += 1e-12

        def robosuite_chunk(state):
            env.set_state(state)
            out = []
            for a in actions:
                env.step(a)
                out.append(fresh_state(scene, scratch, *env.physics_state()))
            return np.array(out)

        t = time.perf_counter()
        ref = robosuite_chunk(saved)
        t_rs = time.perf_counter() - t
        with env.controls_one_ulp_up():
            ulp = robosuite_chunk(saved)
        cases.append({"seed": int(ep_seed), "t": len(prefix), "scene": scene, "start": start, "actions": actions,
                      "robosuite": ref, "nudged": robosuite_chunk(nudged), "nudged_ulp": ulp, "robosuite_s": t_rs})
    return cases


def compare_cases(task: Task, cases: list[dict], engine: str = "mujoco", threads: int = 1,
                  engine_options: dict | None = None) -> dict:
    """The engine's side: roll each case's chunk and report deviations from the environment's
    states. Needs no robosuite (cases may come from ``load_cases``)."""
    KEYS = task.fidelity_keys
    horizon = len(cases[0]["actions"]) if cases else 0
    worst = {k: np.zeros(horizon) for k in KEYS}
    floor = {k: np.zeros(horizon) for k in KEYS}
    per_state = []
    t_rs = t_sim = 0.0
    engines = {}
    for c in tqdm(cases, desc=f"check-sim ({engine})", unit="state"):
        key = id(c["scene"].model)
        if key not in engines:  # one engine per model (a hard reset may rebuild it)
            engines[key] = make_engine(engine, c["scene"], threads=threads, **(engine_options or {}))
        engines[key].set_scene(c["scene"])
        t = time.perf_counter()
        sim = engines[key].rollout(c["start"], c["actions"][None])[0]
        t_sim += time.perf_counter() - t
        t_rs += c["robosuite_s"]
        dev, fl = task.pose_deviation(c["robosuite"], sim), task.pose_deviation(c["robosuite"], c["nudged"])
        for k in KEYS:
            worst[k] = np.maximum(worst[k], dev[k])
            floor[k] = np.maximum(floor[k], fl[k])
        row = {"seed": c["seed"], "t": c["t"], **{k: float(dev[k].max()) for k in KEYS},
               **{f"floor_{k}": float(fl[k].max()) for k in KEYS}}
        if "nudged_ulp" in c:  # cases recorded before the one-ulp floor have only the other
            ulp = task.pose_deviation(c["robosuite"], c["nudged_ulp"])
            row.update({f"floor_ulp_{k}": float(ulp[k].max()) for k in KEYS})
        per_state.append(row)
    n = len(cases)

    def within(tol):
        return float(np.mean([all(r[k] < tol for k in KEYS) for r in per_state]))

    return {"engine": engine, "states": n, "horizon": horizon, "max_per_step": {k: v.tolist() for k, v in worst.items()},
            "max": {k: float(v.max()) for k, v in worst.items()},
            "floor_max": {k: float(v.max()) for k, v in floor.items()},
            "median": {k: float(np.median([r[k] for r in per_state])) for k in KEYS},
            "p90": {k: float(np.percentile([r[k] for r in per_state], 90)) for k in KEYS},
            "floor_median": {k: float(np.median([r[f"floor_{k}"] for r in per_state])) for k in KEYS},
            "fraction_within_1e-4": within(1e-4), "fraction_within_1e-3": within(1e-3),
            "reproducible": reproducible(per_state, KEYS), "beyond_floors": beyond_floors(per_state, KEYS),
            "per_state": per_state,
            "robosuite_s_per_chunk": t_rs / max(n, 1), "engine_s_per_chunk": t_sim / max(n, 1)}


def _floor(r: dict, k: str) -> float:
    """A state's larger floor for key k (cases recorded before the one-ulp floor have one)."""
    return max(r[f"floor_{k}"], r.get(f"floor_ulp_{k}", 0.0))


def reproducible(per_state: list[dict], keys: tuple, tol: float = 1e-4) -> dict:
    """Among the states where robosuite reproduces itself within ``tol`` (both floors under it
    for every key), how many the engine matches within ``tol``."""
    rows = [r for r in per_state if all(_floor(r, k) < tol for k in keys)]
    return {"states": len(rows), "within": sum(all(r[k] < tol for k in keys) for r in rows), "tolerance": tol}


def beyond_floors(per_state: list[dict], keys: tuple, tol: float = 1e-4, factor: float = 10.0) -> list[dict]:
    """The states over ``tol`` that robosuite's own floors do not account for: some deviation
    over ``tol`` and more than ``factor`` times the larger of its two floors."""
    out = []
    for r in per_state:
        for k in keys:
            fl = _floor(r, k)
            if r[k] >= tol and r[k] > factor * fl:
                out.append({"seed": r["seed"], "t": r["t"], "key": k, "deviation": r[k], "floor": fl})
                break
    return out


def save_cases(path, cases: list[dict]) -> None:
    """Write recorded cases as plain data (``diffsim_guide.plaindata``: arrays and JSON, no
    pickle), for a machine without robosuite. Each distinct model is stored once, with its
    texture pixels zeroed: physics never reads them, and they are a quarter of the model's bytes."""
    models, index, out = [], {}, []
    for c in cases:
        k = _model_digest(c["scene"].model)
        if k not in index:
            index[k] = len(models)
            m = copy.copy(c["scene"].model)
            m.tex_data[:] = 0
            models.append(m)
        # the controller's parameters stay per case: the robot's initial joints (its nullspace
        # posture) are randomized at every reset
        out.append({**c, "scene": {"model": index[k], "rest": dataclasses.replace(c["scene"], model=None)},
                    "start": {"state": mujoco_state(c["start"].data, c["scene"].model),
                              "controller_state": np.asarray(c["start"].controller_state)}})
    plaindata.save(path, {"kind": "fidelity cases", "models": models, "cases": out})


def _model_digest(m) -> str:
    """Content hash of a model (robosuite's hard reset rebuilds equal models as new objects)."""
    return model_hash(m).hexdigest()


def load_cases(path) -> list[dict]:
    """Cases written by ``save_cases``: each with its Scene and a SimState rebuilt from its state.
    A file of the old pickled format is refused (unpickling it could run code)."""
    path = Path(path)
    if path.is_file():
        with open(path, "rb") as f:
            head = f.read(6)
        if head.startswith(b"\xfd7zXZ"):
            raise plaindata.NotPlainData(f"{path} is a pickled cases file of an older version, not loaded (it could "
                                         "run code): record the cases again with check-sim --save-cases FILE.npz")
    blob = plaindata.load(path)
    if not isinstance(blob, dict) or blob.get("kind") != "fidelity cases":
        raise plaindata.NotPlainData(f"{path} holds no fidelity cases")
    out = []
    try:
        for c in blob["cases"]:
            scene = dataclasses.replace(c["scene"]["rest"], model=blob["models"][c["scene"]["model"]])
            d = mujoco.MjData(scene.model)
            mujoco.mj_setState(scene.model, d, c["start"]["state"], STATE_SPEC)
            out.append({**c, "scene": scene, "start": SimState(d, np.asarray(c["start"]["controller_state"]))})
    except (KeyError, IndexError, TypeError) as e:
        raise plaindata.NotPlainData(f"{path} has a malformed case ({type(e).__name__}: {e})") from None
    return out


STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION  # everything a bit-exact continuation needs, warm start included


def mujoco_state(d, m) -> np.ndarray:
    out = np.empty(mujoco.mj_stateSize(m, STATE_SPEC))
    mujoco.mj_getState(m, d, out, STATE_SPEC)
    return out


def demo_starts(episodes, n: int, horizon: int, seed: int = 0):
    """n (seed, action prefix) pairs spread over the demonstrations' steps, each at least
    ``horizon`` steps before its episode's end."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ep = episodes[i % len(episodes)]
        t = int(rng.integers(0, max(1, ep.num_samples - horizon)))
        out.append((int(ep.attrs["seed"]), ep.actions[:t]))
    return out
