"""The Warp engine's adjoint (``sim/warp_adjoint.py``) against the engine's own central
differences on the Can scene, and the pieces it is made of. Needs MuJoCo Warp's differentiable
build (the ``[warp-diff]`` extra) and robosuite; the first run compiles Warp's kernels for the
CPU (minutes on two cores, cached in ~/.cache/warp afterwards)."""

import numpy as np
import pytest
import torch

from diffsim_guide.sim.controller import ControllerParams, goal_deltas


def _params(rng) -> ControllerParams:
    z = np.zeros
    return ControllerParams(qpos_idx=z(7, int), qvel_idx=z(7, int), arm_actuators=z(7, int), arm_ctrl_range=z((7, 2)),
                            grip_actuators=z(2, int), grip_ctrl_range=z((2, 2)), eef_site=0, origin_pos=z(3),
                            origin_ori=np.eye(3), kp=z(6), kd=z(6), output_min=np.r_[[-0.05] * 3, [-0.5] * 3],
                            output_max=np.r_[[0.05] * 3, [0.5] * 3], input_min=-np.ones(6), input_max=np.ones(6),
                            initial_joint=z(7))


def test_goal_deltas_in_torch_match_numpy_and_differentiate():
    from diffsim_guide.sim.warp_adjoint import goal_deltas_torch

    rng = np.random.default_rng(0)
    p = _params(rng)
    a = rng.uniform(-1.2, 1.2, (64, 6))
    a[0, 3:] = 0.0  # a zero rotation: Rodrigues' formula at its removable singularity
    pos, rot = goal_deltas(p, a)
    tp, tr = goal_deltas_torch(p, torch.as_tensor(a))
    np.testing.assert_allclose(tp.numpy(), pos, atol=1e-12)
    np.testing.assert_allclose(tr.numpy(), rot, atol=1e-6)  # robosuite rounds its quaternion to float32
    x = torch.as_tensor(a[:4], dtype=torch.float64).requires_grad_(True)
    assert torch.autograd.gradcheck(lambda v: goal_deltas_torch(p, v)[1], (x,))


@pytest.fixture(scope="module")
def can():
    pytest.importorskip("robosuite", reason="the Can scene needs robosuite")
    from diffsim_guide.sim.warp_engine import differentiable

    if not differentiable():
        pytest.skip("MuJoCo Warp's differentiable build is not installed (pip install -e '.[warp-diff]')")
    import dataclasses

    from diffsim_guide.sim.warp_engine import WarpEngine
    from eval.tasks.can.task import CanTask

    env = CanTask().make_env()
    env.reset(10_000_000_000)
    scene, start = env.scene(), env.get_state()
    yield WarpEngine(scene, device="cpu"), WarpEngine(dataclasses.replace(scene, substeps=5), device="cpu"), start
    env.close()


def _fd(engine, start, a, g, eps=1e-2):
    out = np.zeros(a.shape)
    for k in range(a.shape[1]):
        for j in range(6):
            up, down = a.copy(), a.copy()
            up[0, k, j] += eps
            down[0, k, j] -= eps
            s = engine.rollout(start, np.concatenate([up, down]))
            out[0, k, j] = ((s[0] - s[1]) * g[0]).sum() / (2 * eps)
    return out


def test_the_adjoint_is_the_gradient_central_differences_estimate(can):
    """Two actions of 25 substeps from a live Can state (the arm free, the can standing in
    contact): the taped states equal the engine's rollout, and the pullback of a cotangent on the
    hand's position and the joints agrees with the engine's own central differences."""
    engine, _, start = can
    a = np.random.default_rng(0).uniform(-0.5, 0.5, (1, 2, 7))
    a[..., 6] = -1.0
    states, pullback = engine.adjoint(start, a)
    np.testing.assert_array_equal(states, engine.rollout(start, a))
    g = np.zeros_like(states)
    g[..., 14:17], g[..., 23:30] = 1.0, 0.3  # the hand's position, the arm's joints
    ad = pullback(g)
    assert np.isfinite(ad).all() and not ad[..., 6].any()  # the gripper goes through sign(): zero
    fd = _fd(engine, start, a, g)[..., :6].ravel()
    ad = ad[..., :6].ravel()
    cos = ad @ fd / np.linalg.norm(ad) / np.linalg.norm(fd)
    assert cos > 0.999 and 0.95 < np.linalg.norm(ad) / np.linalg.norm(fd) < 1.05, (cos, ad, fd)


def test_a_batch_of_worlds_pulls_back_each_row_alone(can):
    _, short, start = can
    a = np.random.default_rng(1).uniform(-0.5, 0.5, (3, 2, 7))
    a[..., 6] = -1.0
    g = np.random.default_rng(2).normal(size=(3, 2, short.scene.state_dim))
    states, pullback = short.adjoint(start, a)
    both = pullback(g)
    for i in range(3):
        s_i, pb_i = short.adjoint(start, a[i:i + 1])
        np.testing.assert_allclose(states[i], s_i[0], atol=1e-5)
        np.testing.assert_allclose(both[i], pb_i(g[i:i + 1])[0], atol=1e-3 * np.abs(both[i]).max())


def test_the_build_counts_the_inertias_adjoint_once_under_the_fix(can):
    """MuJoCo Warp's differentiable build at eeac6f2 records two adjoints of the composite
    inertias; ``single_cinert_adjoint`` keeps one. The mass matrix's gradient w.r.t. qpos then
    matches central differences."""
    import mujoco_warp as mjw
    import warp as wp

    from diffsim_guide.sim.warp_adjoint import single_cinert_adjoint

    engine, _, start = can
    m = engine.mw
    q0 = np.asarray(start.data.qpos, np.float32)
    w = np.random.default_rng(3).normal(size=engine.m.nM).astype(np.float32)

    @wp.kernel
    def weighted(M: wp.array2d(dtype=float), w: wp.array(dtype=float), loss: wp.array(dtype=float)):
        i = wp.tid()
        wp.atomic_add(loss, 0, M[0, i] * w[i])

    def loss(q, grad):
        with wp.ScopedDevice("cpu"):
            d = mjw.put_data(engine.physics, start.data, nworld=1, nconmax=64, njmax=256)
            if grad:
                mjw.enable_grad(d)
            d.qpos = wp.array(q[None], dtype=float, requires_grad=grad)
            out = wp.zeros(1, dtype=float, requires_grad=grad)
            tape = wp.Tape()
            with tape, single_cinert_adjoint():
                mjw.step1(m, d)
                wp.launch(weighted, dim=len(w), inputs=[d.M, wp.array(w, dtype=float)], outputs=[out])
            if not grad:
                return float(out.numpy()[0])
            tape.backward(loss=out)
            return d.qpos.grad.numpy()[0, :7]

    ad = loss(q0, True)
    E = np.eye(len(q0), dtype=np.float32) * 1e-3
    fd = np.array([(loss(q0 + E[i], False) - loss(q0 - E[i], False)) / 2e-3 for i in range(7)])
    assert ad @ fd / np.linalg.norm(ad) / np.linalg.norm(fd) > 0.999, (ad, fd)
