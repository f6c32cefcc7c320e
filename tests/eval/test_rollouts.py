"""On-policy rollouts as world-model data: seeds, split, filter and the arrays format."""

import numpy as np

import eval.rollouts as rollouts
import eval.runner as runner
from eval.config import EvalConfig
from eval.tasks.robomimic import load_arrays
from eval.tasks.toy import TASK as TOY


class RecordingRunner:
    """Episodes of a known length, failing on odd seeds; states carry the seed for checking."""

    setups = []

    def __init__(self, task, config):
        RecordingRunner.setups.append(config)

    def run(self, method, seed):
        T = 5 + seed % 3
        return {"method": method, "seed": seed, "success": seed % 2 == 0, "window": [1, 3], "max_tilt_deg": 1.0,
                "states": np.full((T, 4), float(seed % 1000)), "actions": np.ones((T, 2))}


def test_collect_writes_aligned_arrays_split_by_seed(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", RecordingRunner)
    setup = EvalConfig(task="toy", policy="p", wm="w", action_noise=0.05)
    s = rollouts.collect(TOY, setup, ["base", "guided-learned"], 10, tmp_path, first=100, valid_fraction=0.2)
    assert RecordingRunner.setups[-1].record and RecordingRunner.setups[-1].action_noise == 0.05
    assert s["episodes"] == 20 and s["train_episodes"] == 16 and s["valid_episodes"] == 4
    z = np.load(tmp_path / "rollouts.npz")
    seeds = {split: set(z[f"{split}_seeds"].tolist()) for split in ("train", "valid")}
    assert not seeds["train"] & seeds["valid"]  # a scene is never in both splits
    assert min(seeds["train"] | seeds["valid"]) == TOY.rollout_seed_base + 100
    obs, act, st = load_arrays(tmp_path / "rollouts.npz", "train")
    assert len(act) == 16 and all(len(a) == len(x) == len(o) for a, x, o in zip(act, st, obs))
    assert obs[0].shape[1] == 0  # no policy observations: world-model data only
    ok = rollouts.collect(TOY, setup, ["base", "guided-learned"], 10, tmp_path, first=100, valid_fraction=0.2, resume=True,
                          successful_only=True)
    assert ok["episodes"] == 10 and ok["success"] == 1.0
    assert (tmp_path / "rollouts_successful.npz").exists()
