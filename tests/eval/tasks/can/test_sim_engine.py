"""The simulator backend: matches robosuite's env.step; its gradients are consistent."""

import numpy as np
import pytest

from diffsim_guide.sim.controller import axisangle_to_mat, goal_deltas
from diffsim_guide.sim.gradients import jacobian_fd, jacobian_smooth
from diffsim_guide.sim.mujoco_engine import MujocoEngine
from eval.fidelity import compare_cases, record_cases
from eval.tasks.can import TASK
from eval.tasks.can.env import CanEnv
from eval.tasks.can.scene import export_scene


@pytest.fixture(scope="module")
def env():
    e = CanEnv()
    yield e
    e.close()


def test_axis_angle_matches_scipy():
    """A rotation to robosuite's float32 rounding of the quaternion."""
    from scipy.spatial.transform import Rotation

    v = np.random.default_rng(0).normal(size=(5, 3)) * 0.3
    v[0] = 0.0
    np.testing.assert_allclose(axisangle_to_mat(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-6)


def test_axis_angle_is_robosuites_to_the_bit():
    """The goal orientation's rotation as robosuite's OSC computes it, float32 steps included
    (a float64 version is off by up to 1e-8, which contact grows into visible deviations)."""
    import robosuite.utils.transform_utils as T

    rng = np.random.default_rng(0)
    v = rng.uniform(-0.5, 0.5, (20000, 3)) * rng.uniform(0, 1, (20000, 1))
    v[0] = 0.0
    v[1] = (1e-12, 0.0, 0.0)  # tiny but not zero: robosuite rotates by it
    ours = axisangle_to_mat(v)
    theirs = np.array([T.quat2mat(T.axisangle2quat(x)) for x in v])
    assert np.array_equal(ours, theirs), np.abs(ours - theirs).max()


def test_engine_matches_robosuite_env_step(env):
    rng = np.random.default_rng(1)
    starts = [(3, rng.uniform(-1, 1, (k, 7))) for k in (0, 20, 45)]
    rep = compare_cases(TASK, record_cases(TASK, starts, TASK.prediction_horizon, env=env))
    assert "_pre_action" not in vars(env.env) or vars(env.env)["_pre_action"] == type(env.env)._pre_action.__get__(env.env)
    assert all("floor_ulp_can_pos_m" in r for r in rep["per_state"]) and rep["beyond_floors"] == []
    assert rep["max"]["can_pos_m"] < 1e-4 and rep["max"]["eef_pos_m"] < 1e-4
    assert rep["max"]["can_rot_rad"] < 1e-4 and rep["max"]["eef_rot_rad"] < 1e-4


def test_batched_worlds_equal_single_worlds(env):
    env.reset(4)
    scene = export_scene(env)
    start = env.get_state()
    acts = np.random.default_rng(2).uniform(-1, 1, (3, 4, 7))
    batched = MujocoEngine(scene, threads=2).rollout(start, acts)
    for i in range(3):
        single = MujocoEngine(scene, threads=1).rollout(start, acts[i:i + 1])
        np.testing.assert_allclose(batched[i], single[0], atol=1e-12)


def test_batched_observer_equals_the_one_world_observer(env):
    """The form the Warp engine uses (every world and step at once) gives the same states as
    the per-world observer, on states with the can tipped and turned in the gripper."""
    import mujoco

    env.reset(6)
    scene = export_scene(env)
    m, rng = scene.model, np.random.default_rng(3)
    datas = []
    for _ in range(5):
        d = mujoco.MjData(m)
        d.qpos[:] = env.get_state().data.qpos + rng.normal(0, 0.3, m.nq)
        d.qvel[:] = rng.normal(0, 1, m.nv)
        mujoco.mj_kinematics(m, d)
        datas.append(d)
    one = np.stack([scene.observe(m, d) for d in datas])
    stack = lambda k: np.stack([getattr(d, k) for d in datas])  # noqa: E731
    batch = scene.observe.batch(stack("xpos"), stack("xquat"), stack("site_xpos"), stack("qpos"), stack("qvel"))
    np.testing.assert_allclose(batch, one, atol=1e-12)


def test_warp_pools_grow_by_powers_of_two_then_by_1024():
    from diffsim_guide.sim.warp_engine import pool_size

    assert [pool_size(n) for n in (1, 2, 3, 193, 1024, 1025, 4825, 9650)] == [1, 2, 4, 256, 1024, 2048, 5120, 10240]


def test_compiled_controller_equals_numpy_reference(env):
    """The compiled per-world controller (the default) and the batched numpy one agree, also
    across grasp contact and with worlds starting at different steps."""
    env.reset(6)
    rng = np.random.default_rng(4)
    for _ in range(30):
        env.step(rng.uniform(-1, 1, 7))
    scene, start = export_scene(env), env.get_state()
    acts = rng.uniform(-1, 1, (5, 8, 7))
    t0 = np.array([0, 0, 1, 3, 7])
    ref = MujocoEngine(scene, threads=1, compiled=False).rollout(start, acts, t0=t0)
    got = MujocoEngine(scene, threads=2, compiled=True).rollout(start, acts, t0=t0)
    np.testing.assert_allclose(got, ref, atol=1e-9)
    assert np.isnan(got[4, :7]).all() and not np.isnan(got[4, 7]).any()


def test_spd_inverse_equals_inv_and_falls_back_to_pinv():
    """The compiled controller's inverse: robosuite's inv/pinv to rounding on positive definite
    matrices, and pinv itself on a singular one (a Jacobian that has lost rank)."""
    from diffsim_guide.sim.compiled import _spd_inverse

    rng = np.random.default_rng(0)
    for n in (3, 6, 7):
        B = rng.normal(size=(n, n))
        A = B @ B.T + 0.1 * np.eye(n)
        np.testing.assert_allclose(_spd_inverse(A), np.linalg.inv(A), rtol=1e-9, atol=1e-12)
    J = rng.normal(size=(6, 5))  # rank 5
    S = J @ J.T
    np.testing.assert_allclose(_spd_inverse(S), np.linalg.pinv(S), atol=1e-9)


def test_native_substep_loop_equals_the_python_loop(env):
    """MuJoCo called from compiled code (the default where libmujoco is found) gives the very
    same states as the Python loop around the same compiled controller."""
    import mujoco

    from diffsim_guide.sim import compiled

    if compiled._LIB is None:
        pytest.skip("libmujoco not found beside the mujoco package")
    env.reset(13)
    scene, start = export_scene(env), env.get_state()
    acts = np.random.default_rng(9).uniform(-1, 1, (6, 6))
    out = []
    for native in (True, False):
        cc = compiled.CompiledController(scene.model, scene.controller, native=native)
        d = mujoco.MjData(scene.model)
        mujoco.mj_copyData(d, scene.model, start.data)
        buf = cc.scratch()
        for d_pos, rot in zip(*goal_deltas(scene.controller, acts)):
            cc.action_step(d, d_pos, rot, np.array([0.3, -0.3]), scene.substeps, buf)
        out.append(np.r_[d.qpos, d.qvel, d.ctrl])
    np.testing.assert_array_equal(out[0], out[1])


def test_whole_chunk_native_path_equals_the_step_by_step_one(env):
    """A rollout without snapshots runs each world's chunk in one native call; with snapshots it
    goes step by step over all worlds. Both give the very same states, starting steps too."""
    from diffsim_guide.sim import compiled

    if compiled._LIB is None:
        pytest.skip("libmujoco not found beside the mujoco package")
    env.reset(21)
    for a in np.random.default_rng(2).uniform(-1, 1, (30, 7)):
        env.step(a)
    scene, start = export_scene(env), env.get_state()
    acts = np.random.default_rng(3).uniform(-1, 1, (5, 6, 7))
    t0 = np.array([0, 2, 5, 0, 1])
    eng = MujocoEngine(scene, threads=2)
    whole = eng.rollout(start, acts, t0=t0)
    stepwise, _ = eng.rollout(start, acts, t0=t0, snapshots=True)
    np.testing.assert_array_equal(whole, stepwise)


def test_partial_rollout_from_snapshot_equals_full(env):
    env.reset(5)
    scene = export_scene(env)
    eng = MujocoEngine(scene, threads=1)
    start = env.get_state()
    acts = np.random.default_rng(3).uniform(-1, 1, (1, 5, 7))
    full, snaps = eng.rollout(start, acts, snapshots=True)
    part = eng.rollout([snaps[2]], acts, t0=[2])
    np.testing.assert_allclose(part[0, 2:], full[0, 2:], atol=1e-12)
    assert np.isnan(part[0, :2]).all()


def test_free_space_gradients_agree_across_step_sizes(env):
    env.reset(6)
    scene = export_scene(env)
    eng = MujocoEngine(scene, threads=2)
    start = env.get_state()
    a = np.random.default_rng(4).uniform(-0.3, 0.3, (4, 7))
    _, j1 = jacobian_fd(eng, start, a, step=1e-2, frozen=TASK.frozen_action_dims)
    _, j2 = jacobian_fd(eng, start, a, step=1e-3, frozen=TASK.frozen_action_dims)
    cos = float(np.dot(j1.ravel(), j2.ravel()) / np.linalg.norm(j1) / np.linalg.norm(j2))
    assert cos > 0.99
    assert np.all(j1[..., 6] == 0)  # the gripper dimension is never perturbed
    assert np.all(j1[0, :, 1:, :] == 0)  # causality: step 0 does not depend on later actions
    _, js = jacobian_smooth(eng, start, a, sigma=1e-2, samples=64, frozen=TASK.frozen_action_dims)
    cs = float(np.dot(j1.ravel(), js.ravel()) / np.linalg.norm(j1) / np.linalg.norm(js))
    assert cs > 0.5  # an unbiased but noisy estimate of the same Jacobian


def test_fd_in_one_batch_equals_staggered_restarts(env):
    """The Warp engine's way (nominal and every perturbation rolled together from the first
    step) gives the C engine's Jacobian (perturbations restarted from snapshots)."""
    env.reset(7)
    scene, start = export_scene(env), env.get_state()
    a = np.random.default_rng(5).uniform(-0.5, 0.5, (3, 7))
    eng = MujocoEngine(scene, threads=2)
    s1, j1 = jacobian_fd(eng, start, a, frozen=TASK.frozen_action_dims)
    eng.one_batch = True
    s2, j2 = jacobian_fd(eng, start, a, frozen=TASK.frozen_action_dims)
    np.testing.assert_allclose(s2, s1, atol=1e-12)
    np.testing.assert_allclose(j2, j1, atol=1e-7)


def test_saved_cases_check_the_same_without_robosuite(env, tmp_path):
    """check-sim --save-cases / --cases: the C engine on reloaded cases reports what it did live."""
    from eval.fidelity import load_cases, save_cases

    rng = np.random.default_rng(6)
    cases = record_cases(TASK, [(8, rng.uniform(-1, 1, (10, 7))), (9, np.zeros((0, 7)))], horizon=4, env=env)
    live = compare_cases(TASK, cases, "mujoco")
    save_cases(tmp_path / "c.npz", cases)
    again = compare_cases(TASK, load_cases(tmp_path / "c.npz"), "mujoco")
    assert again["max"] == live["max"]
    assert live["max"]["eef_pos_m"] < 1e-4


def test_engine_keeps_model_refuses_another(env):
    env.reset(10)
    scene = export_scene(env)
    eng = MujocoEngine(scene, threads=1)
    import copy
    import dataclasses

    eng.set_scene(export_scene(env))  # the same model, another episode's controller: kept
    other = dataclasses.replace(scene, model=copy.copy(scene.model))  # as robosuite's hard reset builds one
    with pytest.raises(ValueError, match="new engine"):
        eng.set_scene(other)


def test_warp_engine_without_warp_is_a_clear_error(env):
    pytest.importorskip("mujoco")
    import importlib.util

    if importlib.util.find_spec("warp") is not None:
        pytest.skip("warp is installed here")
    from diffsim_guide.dynamics import make_engine

    env.reset(3)
    with pytest.raises(RuntimeError, match="warp-lang and mujoco-warp"):
        make_engine("warp", export_scene(env))


@pytest.mark.slow
def test_warp_engine_matches_robosuite_within_float32(env):
    """MuJoCo Warp on the CPU (minutes of compile on first use): float32 physics, one contact
    per cylinder pair (its CCD has no multi-contact for them), against robosuite's env.step."""
    pytest.importorskip("warp")
    pytest.importorskip("mujoco_warp")
    rng = np.random.default_rng(7)
    cases = record_cases(TASK, [(3, rng.uniform(-1, 1, (20, 7)))], TASK.prediction_horizon, env=env)
    rep = compare_cases(TASK, cases, engine="warp", engine_options={"device": "cpu"})
    assert rep["max"]["eef_pos_m"] < 1e-4 and rep["max"]["eef_rot_rad"] < 1e-3
    assert rep["max"]["can_pos_m"] < 1e-3 and rep["max"]["can_rot_rad"] < 1e-2


@pytest.mark.slow
def test_warp_staggered_restarts_continue_the_nominal_rollout(env):
    """The Warp engine keeps every step's state on the device and loads late-starting worlds
    mid-rollout: a world restarted at step 3 from world 0's own snapshot continues it."""
    pytest.importorskip("mujoco_warp")
    from diffsim_guide.dynamics import make_engine

    env.reset(12)
    scene, start = export_scene(env), env.get_state()
    eng = make_engine("warp", scene, device="cpu")
    a = np.random.default_rng(8).uniform(-0.5, 0.5, (1, 6, 7))
    nominal, snaps = eng.rollout(start, a, snapshots=True)
    both = eng.rollout([start, snaps[3]], np.concatenate([a, a]), t0=np.array([0, 3]))
    np.testing.assert_allclose(both[0], nominal[0], atol=1e-6)  # one world or two: float32 sums
    assert np.isnan(both[1, :3]).all()
    np.testing.assert_allclose(both[1, 3:], nominal[0, 3:], atol=1e-5)


def test_physics_model_switches_off_only_the_parked_bodies(env):
    from diffsim_guide.sim.mujoco_engine import physics_model

    env.reset(3)
    scene = export_scene(env)
    m = scene.model
    assert len(scene.parked_bodies) == 3 and m.body("Can_main").id not in scene.parked_bodies
    pruned = physics_model(scene)
    parked = np.isin(m.geom_bodyid, scene.parked_bodies)
    assert pruned is not m and (pruned.nq, pruned.nv, pruned.ngeom) == (m.nq, m.nv, m.ngeom)
    assert not pruned.geom_contype[parked].any() and not pruned.geom_conaffinity[parked].any()
    np.testing.assert_array_equal(pruned.geom_contype[~parked], m.geom_contype[~parked])
    assert m.geom_contype[parked].any()  # the scene's own model is left as it was
    assert physics_model(scene, prune_parked=False) is m
    assert MujocoEngine(scene, threads=1, prune_parked=False).m is m


@pytest.mark.slow
def test_warp_lockstep_shares_one_engine_and_batches_every_gradient():
    """Lockstep on the Warp engine (CPU device, a tiny batch): two episodes of the same physics
    share one engine, each world gets its episode's posture, and the finite differences of both
    chunks in one batch of worlds equal each chunk's alone (float32 tolerance)."""
    pytest.importorskip("mujoco_warp")
    import torch

    from diffsim_guide.dynamics import make_dynamics
    from diffsim_guide.types import SimConfig

    dyn = make_dynamics("warp", TASK, sim=SimConfig(device="cpu"))
    envs = [TASK.make_env() for _ in range(2)]
    for seed, env in enumerate(envs):
        env.reset(20 + seed)
        dyn.begin_episode(env)
    starts = [dyn.start(env) for env in envs]
    assert starts[0].engine is starts[1].engine
    assert not np.array_equal(starts[0].posture, starts[1].posture)  # robosuite's initial joint noise
    a = torch.as_tensor(np.random.default_rng(9).uniform(-0.5, 0.5, (2, 4, 7)), dtype=torch.float32)

    def grad(rows):
        x = a[rows].clone().requires_grad_(True)
        sig = dyn.rollout([starts[i] for i in rows], x)
        (sig["can_tilt_deg"].sum() + sig["eef_height"].sum()).backward()
        return torch.stack([sig["eef_height"][..., -1]]).detach(), x.grad

    both_h, both_g = grad([0, 1])
    for i in range(2):
        h, g = grad([i])
        torch.testing.assert_close(both_h[:, i], h[:, 0], atol=1e-4, rtol=0)
        torch.testing.assert_close(both_g[i], g[0], atol=2e-2 * float(g.abs().max()) + 1e-4, rtol=0)
