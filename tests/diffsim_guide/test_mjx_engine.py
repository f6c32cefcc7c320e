"""The mjx engine (MJX, JAX): its rollout against MuJoCo C's and its adjoint against central
differences on the toy scene (seconds), the model it builds of the Can scene (no MJX compile),
and on the Can scene itself against robosuite (slow: minutes of compile)."""

import numpy as np
import pytest
import torch

from diffsim_guide.dynamics import make_dynamics, make_engine
from diffsim_guide.sim.gradients import jacobian_fd


@pytest.fixture(scope="module")
def toy():
    pytest.importorskip("mujoco.mjx")
    from eval.tasks.toy import TASK

    env = TASK.make_env()
    env.reset(3)
    for a in np.random.default_rng(0).uniform(-1, 1, (5, 2)):
        env.step(a)
    return TASK, env, env.scene(), env.get_state()


@pytest.fixture(scope="module")
def engines(toy):
    _, _, scene, _ = toy
    return make_engine("mujoco", scene, threads=1), make_engine("mjx", scene, cache_dir="")


def test_mjx_rollout_equals_mujoco_c_on_the_toy_scene(toy, engines):
    _, _, _, start = toy
    c, x = engines
    acts = np.random.default_rng(1).uniform(-1.5, 1.5, (3, 16, 2))  # beyond [-1, 1]: the clip too
    assert np.abs(x.rollout(start, acts) - c.rollout(start, acts)).max() < 1e-12


def test_mjx_restarts_from_snapshots_continue_the_rollout(toy, engines):
    _, _, _, start = toy
    _, x = engines
    acts = np.random.default_rng(2).uniform(-1, 1, (2, 16, 2))
    nominal, snaps = x.rollout(start, acts[:1], snapshots=True)
    later = x.rollout([snaps[4], snaps[9]], acts, t0=np.array([4, 9]))
    assert np.isnan(later[0, :4]).all() and np.isnan(later[1, :9]).all()
    assert np.abs(later[0, 4:] - nominal[0, 4:]).max() < 1e-12  # the same actions from step 4 on


def test_mjx_engines_of_equal_models_share_their_compiled_functions(toy, engines):
    """robosuite rebuilds an equal model at every reset: a second engine compiles nothing."""
    import copy
    import dataclasses

    _, _, scene, start = toy
    _, x = engines
    other = make_engine("mjx", dataclasses.replace(scene, model=copy.copy(scene.model)), cache_dir="")
    assert other.m is not x.m and other._roll is x._roll and other.mx is x.mx
    acts = np.random.default_rng(6).uniform(-1, 1, (1, 16, 2))
    assert np.array_equal(other.rollout(start, acts), x.rollout(start, acts))


def test_mjx_adjoint_is_the_jacobian_that_central_differences_estimate(toy, engines):
    """Smooth dynamics (no contact): reverse mode and central differences at a small step agree."""
    _, _, _, start = toy
    c, x = engines
    acts = np.random.default_rng(3).uniform(-0.8, 0.8, (16, 2))
    states, pullback = x.adjoint(start, acts[None])
    g = np.random.default_rng(4).normal(size=states.shape)
    _, jac = jacobian_fd(c, start, acts, step=1e-5)
    fd = np.einsum("hd,hdka->ka", g[0], jac)
    assert np.abs(states - c.rollout(start, acts[None])).max() < 1e-12
    assert np.abs(pullback(g)[0] - fd).max() < 1e-7 * np.abs(fd).max()


def test_mjx_backend_backpropagates_through_the_adjoint(toy):
    """``SimDynamics`` over the mjx engine: torch's backward goes through MJX's reverse mode,
    rows from one start each, and gives the gradient that the mujoco backend estimates."""
    task, env, _, _ = toy
    out = {}
    for name in ("mjx", "mujoco"):
        dyn = make_dynamics(name, task)
        dyn.begin_episode(env)
        start = dyn.start(env)
        a = torch.tensor(np.random.default_rng(5).uniform(-0.8, 0.8, (2, 16, 2)), requires_grad=True)
        sig = dyn.rollout(start, a)
        sig["hand_y"].sum().backward()
        out[name] = a.grad.numpy()
    assert np.abs(out["mjx"]).max() > 0
    assert np.abs(out["mjx"] - out["mujoco"]).max() < 1e-4 * np.abs(out["mujoco"]).max()  # FD at its 1e-2 step


@pytest.fixture(scope="module")
def can_scene():
    from eval.tasks.can.env import CanEnv

    env = CanEnv()
    env.reset(3)
    yield env.scene()
    env.close()


def test_mjx_model_of_the_can_scene_keeps_only_the_cans_contacts(can_scene):
    import mujoco

    from diffsim_guide.sim.mjx_engine import mjx_model

    m = mjx_model(can_scene)
    assert (m.ngeom, m.nq, m.nv) == (can_scene.model.ngeom, can_scene.model.nq, can_scene.model.nv)
    can = np.isin(m.geom_bodyid, can_scene.object_bodies)
    arm = np.isin(m.geom_bodyid, can_scene.arm_bodies)
    cyl = m.geom_type == mujoco.mjtGeom.mjGEOM_CYLINDER
    assert can.any() and arm.any() and cyl.any()
    assert (m.geom_contype[can] == 1).all() and (m.geom_contype[~can] == 0).all()
    assert (m.geom_conaffinity[arm | cyl] == 0).all()
    fingers = np.array(["finger" in (m.body(b).name or "") for b in m.geom_bodyid])
    assert (m.geom_conaffinity[fingers & (can_scene.model.geom_conaffinity > 0)] == 1).any()  # the grasp stays
    assert m.opt.iterations == 8 and m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_SENSOR
    # every mesh's convex hull at most 128 vertices (the scene's own: thousands)
    hull = [m.mesh_graph[m.mesh_graphadr[i]] for i in range(m.nmesh) if m.mesh_graphadr[i] >= 0]
    assert hull and max(hull) <= 128
    with pytest.raises(ValueError, match="objects"):
        mjx_model(type(can_scene)(**{**vars(can_scene), "object_bodies": ()}))


@pytest.mark.slow
def test_mjx_engine_follows_robosuite_on_the_can_scene():
    """MJX on the rebuilt Can model (minutes of compile), two states of 16 random actions:
    within the survey's deviations of the rebuilt model (the can 1e-3 m, the arm 1e-3 m)."""
    pytest.importorskip("mujoco.mjx")
    from eval.fidelity import compare_cases, record_cases
    from eval.tasks.can import TASK

    rng = np.random.default_rng(7)
    cases = record_cases(TASK, [(3, rng.uniform(-1, 1, (20, 7))), (4, np.zeros((0, 7)))], TASK.prediction_horizon)
    rep = compare_cases(TASK, cases, engine="mjx")
    assert rep["max"]["eef_pos_m"] < 1e-3 and rep["max"]["can_pos_m"] < 1e-3
