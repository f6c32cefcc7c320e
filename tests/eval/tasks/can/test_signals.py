"""The shared signal function and the transport window."""

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from eval.tasks.can.metrics import episode_tilt_stats, transport_window
from eval.tasks.can.signals import SIGNALS, SLICES, STATE_DIM, WM_MODELED, can_signals
from eval.tasks.signal_ops import tilt_deg_from_quat


def _state_with_can(quat_xyzw, pos=(0.1, 0.2, 0.9), eef=(0.1, 0.2, 1.0), grip=(0.02, -0.02)):
    s = np.zeros(STATE_DIM)
    s[SLICES["object"]][0:3] = pos
    s[SLICES["object"]][3:7] = quat_xyzw
    s[SLICES["robot0_eef_pos"]] = eef
    s[SLICES["robot0_gripper_qpos"]] = grip
    return s


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 1, 0], [1, 1, 0], [0.3, -0.8, 0.2]])
@pytest.mark.parametrize("angle_deg", [0.0, 3.0, 5.0, 17.0, 45.0, 90.0, 150.0])
def test_known_rotation_gives_its_tilt(axis, angle_deg):
    axis = np.array(axis, float) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(axis * math.radians(angle_deg)) * Rotation.from_euler("z", 37, degrees=True)
    sig = can_signals(_state_with_can(R.as_quat()))
    expected = math.degrees(math.acos(np.clip(R.as_matrix()[2, 2], -1, 1)))
    assert sig["can_tilt_deg"] == pytest.approx(expected, abs=1e-4)
    assert sig["can_rzz"] == pytest.approx(R.as_matrix()[2, 2], abs=1e-9)
    if axis[2] == 0:  # a rotation about a horizontal axis tilts by exactly its angle
        assert sig["can_tilt_deg"] == pytest.approx(angle_deg, abs=1e-4)


def test_signals_numpy_and_torch_agree_and_gradient_is_finite_upright():
    s = np.stack([_state_with_can(Rotation.from_euler("x", a, degrees=True).as_quat()) for a in (0.0, 10.0)])
    ns = can_signals(s)
    t = torch.tensor(s, requires_grad=True)
    ts = can_signals(t)
    assert set(ns) == set(SIGNALS) == set(ts)
    for k in SIGNALS:
        np.testing.assert_allclose(ts[k].detach().numpy(), ns[k], atol=1e-9)
    ts["can_tilt_deg"].sum().backward()
    assert torch.isfinite(t.grad).all()
    assert ns["gripper_width"][0] == pytest.approx(0.04)
    assert ns["can_eef_dist"][0] == pytest.approx(0.1, abs=1e-6)


def test_quaternion_sign_does_not_matter():
    q = Rotation.from_euler("y", 12, degrees=True).as_quat()
    assert tilt_deg_from_quat(q) == pytest.approx(tilt_deg_from_quat(-q))


def test_wrong_state_size_is_refused():
    with pytest.raises(ValueError, match="37"):
        can_signals(np.zeros(5))


def test_world_model_entries_exclude_derived_ones():
    assert len(WM_MODELED) == 26
    assert not set(WM_MODELED) & set(range(STATE_DIM)[SLICES["robot0_eef_quat"]])


def test_transport_window():
    z0 = 0.86
    can_z = np.array([0.86, 0.86, 0.865, 0.871, 0.95, 1.0, 1.0, 0.9, 0.85, 0.85])
    in_bin = np.array([0, 0, 0, 0, 0, 0, 0, 0, 1, 1], bool)
    assert transport_window(can_z, in_bin, z0) == (3, 8)
    assert transport_window(can_z, np.zeros(10, bool), z0) == (3, 10)  # never placed: to the end
    assert transport_window(np.full(10, 0.86), in_bin, z0) == (0, 0)  # never lifted: empty
    # a bin entry before the lift does not close the window
    assert transport_window(can_z, np.array([1, 0, 0, 0, 0, 0, 0, 0, 0, 1], bool), z0) == (3, 9)


def test_episode_tilt_stats_count_only_the_window():
    tilts = [0, 0, 0, 2, 3, 4, 4.5, 2, 12, 12]  # large tilt only after the window closes
    states = np.stack([_state_with_can(Rotation.from_euler("x", a, degrees=True).as_quat(), pos=(0.1, 0.2, z))
                       for a, z in zip(tilts, [0.86, 0.86, 0.86, 0.9, 1.0, 1.0, 1.0, 0.95, 0.85, 0.85])])
    in_bin = [0] * 8 + [1, 1]
    st = episode_tilt_stats(states, in_bin, 0.86)
    assert st["window"] == [3, 8]
    assert not st["violation"] and st["violation_episode"]
    assert st["max_tilt_deg"] == pytest.approx(4.5, abs=1e-6)


def test_the_target_region_is_robosuites():
    """can_bin_dist < 0 exactly where robosuite counts the can as in its bin (not_in_bin)."""
    from eval.tasks.can.env import CanEnv
    from eval.tasks.can.signals import BIN_HIGH, BIN_LOW

    env = CanEnv()
    try:
        rng = np.random.default_rng(0)
        lo, hi = np.array(BIN_LOW), np.array(BIN_HIGH)
        points = rng.uniform(lo - 0.05, hi + 0.05, size=(400, 3))
        states = np.stack([_state_with_can([0, 0, 0, 1], pos=p) for p in points])
        inside = can_signals(states[None])["can_bin_dist"][0] < 0
        robosuite = np.array([env.in_target_bin(p) for p in points])
        assert inside.any() and (~inside).any()
        np.testing.assert_array_equal(inside, robosuite)
    finally:
        env.close()


def test_region_heights_and_speeds_by_hand():
    from eval.tasks.can.signals import TABLE_Z
    from eval.tasks.signal_ops import DT_S, box_signed_distance, speed

    assert box_signed_distance(np.array([0.0, 0.0, 0.0]), (-1, -1, -1), (1, 1, 1)) == pytest.approx(-1.0)
    assert box_signed_distance(np.array([4.0, 5.0, 0.0]), (-1, -1, -1), (1, 1, 1)) == pytest.approx(5.0)  # (3, 4, 0)
    pos = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.01, 0.02, 0]])
    np.testing.assert_allclose(speed(pos), [0.0, 0.01 / DT_S, 0.02 / DT_S], atol=1e-4)
    np.testing.assert_allclose(speed(pos, prev_pos=np.array([0.0, 0, -0.03]))[0], 0.03 / DT_S, atol=1e-6)
    s = np.stack([_state_with_can([0, 0, 0, 1], pos=(0.1, 0.2, 0.9 + 0.01 * t), eef=(0.1, 0.2, 1.0 + 0.02 * t))
                  for t in range(3)])
    sig = can_signals(s)
    np.testing.assert_allclose(sig["can_height"], 0.9 + 0.01 * np.arange(3) - TABLE_Z, atol=1e-9)
    np.testing.assert_allclose(sig["eef_speed"][1:], 0.02 / DT_S, atol=1e-5)
    np.testing.assert_allclose(sig["can_speed"][1:], 0.01 / DT_S, atol=1e-5)
    t = torch.tensor(s, requires_grad=True)
    sum(v.sum() for v in can_signals(t, prev=t[0]).values()).backward()
    assert torch.isfinite(t.grad).all()  # the speed's first step from prev is zero: a finite gradient still
