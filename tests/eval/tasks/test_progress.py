"""Each task's progress measures the way left to success and ends there: on the shipped
validation demonstrations it is 0 from robosuite's success on, negative before, mostly rising,
and the same in numpy and torch."""

import h5py
import numpy as np
import pytest
import torch

from eval.tasks import get_task


@pytest.mark.parametrize("name", ["can", "lift"])
def test_progress_is_zero_from_success_on_and_negative_before(name):
    task = get_task(name)
    with h5py.File(task.default_valid_data) as f:
        demos = [f["data"][k] for k in sorted(f["data"])]
        for demo in demos:
            obs = demo["obs"]
            states = np.concatenate([obs[key][:] for key, _ in task.state_layout], -1)
            sig = task.signals(states)
            p = task.progress(sig)
            assert np.allclose(p, task.progress({k: torch.as_tensor(v) for k, v in sig.items()}).numpy(), atol=1e-6)
            first = int(np.argmax(demo["rewards"][:] > 0))  # the action after which robosuite counts success
            assert np.all(p[: first + 1] < 0), name  # the states before it
            assert p[first + 1] == 0.0, name
            rises = np.diff(p[: first + 2])
            assert -rises[rises < 0].sum() < 0.25 * (p[first + 1] - p[0]), name  # the way shrinks along the demonstration


def test_progress_gains_nothing_from_moves_that_do_not_lead_to_success():
    """Can: a can held high over the target bin has the lowering ahead of it; a hand hovering
    open at the can has the grasp ahead; past success nothing more is gained."""
    task = get_task("can")
    base = {"can_eef_dist": 0.015, "gripper_width": 0.05, "can_x": 0.2, "can_y": 0.4, "can_height": 0.25}
    row = lambda **kw: {k: np.array([v]) for k, v in {**base, **kw}.items()}  # noqa: E731
    high, low = task.progress(row()), task.progress(row(can_height=0.1))
    assert low > high  # lowering into the bin is progress
    assert task.progress(row(can_height=0.04, can_eef_dist=0.1)) == 0.0  # released in the bin: success
    hovering = task.progress(row(can_x=-0.1, can_y=-0.25, can_height=0.04, gripper_width=0.08))
    holding = task.progress(row(can_x=-0.1, can_y=-0.25, can_height=0.04))
    assert holding - hovering == pytest.approx(0.05)  # the grasp counts GRASP_M
    low_far, low_near = (task.progress(row(can_x=0.0, can_y=y, can_height=0.07)) for y in (-0.2, 0.2))
    assert low_far == low_near  # carried across below the walls' clearance (into a wall): nothing gained
    high_far, high_near = (task.progress(row(can_x=0.0, can_y=y, can_height=0.2)) for y in (-0.2, 0.2))
    assert high_near > high_far > low_far  # lifted clear: the carry counts
    lift = get_task("lift")
    cube = lambda h: {"cube_eef_dist": np.array([0.005]), "gripper_width": np.array([0.042]), "cube_height": np.array([h])}  # noqa: E731
    assert lift.progress(cube(0.05)) == lift.progress(cube(0.15)) == 0.0  # higher than success gains nothing
    assert lift.progress(cube(0.03)) < 0.0
