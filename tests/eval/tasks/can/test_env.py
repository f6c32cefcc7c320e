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
