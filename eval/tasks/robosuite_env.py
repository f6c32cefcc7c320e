"""The robosuite layer every robosuite task stands on, below the harness.

``RobosuiteEnv`` wraps one ``robosuite.make`` environment with what the ``TaskEnv`` protocol
(``diffsim_guide.types``) asks beyond a task's own observations and success: exact save and
restore, the live physics state, the one-ulp controls of the fidelity check's second floor,
robomimic's flattened states and ``env_args``. ``controller_params`` exports the OSC_POSE
composite controller's parameters, and ``export_scene`` a ``Scene`` for the simulator engines
from a task's observer; ``quat_xyzw``, ``quat_mul`` and ``rotate`` are the batched quaternion
helpers such observers use. A task subclasses ``RobosuiteEnv`` and adds its observations
(``obs``), its success and its phases.
"""

from __future__ import annotations

import copy
import logging
import os
import sys
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from diffsim_guide.sim.controller import ControllerParams
from diffsim_guide.types import Scene, SetupError, SimState
from eval.tasks.robomimic import state_from_obs

# robosuite's notes at every import, about optional parts this project does not use
STARTUP_NOTES = ("private macro file", "setup_macros.py", "robosuite_models", "mink-based whole-body IK")


class _StartupNotes(logging.Filter):
    def filter(self, record) -> bool:
        return not any(note in record.getMessage() for note in STARTUP_NOTES)


def quiet_robosuite():
    """Before robosuite's first import: its startup notes dropped (a filter on its logger, which
    keeps every other message), its INFO lines off, and the offscreen GL backend the videos would
    choose (``eval.tasks.gl.choose_backend``: OSMesa on a machine without an NVIDIA device), where
    the user set none; EGL where neither library is found (robosuite imports MuJoCo's GL)."""
    if "MUJOCO_GL" not in os.environ and "mujoco" not in sys.modules:
        from eval.tasks.gl import choose_backend

        try:
            choose_backend()
        except SetupError:
            os.environ["MUJOCO_GL"] = "egl"
    logger = logging.getLogger("robosuite_logs")  # the logger robosuite's log_utils configures at import
    if not any(isinstance(f, _StartupNotes) for f in logger.filters):
        logger.addFilter(_StartupNotes())
    for name in ("robosuite", "robosuite_logs"):
        logging.getLogger(name).setLevel(logging.WARNING)
        for h in logging.getLogger(name).handlers:
            h.setLevel(logging.WARNING)


def env_kwargs(horizon: int, control_freq: int = 20, robot: str = "Panda") -> dict:
    """``robosuite.make``'s keyword arguments as the tasks here use them: one robot with its
    default OSC_POSE composite controller, low-dim observations (no cameras, no renderer),
    ``ignore_done`` (the harness ends episodes), sparse rewards."""
    return {"robots": robot, "has_renderer": False, "has_offscreen_renderer": False, "use_camera_obs": False,
            "use_object_obs": True, "control_freq": control_freq, "horizon": horizon, "ignore_done": True,
            "reward_shaping": False}


