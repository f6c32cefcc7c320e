"""A scripted, randomized pick-and-place expert for PickPlaceCan with behaviour modes.

Phases switch on reaching targets, not on step counts: approach above the can, descend,
close, lift, carry to a point in the target bin, lower, open, retreat. Each demonstration
draws its own approach height, grasp offset, lift height, drop point and speeds; its mode
sets how it carries the can:

- ``upright``: a gentle carry (translation clipped to 0.3 of the action range) with the
  gripper's orientation held, which keeps the can within about 1 degree of vertical.
- ``tilt``: the gripper rotates about a horizontal axis (one of four directions, with
  jitter) by 8-30 degrees from an early or a middle point of the carry, carries briskly,
  and straightens again before the drop point (near the edge of the arm's reach).

The mixture is a parameter; the default makes most demonstrations violate
``G(can_tilt_deg < 5)`` during transport, as in robomimic's mixed-human Can data.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eval.tasks.demo_tools import GraspParams, PhaseScript, draw_grasp, pick_mode, pos_action

TILT_DIRECTIONS_DEG = (0.0, 90.0, 180.0, 270.0)  # azimuth of the tilt axis, per mode

MODES = ("upright", "tilt")
DEFAULT_MIXTURE = {"upright": 0.25, "tilt": 0.75}


@dataclass
class DemoParams(GraspParams):
    """Everything random about one demonstration (saved with it): the grasp's, then the carry's."""

    lift_z_m: float
    drop_xy_m: tuple
    carry_speed: float
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0
    tilt_start: float = 0.0  # fraction of the carry distance at which the tilt begins
    tilt_end: float = 1.0  # and at which the gripper straightens again

    @property
    def tilt_direction(self) -> int:
        return int(round(self.tilt_azimuth_deg / 90.0)) % 4


def sample_params(rng: np.random.Generator, mixture: dict | None = None) -> DemoParams:
    mode = pick_mode(rng, mixture or DEFAULT_MIXTURE, MODES)
    params = DemoParams(
        **draw_grasp(rng, mode, hover_m=(0.08, 0.14), offset_m=0.004, dz_m=(0.0, 0.015)),
        lift_z_m=float(rng.uniform(1.03, 1.1)),
        # the middle of the target quadrant (x 0.10-0.295, y 0.28-0.525), at least 7 cm clear
        # of the dividers, so that a policy that misses the point by a few cm still drops the
        # can inside rather than onto a divider; the far part is at the edge of the Panda's reach
        drop_xy_m=(float(rng.uniform(0.17, 0.22)), float(rng.uniform(0.36, 0.42))),
        carry_speed=float(rng.uniform(0.22, 0.3)) if mode == "upright" else float(rng.uniform(0.4, 0.9)),
        approach_speed=float(rng.uniform(0.5, 1.0)),
    )
    if mode == "tilt":
        params.tilt_deg = float(rng.uniform(8.0, 30.0))
        params.tilt_azimuth_deg = float(rng.choice(TILT_DIRECTIONS_DEG) + rng.uniform(-15, 15))
        params.tilt_start = float(rng.choice([rng.uniform(0.0, 0.15), rng.uniform(0.3, 0.5)]))
        params.tilt_end = float(rng.uniform(0.75, 0.9))
    return params


@dataclass
class ScriptedExpert(PhaseScript):
    """The Can script (``PhaseScript``): approach, descend, close, lift, carry, lower, release, retreat."""

    params: DemoParams
    _carry_from: np.ndarray | None = None

    def step(self, obs: dict, eef: np.ndarray, R_grasp: Rotation) -> tuple[np.ndarray, float, Rotation]:
        p = self.params
        can = np.asarray(obs["Can_pos"])
        move, grip, R_goal = np.zeros(3), -1.0, R_grasp
        if self.phase in ("approach", "descend"):
            move = self.reach(eef, can, tol_m=0.006, max_steps=60)
        elif self.phase == "close":
            grip = 1.0
            if self._count >= 10:
                self._next("lift")
        elif self.phase == "lift":
            grip = 1.0
            goal = np.r_[eef[:2], p.lift_z_m]
            move = pos_action(eef, goal, 0.6)
            if eef[2] - can[2] > 0.06:  # the can stayed behind: a missed grasp, try again
                grip = -1.0
                self._next("approach")
            elif abs(goal[2] - eef[2]) < 0.02:
                self._carry_from = eef.copy()
                self._next("carry")
        elif self.phase == "carry":
            grip = 1.0
            goal = np.r_[p.drop_xy_m, p.lift_z_m]
            move = pos_action(eef, goal, p.carry_speed, gain=1.5)
            if p.mode == "tilt":
                assert self._carry_from is not None  # set on leaving "lift"
                total = np.linalg.norm(goal[:2] - self._carry_from[:2]) + 1e-9
                done = 1.0 - np.linalg.norm(goal[:2] - eef[:2]) / total
                if p.tilt_start <= done < p.tilt_end:
                    az = np.deg2rad(p.tilt_azimuth_deg)
                    axis = np.array([np.cos(az), np.sin(az), 0.0])
                    R_goal = Rotation.from_rotvec(axis * np.deg2rad(p.tilt_deg)) * R_grasp
            if np.linalg.norm(goal - eef) < 0.015 or (self._count > 150 and np.linalg.norm(goal[:2] - eef[:2]) < 0.05):
                self._next("lower")
        elif self.phase == "lower":
            grip = 1.0
            goal = np.r_[p.drop_xy_m, 0.93]
            move = pos_action(eef, goal, 0.5)
            if abs(goal[2] - eef[2]) < 0.012 or self._count > 40:
                self._next("release")
        elif self.phase == "release":
            grip = -1.0
            if self._count >= 8:
                self._next("retreat")
        elif self.phase == "retreat":
            goal = np.r_[eef[:2], 1.05]
            move = pos_action(eef, goal, 0.6)
        return move, grip, R_goal

    def rotation_limit(self) -> float:
        return 0.6 if self.phase == "carry" else 0.4


def params_dict(p: DemoParams) -> dict:
    return asdict(p)
