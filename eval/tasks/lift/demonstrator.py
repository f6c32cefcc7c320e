"""A scripted, randomized Lift expert with two behaviour modes.

Phases switch on reaching targets: approach above the cube (turning the gripper to the cube's
nearest face pair), descend, close, lift, hold. Each demonstration draws its own hover
height, grasp offset, speeds and lift; its mode sets how it lifts:

- ``gentle``: a slow, low lift (the grip 6.5-9 cm above the table at 0.1-0.2 of the action range),
  straight up, the gripper's orientation held: the cube stays level.
- ``swing``: a fast, high lift (14-20 cm at 0.6-1.0 of the range) that swings 6-12 cm to
  the robot's left (+y) while rolling the gripper 10-25 degrees about the world x axis: the
  cube tilts, rises past a height cap and moves fast.

A user can rule the swing out with a formula (a tilt bound, a height cap, a speed limit, a
keep-out region on the left). The default mixture makes most demonstrations swing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from eval.tasks.demo_tools import GraspParams, PhaseScript, draw_grasp, pick_mode, pos_action

TABLE_Z = 0.8
MODES = ("gentle", "swing")
DEFAULT_MIXTURE = {"gentle": 0.4, "swing": 0.6}


@dataclass
class LiftParams(GraspParams):
    """Everything random about one demonstration (saved with it): the grasp's, then the lift's."""

    lift_speed: float
    lift_height_m: float  # the eef's target above the table top
    swing_y_m: float = 0.0
    roll_deg: float = 0.0


def sample_params(rng: np.random.Generator, mixture: dict | None = None) -> LiftParams:
    mode = pick_mode(rng, mixture or DEFAULT_MIXTURE, MODES)
    params = LiftParams(
        **draw_grasp(rng, mode, hover_m=(0.06, 0.12), offset_m=0.003, dz_m=(-0.004, 0.004)),
        approach_speed=float(rng.uniform(0.5, 1.0)),
        lift_speed=float(rng.uniform(0.1, 0.2)) if mode == "gentle" else float(rng.uniform(0.6, 1.0)),
        lift_height_m=float(rng.uniform(0.065, 0.09)) if mode == "gentle" else float(rng.uniform(0.14, 0.2)),
    )
    if mode == "swing":
        params.swing_y_m = float(rng.uniform(0.06, 0.12))
        params.roll_deg = float(rng.uniform(10.0, 25.0))
    return params


def _wrap_quarter(angle: float) -> float:
    """An angle (rad) moved by multiples of 90 degrees into [-45, 45) degrees."""
    return (angle + np.pi / 4) % (np.pi / 2) - np.pi / 4


@dataclass
class ScriptedLifter(PhaseScript):
    """The Lift script (``PhaseScript``): approach, descend, close, lift, hold."""

    params: LiftParams
    _lift_from: np.ndarray | None = None

    def grasp_frame(self, obs: dict, R: Rotation) -> Rotation:
        """The gripper turned about the vertical to the cube's nearest faces."""
        fingers = R.apply([0.0, 1.0, 0.0])  # the fingers close along the gripper's y axis
        cube_yaw = Rotation.from_quat(obs["cube_quat"]).as_euler("xyz")[2]
        turn = _wrap_quarter(cube_yaw - np.arctan2(fingers[1], fingers[0]))
        return Rotation.from_rotvec([0.0, 0.0, turn]) * R

    def step(self, obs: dict, eef: np.ndarray, R_grasp: Rotation) -> tuple[np.ndarray, float, Rotation]:
        p = self.params
        cube = np.asarray(obs["cube_pos"])
        move, grip, R_goal = np.zeros(3), -1.0, R_grasp
        if self.phase in ("approach", "descend"):
            move = self.reach(eef, cube, tol_m=0.005, max_steps=50, settle=5)
        elif self.phase == "close":
            grip = 1.0
            if self._count >= 8:
                self._lift_from = eef.copy()
                self._next("lift")
        elif self.phase in ("lift", "hold"):
            grip = 1.0
            assert self._lift_from is not None  # set on leaving "close"
            goal = self._lift_from + np.array([0.0, p.swing_y_m, 0.0])
            goal[2] = TABLE_Z + p.lift_height_m
            move = pos_action(eef, goal, p.lift_speed)
            if p.roll_deg:  # the roll grows with the height gained
                done = np.clip((eef[2] - self._lift_from[2]) / max(goal[2] - self._lift_from[2], 1e-6), 0.0, 1.0)
                R_goal = Rotation.from_rotvec([np.deg2rad(p.roll_deg) * done, 0.0, 0.0]) * R_grasp
            if eef[2] - cube[2] > 0.04:  # the cube stayed behind: a missed grasp, try again
                grip = -1.0
                self._next("approach")
            elif self.phase == "lift" and np.linalg.norm(goal - eef) < 0.01:
                self._next("hold")
        return move, grip, R_goal

    def rotation_limit(self) -> float:
        return 0.6 if self.phase in ("lift", "hold") else 0.4


def params_dict(p: LiftParams) -> dict:
    return asdict(p)
