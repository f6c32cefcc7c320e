"""The environment wrapper: determinism and exact save/restore."""

import numpy as np
import pytest

from eval.tasks.can.env import CanEnv


@pytest.fixture(scope="module")
def env():
    e = CanEnv()
    yield e
    e.close()


def test_reset_is_deterministic_in_the_seed(env):
    a = env.reset(11)
    b = env.reset(12)
    c = env.reset(11)
    np.testing.assert_array_equal(a, c)
    assert np.abs(a - b).max() > 1e-3


def test_restore_continues_exactly(env):
    env.reset(5)
    rng = np.random.default_rng(0)
    for _ in range(15):
        env.step(rng.uniform(-1, 1, 7))
    saved = env.get_state()
    actions = rng.uniform(-1, 1, (16, 7))
    first = np.array([env.step(a)[0] for a in actions])
    env.set_state(saved)
    second = np.array([env.step(a)[0] for a in actions])
    # the physics continues bit for bit; only robosuite's cached relative-pose sensor lags one step
    from eval.tasks.can.signals import SLICES

    rel = list(range(37))[SLICES["object"]][7:14]
    keep = [i for i in range(37) if i not in rel]
    np.testing.assert_array_equal(first[:, keep], second[:, keep])
    assert np.abs(first - second).max() < 1e-3


def test_bad_action_is_refused(env):
    env.reset(1)
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.step([0.0] * 6)
    with pytest.raises(ValueError):
        env.step([np.nan] * 7)


def test_a_demonstration_passes_through_every_phase_in_order_and_contact_marks_grasp_and_release(env):
    """A shipped validation demonstration replayed: ``phase_of`` goes free -> approach -> grasp ->
    transport -> release, each for some steps, never back; ``contact`` holds at the grasp and
    the release, not in free space or mid-carry."""
    from pathlib import Path
    from types import SimpleNamespace

    from eval.commands.common import valid_demos
    from eval.tasks.can import TASK

    root = Path(__file__).resolve().parents[4]
    ep = valid_demos(SimpleNamespace(data=str(root / TASK.default_valid_data)), TASK)[0]
    env.reset(int(ep.attrs["seed"]))
    phases, states = [TASK.phase_of(env)], [env.state()]
    for a in ep.actions:
        state, _ = env.step(a)
        phases.append(TASK.phase_of(env))
        states.append(state)
    order = list(TASK.comparison_phases)
    seen = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert seen == order, seen
    contact = TASK.contact(np.array(states))
    by_phase = {p: contact[[i for i, q in enumerate(phases) if q == p]] for p in order}
    assert not by_phase["free"].any() and by_phase["grasp"].all() and by_phase["release"].all()
    assert by_phase["transport"].mean() < 0.5