class RobosuiteEnv:
    """One robosuite environment (``env_name``, ``env_kwargs`` as for ``robosuite.make``) whose
    observations are concatenated into state vectors by ``state_layout``. ``reset(seed)`` is
    deterministic in the seed."""

    def __init__(self, env_name: str, env_kwargs: dict, state_layout: tuple):
        quiet_robosuite()
        import robosuite

        quiet_robosuite()  # robosuite sets its logger's level on import
        self.env_name, self.env_kwargs, self.state_layout = env_name, dict(env_kwargs), state_layout
        self.env = robosuite.make(env_name, **env_kwargs)
        self.env.rng = np.random.default_rng(0)
        self._obs: dict = {}  # the current step's observations (reset fills them)

    # -- episode ---------------------------------------------------------------------------
    def reset(self, seed: int) -> np.ndarray:
        """New episode with the object placement and robot noise drawn from ``seed``; returns
        the state. A task that tracks its episode extends ``_began`` and ``_stepped``."""
        self.env.rng = np.random.default_rng(seed)  # hard reset rebuilds the samplers from it
        self._seeded()
        self._obs = self.env.reset()
        self._began()
        return self.state()

    def step(self, action) -> tuple[np.ndarray, bool]:
        """Apply one control step of ``action`` in [-1, 1]^A; returns (state, success)."""
        action = np.asarray(action, dtype=np.float64)
        dim = self.env.action_dim
        if action.shape != (dim,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be {dim} finite numbers, got {action!r}")
        self._obs, _, _, _ = self.env.step(np.clip(action, -1.0, 1.0))
        self._stepped()
        return self.state(), self.success()

    def _seeded(self):
        """Called after the seed's generator is set, before robosuite's reset: a task whose
        environment keeps a sampler built once (with the first generator) hands it this one."""

    def _began(self):
        """Called after every reset (the first observation is ``self._obs``)."""

    def _stepped(self):
        """Called after every step."""

    def obs(self) -> dict:
        """The observation dict of the current step (a task adds its own keys)."""
        return self._obs

    def state(self) -> np.ndarray:
        """The state vector of the current step, in ``state_layout``."""
        return state_from_obs(self.obs(), self.state_layout)

    def success(self) -> bool:
        """robosuite's own success check."""
        return bool(self.env._check_success())

    # -- exact save / restore --------------------------------------------------------------
    def _gripper(self):
        return self.env.robots[0].gripper["right"]

    def get_state(self) -> SimState:
        return SimState(copy.copy(self.env.sim.data._data), np.array(self._gripper().current_action, dtype=float, copy=True),
                        int(self.env.timestep), {k: np.array(v, copy=True) for k, v in self._obs.items()},
                        self.state())

    def set_state(self, s: SimState) -> np.ndarray:
        """Restore ``s``. The physics continues exactly; the first observation's relative-pose
        entries may lag one step (robosuite's sensor cache), about 2e-4 here. Nothing here may
        call ``sim.forward()``: it would refresh the one-substep-stale kinematics that
        robosuite's lite-physics controller reads, and the replay would drift."""
        import mujoco

        mujoco.mj_copyData(self.env.sim.data._data, self.env.sim.model._model, s.data)
        self._gripper().current_action = np.array(s.controller_state, copy=True)
        self.env.timestep = s.timestep
        for c in self.env.robots[0].composite_controller.part_controllers.values():
            c.new_update = True  # the controller re-reads its state from the restored data
        if s.obs is None:
            raise ValueError("this SimState has no observation: a robosuite environment restores from its own get_state")
        self._obs = {k: np.array(v, copy=True) for k, v in s.obs.items()}
        return self.state()

    def physics_state(self) -> tuple[np.ndarray, np.ndarray]:
        """The live MjData's qpos and qvel (not copies: read them before the next step)."""
        d = self.env.sim.data._data
        return d.qpos, d.qvel

    def model_data(self):
        """The live MjModel and MjData (read only: rendering)."""
        return self.env.sim.model._model, self.env.sim.data._data

    @contextmanager
    def controls_one_ulp_up(self):
        """robosuite's env.step with the arm torques its controller writes moved up by one ulp
        at every substep: the difference any other code for the same controller makes (the
        fidelity check's second floor)."""
        e = self.env
        pre_action = e._pre_action
        arm = np.array(e.robots[0]._ref_actuators_indexes_dict["right"])

        def nudged(action, policy_step=False):
            pre_action(action, policy_step)
            ctrl = e.sim.data._data.ctrl
            ctrl[arm] = np.nextafter(ctrl[arm], np.inf)

        e._pre_action = nudged
        try:
            yield
        finally:
            e._pre_action = pre_action

    # -- robomimic's records ---------------------------------------------------------------
    def flat_sim_state(self) -> np.ndarray:
        """robomimic's ``states`` entry: robosuite's flattened MjSim state (time, qpos, qvel)."""
        return np.array(self.env.sim.get_state().flatten())

    def model_xml(self) -> str:
        return self.env.sim.model.get_xml()

    def env_args(self) -> dict:
        """robomimic's ``env_args`` attribute."""
        return {"env_name": self.env_name, "type": 1,
                "env_kwargs": {**self.env_kwargs, "controller_configs": self.env.robots[0].composite_controller_config}}

    def close(self):
        self.env.close()


# -- the scene for the simulator engines --------------------------------------------------------
def controller_params(env: RobosuiteEnv) -> ControllerParams:
    """The parameters of the robot's OSC_POSE arm controller and its gripper, as
    ``diffsim_guide.sim.controller`` reimplements them."""
    e = env.env
    robot = e.robots[0]
    arm = robot.part_controllers["right"]
    m = e.sim.model._model
    arm_act = np.array(robot._ref_actuators_indexes_dict["right"])
    grip_act = np.array(robot._ref_actuators_indexes_dict["right_gripper"])
    return ControllerParams(
        qpos_idx=np.array(arm.qpos_index), qvel_idx=np.array(arm.qvel_index),
        arm_actuators=arm_act, arm_ctrl_range=m.actuator_ctrlrange[arm_act].copy(),
        grip_actuators=grip_act, grip_ctrl_range=m.actuator_ctrlrange[grip_act].copy(),
        eef_site=m.site(arm.ref_name).id, origin_pos=np.array(arm.origin_pos), origin_ori=np.array(arm.origin_ori),
        kp=np.array(arm.kp, float), kd=np.array(arm.kd, float), output_min=np.array(arm.output_min), output_max=np.array(arm.output_max),
        input_min=np.array(arm.input_min), input_max=np.array(arm.input_max), initial_joint=np.array(arm.initial_joint),
        uncoupling=bool(arm.uncoupling), grip_speed=float(robot.gripper["right"].speed),
    )


def robot_indices(env: RobosuiteEnv) -> dict:
    """Ids an observer reads: the end effector's body and site, the gripper's finger qpos
    addresses and the arm's qpos and qvel addresses."""
    e = env.env
    robot = e.robots[0]
    arm = robot.part_controllers["right"]
    m = e.sim.model._model
    eef_name = robot.robot_model.eef_name
    return {"eef_body": int(m.body(eef_name["right"] if isinstance(eef_name, dict) else eef_name).id),
            "eef_site": int(m.site(arm.ref_name).id),
            "grip_qpos": np.array([m.jnt_qposadr[m.joint(j).id] for j in robot.gripper["right"].joints]),
            "arm_qpos": np.array(arm.qpos_index), "arm_qvel": np.array(arm.qvel_index)}


@dataclass
class ArmObserver:
    """A one-object task's state vector (``layout``: ``eval.tasks.robomimic.low_dim_layout``)
    from an MjData with fresh kinematics, as robosuite's sensors give it: the end effector's
    grip-site position and body quaternion, the finger joints, the arm's joints. Plain data, so
    that a scene pickles and is checked on a machine without robosuite. A task's observer adds
    its ``object`` entry (``object_entry``, and ``object_batch`` for many worlds)."""

    layout: tuple
    object_body: int
    eef_body: int
    eef_site: int
    grip_qpos: np.ndarray
    arm_qpos: np.ndarray
    arm_qvel: np.ndarray

    def __call__(self, m, d) -> np.ndarray:
        eef_pos = d.site_xpos[self.eef_site].copy()
        entries = {"object": self.object_entry(d, eef_pos), "robot0_eef_pos": eef_pos,
                   "robot0_eef_quat": quat_xyzw(d.xquat[self.eef_body]), "robot0_gripper_qpos": d.qpos[self.grip_qpos],
                   "robot0_joint_pos": d.qpos[self.arm_qpos], "robot0_joint_vel": d.qvel[self.arm_qvel]}
        return np.concatenate([entries[key] for key, _ in self.layout])

    def batch(self, xpos, xquat, site_xpos, qpos, qvel, xp=np):
        """The state vectors [K, D] of K worlds from their fresh kinematics (``xpos`` [K, nbody,
        3], ``xquat`` [K, nbody, 4], ``site_xpos`` [K, nsite, 3]) and physics state (``qpos``,
        ``qvel``): ``__call__`` for many worlds at once, for engines that compute kinematics on
        their device (a GPU batch of ten thousand worlds over 16 steps is 160,000 calls).
        ``xp``: the array module (numpy, or ``jax.numpy`` for an engine that differentiates
        through it)."""
        eef_pos = site_xpos[:, self.eef_site]
        parts = {"object": self.object_batch(xpos, xquat, eef_pos, xp), "robot0_eef_pos": [eef_pos],
                 "robot0_eef_quat": [quat_xyzw(xquat[:, self.eef_body])], "robot0_gripper_qpos": [qpos[:, self.grip_qpos]],
                 "robot0_joint_pos": [qpos[:, self.arm_qpos]], "robot0_joint_vel": [qvel[:, self.arm_qvel]]}
        return xp.concatenate([x for key, _ in self.layout for x in parts[key]], 1)

    def object_entry(self, d, eef_pos: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def object_batch(self, xpos, xquat, eef_pos, xp) -> list:
        raise NotImplementedError


def export_scene(env: RobosuiteEnv, observe, state_dim: int, object_bodies: tuple, parked_bodies: tuple = ()) -> Scene:
    """The scene of ``env``'s current episode (call after ``reset``): the MuJoCo model, the
    controller's parameters and the task's ``observe`` (an ``Observer``). ``object_bodies``
    are the bodies the task's signals watch; ``parked_bodies`` bodies that stay out of play."""
    e = env.env
    robot = e.robots[0]
    m = e.sim.model._model
    # the robot's bodies but its gripper's (the arm's links, its base and the mount): objects
    # touch the fingers and the scene, never these
    arm = tuple(b for b in range(m.nbody) if m.body(b).name.startswith((robot.robot_model.naming_prefix, "fixed_mount")))
    return Scene(model=m, controller=controller_params(env), substeps=int(round(e.control_timestep / e.model_timestep)),
                 observe=observe, state_dim=state_dim, action_dim=int(e.action_dim), parked_bodies=tuple(parked_bodies),
                 xml=e.sim.model.get_xml(), object_bodies=tuple(object_bodies), arm_bodies=arm)


# -- quaternions, batched (observers' ``batch``) -----------------------------------------------
def quat_xyzw(wxyz):
    """MuJoCo's (w, x, y, z) as robosuite's (x, y, z, w), [..., 4]."""
    return wxyz[..., [1, 2, 3, 0]]


def quat_mul(a, b, xp=np):
    """Hamilton products of wxyz quaternions [..., 4] (MuJoCo's mju_mulQuat, batched)."""
    aw, ax, ay, az = xp.moveaxis(a, -1, 0)
    bw, bx, by, bz = xp.moveaxis(b, -1, 0)
    return xp.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def rotate(v, q, xp=np):
    """Vectors [..., 3] rotated by unit wxyz quaternions [..., 4] (mju_rotVecQuat, batched)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2 * xp.cross(u, v)
    return v + w * t + xp.cross(u, t)
