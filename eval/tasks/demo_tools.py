"""What the scripted demonstrators of the robosuite tasks share: their mode weights as a command
line writes them, OSC_POSE actions toward a goal pose, the phase machine of a script, and the
attempt loop that keeps the
successful demonstrations in seed order (so that the dataset does not depend on ``--workers``)."""

from __future__ import annotations

import argparse
import multiprocessing as mp
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.spatial.transform import Rotation
from tqdm import tqdm

POS_SCALE_M = 0.05  # OSC_POSE: one unit of translational action moves the goal 5 cm
ROT_SCALE_RAD = 0.5  # and one unit of rotational action 0.5 rad


def parse_weights(text: str, example: str) -> dict:
    """'a=0.25,b=0.75' -> {'a': 0.25, 'b': 0.75}: a demonstrator's mode weights (``--mixture``);
    ``example`` is shown in the error for any other text."""
    out = {}
    for part in text.split(","):
        try:
            k, v = part.split("=")
            out[k.strip()] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"mixture must look like {example!r}, got {text!r}") from None
    return out


def mixture_type(default: dict):
    """``--mixture``'s argparse type for a demonstrator whose default weights are ``default``
    (its error shows them as the example)."""
    example = ",".join(f"{k}={v:g}" for k, v in default.items())

    def mixture(text: str) -> dict:
        return parse_weights(text, example)

    return mixture


def pick_mode(rng: np.random.Generator, mixture: dict, modes: tuple) -> str:
    """A mode drawn from ``mixture``'s weights; unknown modes and bad weights refused."""
    unknown = sorted(set(mixture) - set(modes))
    if unknown:
        raise ValueError(f"unknown mode {unknown[0]!r}; the demonstrator's modes are {', '.join(modes)}")
    names = list(mixture)
    p = np.array([mixture[m] for m in names], dtype=float)
    if np.any(p < 0) or p.sum() <= 0:
        raise ValueError(f"mixture weights must be non-negative and not all zero: {mixture}")
    return names[rng.choice(len(names), p=p / p.sum())]


def pos_action(now, goal, limit: float, gain: float = 1.0) -> np.ndarray:
    """The translational action toward ``goal`` (m), clipped to ``limit`` of the range."""
    return np.clip(gain * (np.asarray(goal) - now) / POS_SCALE_M, -limit, limit)


def rot_action(R_now, R_goal, limit: float) -> np.ndarray:
    """The rotational action (scipy Rotations, world frame) toward ``R_goal``, clipped."""
    return np.clip((R_goal * R_now.inv()).as_rotvec() / ROT_SCALE_RAD, -limit, limit)


@dataclass
class GraspParams:
    """What is random about every scripted grasp here (a task's parameters add the rest; all
    are saved with the demonstration): the mode, the hover height above the object, the grasp
    point's horizontal offset and height, the approach's speed limit."""

    mode: str
    hover_m: float
    grasp_offset_m: tuple
    grasp_dz_m: float
    approach_speed: float


def draw_grasp(rng: np.random.Generator, mode: str, hover_m: tuple, offset_m: float, dz_m: tuple) -> dict:
    """``GraspParams``' first four fields drawn in this order: the hover height from ``hover_m``
    (low, high), the grasp point's horizontal offset within +-``offset_m``, its height from
    ``dz_m``; the approach speed is the task's to draw (its place in the draws differs)."""
    return {"mode": mode, "hover_m": float(rng.uniform(*hover_m)),
            "grasp_offset_m": tuple(float(v) for v in rng.uniform(-offset_m, offset_m, 2)),
            "grasp_dz_m": float(rng.uniform(*dz_m))}


