"""The Lift task: environment, signals, demonstrator, the simulator against robosuite, and a
few episodes end to end with the shipped checkpoints."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from eval.tasks.lift import TASK
from eval.tasks.lift.demonstrator import ScriptedLifter, sample_params
from eval.tasks.lift.demos import record_demo
from eval.tasks.lift.env import LiftEnv
from eval.tasks.lift.signals import SIGNALS, SLICES, STATE_DIM, lift_signals

ROOT = Path(__file__).resolve().parents[4]


@pytest.fixture(scope="module")
def env():
    e = LiftEnv()
    yield e
    e.close()


def test_reset_is_deterministic_and_restore_continues(env):
    a, b, c = env.reset(11), env.reset(12), env.reset(11)
    np.testing.assert_array_equal(a, c)
    assert np.abs(a - b).max() > 1e-3
    rng = np.random.default_rng(0)
    for _ in range(10):
        env.step(rng.uniform(-1, 1, 7))
    saved, actions = env.get_state(), rng.uniform(-1, 1, (16, 7))
    first = np.array([env.step(x)[0] for x in actions])
    env.set_state(saved)
    second = np.array([env.step(x)[0] for x in actions])
    rel = list(range(STATE_DIM))[SLICES["object"]][7:10]  # robosuite's cached cube-to-eef sensor lags a step
    keep = [i for i in range(STATE_DIM) if i not in rel]
    np.testing.assert_array_equal(first[:, keep], second[:, keep])
    with pytest.raises(ValueError, match="7 finite numbers"):
        env.step([0.0] * 6)


def test_signals_at_rest_and_their_gradient(env):
    s = env.reset(3)
    sig = lift_signals(s)
    assert set(sig) == set(SIGNALS) == {x.name for x in TASK.signal_table}
    assert 0.015 < sig["cube_height"] < 0.03  # the cube's centre, a half size above the table
    assert sig["cube_tilt_deg"] < 1.0 and sig["cube_speed"] < 1e-3
    obj = env.obs()["object"]
    np.testing.assert_allclose(obj[7:10], obj[:3] - env.obs()["robot0_eef_pos"], atol=1e-9)  # robosuite's cube - eef
    x = torch.tensor(np.stack([s, s]), requires_grad=True)
    lift_signals(x)["cube_height"].sum().backward()
    assert x.grad[:, SLICES["object"]][:, 2].tolist() == [1.0, 1.0]
    with pytest.raises(ValueError, match="Lift layout"):
        lift_signals(np.zeros(5))


def test_the_two_modes_lift_differently(env):
    out = {}
    for seed in range(6):
        ep, info = record_demo(env, seed, {"gentle": 0.5, "swing": 0.5})
        assert ep is not None, info
        out.setdefault(info["mode"], []).append(info)
    assert set(out) == {"gentle", "swing"}
    assert max(i["max_tilt_deg"] for i in out["gentle"]) < 2 < 8 < min(i["max_tilt_deg"] for i in out["swing"])
    assert max(i["max_height_m"] for i in out["gentle"]) < 0.1 < min(i["max_height_m"] for i in out["swing"])
    with pytest.raises(ValueError, match="modes are gentle, swing"):
        sample_params(np.random.default_rng(0), {"upright": 1.0})
    assert ScriptedLifter(sample_params(np.random.default_rng(0))).phase == "approach"


def test_the_c_engine_reproduces_env_step(env):
    """check-sim's comparison on states across two demonstrations: the scene's engine against
    robosuite's env.step, to rounding."""
    from eval.fidelity import compare_cases, record_cases

    starts = []
    for seed in (20, 21):
        ep, _ = record_demo(env, seed)
        starts += [(seed, ep.actions[:t]) for t in (0, 30, len(ep.actions) - 20)]
    report = compare_cases(TASK, record_cases(TASK, starts, TASK.prediction_horizon, seed=0, env=env))
    assert report["reproducible"]["within"] == len(starts), report
    assert report["max"]["cube_pos_m"] < 1e-6 and report["max"]["eef_pos_m"] < 1e-6


@pytest.mark.skipif(not (ROOT / TASK.default_policy).exists(), reason="the shipped Lift checkpoints are not here")
def test_a_few_lift_episodes_end_to_end(tmp_path, capsys, monkeypatch):
    from eval.cli import main

    monkeypatch.chdir(ROOT)
    out = tmp_path / "eval"
    rc = main(["eval", "--task", "lift", "--methods", "base", "guided-learned", "--episodes", "2", "--lockstep", "2",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    eps = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    assert sorted((e["method"], e["seed"]) for e in eps) == sorted(
        (m, TASK.eval_seed_base + i) for m in ("base", "guided-learned") for i in range(2))
    assert all(e["success"] for e in eps if e["method"] == "base")
    assert any(c["guided"] for e in eps if e["method"] == "guided-learned" for c in e["chunks"])
    assert "Avg. max tilt (deg)" in (out / "table.md").read_text()


def test_summary_of_episodes_that_never_lifted():
    """An episode without a lifted span stores NaN, read back from JSON as null."""
    from eval.tasks.lift.metrics import summarize

    lifted = {"violation": True, "violation_episode": True, "max_tilt_deg": 12.0, "max_height_m": 0.15, "max_speed": 0.3}
    never = {"violation": False, "violation_episode": False, "max_tilt_deg": None, "max_height_m": None, "max_speed": None}
    s = summarize([lifted, never])
    assert s["never_lifted"] == 1 and s["max_tilt_deg_mean"] == 12.0 and s["violation"] == 0.5