@dataclass
class PhaseScript:
    """A scripted demonstrator as a phase machine: ``act(obs) -> action [7]`` (OSC_POSE's
    translation, rotation and gripper), ``phase`` the current phase, ``log`` the (phase, steps) of
    every phase left. A task's script gives ``grasp_frame`` (the hand's orientation to keep, from
    the first observation), ``step`` (the current phase's translation action, gripper and goal
    orientation; it moves on with ``_next``) and ``rotation_limit`` (after the step)."""

    params: Any  # the episode's drawn parameters (the task's dataclass)
    phase: str = "approach"
    _count: int = 0  # steps in the current phase, this one included
    _R_grasp: Rotation | None = None
    log: list = field(default_factory=list)

    def act(self, obs: dict) -> np.ndarray:
        eef = np.asarray(obs["robot0_eef_pos"])
        R = Rotation.from_quat(obs["robot0_eef_quat"])  # (x, y, z, w)
        if self._R_grasp is None:
            self._R_grasp = self.grasp_frame(obs, R)
        self._count += 1
        move, grip, R_goal = self.step(obs, eef, self._R_grasp)
        a = np.zeros(7)
        a[:3] = move
        a[3:6] = rot_action(R, R_goal, self.rotation_limit())
        a[6] = grip
        return np.clip(a, -1.0, 1.0)

    def grasp_frame(self, obs: dict, R: Rotation) -> Rotation:
        return R

    def reach(self, eef: np.ndarray, obj: np.ndarray, tol_m: float, max_steps: int, settle: int = 0) -> np.ndarray:
        """The translation action of the phases ``approach`` (to ``params.hover_m`` above the
        grasp point, after at least ``settle`` steps, then ``descend``) and ``descend`` (slowly,
        a fast descent knocks the object over, to within ``tol_m`` of the grasp point or for
        ``max_steps`` steps, then ``close``); ``obj`` the object's position."""
        p = self.params
        grasp_xy = obj[:2] + np.asarray(p.grasp_offset_m)
        if self.phase == "approach":
            goal = np.r_[grasp_xy, obj[2] + p.hover_m]
            move = pos_action(eef, goal, p.approach_speed)
            if np.linalg.norm(goal - eef) < 0.01 and self._count > settle:
                self._next("descend")
        else:
            goal = np.r_[grasp_xy, obj[2] + p.grasp_dz_m]
            move = pos_action(eef, goal, 0.3)
            if np.linalg.norm(goal - eef) < tol_m or self._count > max_steps:
                self._next("close")
        return move

    def step(self, obs: dict, eef: np.ndarray, R_grasp: Rotation) -> tuple[np.ndarray, float, Rotation]:
        raise NotImplementedError

    def rotation_limit(self) -> float:
        return 0.4

    def _next(self, phase: str):
        self.log.append((self.phase, self._count))
        self.phase = phase
        self._count = 0


@dataclass
class Recording:
    """One scripted episode as ``record`` ran it: per step the observations (``obs_keys``), the
    executed actions, the script's own actions (``labels``), the flat simulator states, the
    success flags and the state vectors (one more: the last step's result)."""

    obs: dict[str, list]
    actions: list
    labels: list
    sim_states: list
    rewards: list
    states: list
    success_at: int | None = None

    def episode(self, env, attrs: dict, labelled: bool = False):
        """The robomimic ``Episode`` of a successful recording (``labelled``: the script's own
        actions kept as ``expert_actions``, where the executed ones were perturbed)."""
        from eval.tasks.robomimic import Episode

        T = len(self.actions)
        return Episode(obs={k: np.stack(v) for k, v in self.obs.items()}, actions=np.stack(self.actions),
                       states=np.stack(self.sim_states), rewards=np.array(self.rewards),
                       dones=np.r_[np.zeros(T - 1), 1.0], model_file=env.model_xml(), attrs=attrs,
                       expert_actions=np.stack(self.labels) if labelled else None)


def record(env, script: PhaseScript, seed: int, obs_keys, horizon: int, steps_after_success: int,
           perturb: Callable[[np.ndarray, int, str], np.ndarray] | None = None) -> Recording:
    """Run ``script`` in ``env`` from ``env.reset(seed)`` for at most ``horizon`` steps, until
    ``steps_after_success`` steps after the first success; ``perturb(action, t, phase)``, where
    given, is the action executed at step t (the script's own is the label)."""
    env.reset(seed)
    rec = Recording({k: [] for k in obs_keys}, [], [], [], [], [env.state()])
    for t in range(horizon):
        o = env.obs()
        for k in obs_keys:
            rec.obs[k].append(np.array(o[k]))
        rec.sim_states.append(env.flat_sim_state())
        a = script.act(o)
        executed = perturb(a, t, script.phase) if perturb is not None else a
        state, ok = env.step(executed)
        rec.actions.append(executed)
        rec.labels.append(a)
        rec.rewards.append(float(ok))
        rec.states.append(state)
        if ok and rec.success_at is None:
            rec.success_at = t
        if rec.success_at is not None and t >= rec.success_at + steps_after_success:
            break
    return rec


def collect(num: int, seeds, work, args: tuple, workers: int = 1) -> tuple[list, list[dict]]:
    """Run ``work((seed, *args)) -> (episode or None, info)`` over ``seeds`` until ``num``
    episodes succeeded, ``workers`` processes at a time; returns (episodes, every attempt's info),
    both in seed order. ``work`` must be a module-level function (the pool pickles it)."""
    seeds = iter(seeds)
    episodes: list = []
    infos: list[dict] = []
    pool = mp.get_context("spawn").Pool(workers) if workers > 1 else None
    bar = tqdm(total=num, desc="demos", unit="demo")
    try:
        while len(episodes) < num:
            batch = [s for s in (next(seeds, None) for _ in range(max(workers, 1))) if s is not None]
            if not batch:
                raise RuntimeError(f"only {len(episodes)} of {num} demonstrations succeeded in {len(infos)} attempts")
            jobs = [(s, *args) for s in batch]
            for ep, info in (pool.map(work, jobs) if pool else map(work, jobs)):  # in seed order
                infos.append(info)
                if ep is not None and len(episodes) < num:
                    episodes.append(ep)
                    bar.update(1)
            bar.set_postfix(failed=sum(not i["success"] for i in infos))
    finally:
        bar.close()
        if pool:
            pool.close()
    return episodes, infos
