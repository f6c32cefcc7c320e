"""Datasets in robomimic's layout: round trip, a robomimic-style file, replay of a demo."""

import json

import h5py
import numpy as np
import pytest

from eval.tasks.can.demos import DemoNoise, record_demo
from eval.tasks.can.env import CanEnv
from eval.tasks.can.signals import STATE_LAYOUT
from eval.tasks.robomimic import export_arrays, load_arrays, read_dataset, write_dataset


@pytest.fixture(scope="module")
def env():
    e = CanEnv()
    yield e
    e.close()


@pytest.fixture(scope="module")
def demos(env):
    out = []
    for seed in (3, 4):
        ep, info = record_demo(env, seed)
        assert ep is not None, info
        out.append(ep)
    return out


def test_round_trip(tmp_path, env, demos):
    path = tmp_path / "d.hdf5"
    write_dataset(path, demos, env.env_args(), valid_fraction=0.5)
    with h5py.File(path) as f:  # robomimic's layout
        assert f["data"].attrs["total"] == sum(d.num_samples for d in demos)
        assert json.loads(f["data"].attrs["env_args"])["env_name"] == "PickPlaceCan"
        g = f["data/demo_0"]
        assert g.attrs["num_samples"] == demos[0].num_samples and "<mujoco" in g.attrs["model_file"]
        assert {"actions", "states", "rewards", "dones", "obs"} <= set(g)
        assert len(f["mask/train"]) == 1 and len(f["mask/valid"]) == 1
    back, env_args = read_dataset(path, STATE_LAYOUT)
    assert len(back) == 2
    for a, b in zip(demos, back):
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.states, b.states)
        for k, _ in STATE_LAYOUT:
            np.testing.assert_allclose(a.obs[k], b.obs[k], rtol=1e-6, atol=1e-6)  # obs stored as float32
        assert b.attrs["mode"] == a.attrs["mode"]
    assert len(read_dataset(path, STATE_LAYOUT, split="valid")[0]) == 1
    npz = tmp_path / "d.npz"
    export_arrays(path, npz, ("object", "robot0_eef_pos"), STATE_LAYOUT)
    o, a, s = load_arrays(npz, "train")
    assert o[0].shape[1] == 17 and s[0].shape[1] == 37 and len(a[0]) == len(o[0])


def test_reads_a_robomimic_low_dim_file(tmp_path, demos):
    """A file in exactly robomimic's Can low-dim layout (extra keys, no attributes of ours)."""
    path = tmp_path / "robomimic.hdf5"
    with h5py.File(path, "w") as f:
        data = f.create_group("data")
        data.attrs["total"] = demos[0].num_samples
        data.attrs["env_args"] = json.dumps({"env_name": "PickPlaceCan", "type": 1, "env_kwargs": {}})
        g = data.create_group("demo_0")
        g.attrs["num_samples"] = demos[0].num_samples
        g.attrs["model_file"] = "<mujoco/>"
        for k in ("actions", "states", "rewards", "dones"):
            g.create_dataset(k, data=getattr(demos[0], k))
        for k, v in demos[0].obs.items():
            g.create_dataset(f"obs/{k}", data=v)
            g.create_dataset(f"next_obs/{k}", data=v)
        g.create_dataset("obs/robot0_gripper_qvel", data=np.zeros((demos[0].num_samples, 2)))
        f.create_dataset("mask/train", data=np.array([b"demo_0"]))
    eps, env_args = read_dataset(path, STATE_LAYOUT, split="train")
    assert env_args["env_name"] == "PickPlaceCan"
    assert eps[0].state_vectors(STATE_LAYOUT).shape == (demos[0].num_samples, 37)


def test_missing_keys_are_named(tmp_path, demos):
    path = tmp_path / "bad.hdf5"
    with h5py.File(path, "w") as f:
        g = f.create_group("data/demo_0")
        g.create_dataset("actions", data=np.zeros((3, 7)))
        g.create_dataset("states", data=np.zeros((3, 5)))
        g.create_dataset("obs/object", data=np.zeros((3, 14)))
    with pytest.raises(ValueError, match="lacks observation keys .*robot0_eef_pos"):
        read_dataset(path, STATE_LAYOUT)
    with pytest.raises(FileNotFoundError):
        read_dataset(tmp_path / "nope.hdf5", STATE_LAYOUT)


def test_replaying_actions_reproduces_the_recorded_states(env, demos):
    """From the demo's first state (its seed's reset), the recorded actions give the recorded
    states to float32 precision (the observations are stored as float32)."""
    ep = demos[0]
    env.reset(ep.attrs["seed"])
    np.testing.assert_allclose(env.flat_sim_state(), ep.states[0], atol=0)
    recorded = ep.state_vectors(STATE_LAYOUT)
    worst = 0.0
    for t, a in enumerate(ep.actions[:-1]):
        s, _ = env.step(a)
        worst = max(worst, float(np.abs(s - recorded[t + 1]).max()))
        np.testing.assert_allclose(env.flat_sim_state(), ep.states[t + 1], atol=1e-12)
    assert worst < 1e-5, worst


def test_noise_offsets_are_held_and_scaled_per_phase():
    noise = DemoNoise(pos=0.2, hold=8, gap=24)
    off = noise.offsets(np.random.default_rng(0), 200)
    assert off.shape == (200, 6)
    on = np.abs(off).sum(1) > 0
    starts = np.flatnonzero(np.diff(on.astype(int)) == 1) + 1
    assert len(starts) >= 5 and np.all(np.diff(starts) == 32)  # one draw every hold + gap steps
    for s in starts[:-1]:
        np.testing.assert_array_equal(off[s:s + 8], np.repeat(off[s:s + 1], 8, 0))  # held for one chunk
        assert not on[s + 8:s + 32].any()  # then the clean recovery
    assert np.all(off[:, 3:] == 0)  # rot=0: no rotation noise
    a = np.array([0.1, -0.2, 0.3, 0.0, 0.0, 0.0, 1.0])
    o = off[starts[0]]
    np.testing.assert_allclose(noise.apply(a, o, "approach")[:3], np.clip(a[:3] + o[:3], -1, 1))
    d = noise.apply(a, o, "descend")
    assert d[2] == a[2] and np.allclose(d[:2], a[:2] + 0.25 * o[:2])  # horizontal only, quarter size
    np.testing.assert_array_equal(noise.apply(a, o, "carry"), a)  # the grasped can is not swung
    assert noise.apply(a, np.full(6, 5.0), "approach")[6] == 1.0  # gripper untouched, arm clipped
    with pytest.raises(ValueError, match="non-negative"):
        DemoNoise(pos=-0.1)


def test_noisy_demo_keeps_the_expert_labels(tmp_path, env):
    """DART: the executed (perturbed) actions reproduce the states, the expert's labels are
    stored beside them, and the arrays give each kind to whom asks for it."""
    ep, info = record_demo(env, 3, noise=DemoNoise(pos=0.2))
    assert ep is not None, info
    assert ep.expert_actions is not None and ep.expert_actions.shape == ep.actions.shape
    assert np.abs(ep.actions[:, :3] - ep.expert_actions[:, :3]).max() > 0.05
    np.testing.assert_array_equal(ep.actions[:, 6], ep.expert_actions[:, 6])
    path = tmp_path / "dart.hdf5"
    write_dataset(path, [ep, ep], env.env_args(), valid_fraction=0.5)
    back = read_dataset(path, STATE_LAYOUT)[0][0]
    np.testing.assert_array_equal(back.expert_actions, ep.expert_actions)
    npz = tmp_path / "dart.npz"
    export_arrays(path, npz, ("object",), STATE_LAYOUT)
    _, executed, _ = load_arrays(npz, "train")
    _, labels, _ = load_arrays(npz, "train", actions="expert")
    np.testing.assert_allclose(executed[0], ep.actions, atol=1e-6)
    np.testing.assert_allclose(labels[0], ep.expert_actions, atol=1e-6)
    env.reset(ep.attrs["seed"])
    for a in ep.actions[:40]:
        env.step(a)
    np.testing.assert_allclose(env.flat_sim_state(), ep.states[40], atol=1e-12)
    with pytest.raises(ValueError, match="actions must be one of"):
        load_arrays(npz, "train", actions="clean")


def test_policy_windows_skip_perturbed_futures():
    """A window is kept only if its 16 executed steps were all clean (the label chunk then is
    the expert's own recovery, not a reaction to noise the policy cannot foresee)."""
    from diffsim_guide.policy.train import chunk_windows

    T = 40
    act = np.arange(T, dtype=float)[:, None].repeat(7, 1)
    clean = np.ones(T, bool)
    clean[10:14] = False
    O, A = chunk_windows([np.zeros((T, 3))], [act], 2, 16, [clean])
    starts = A[:, 0, 0].numpy().astype(int)
    assert sorted(starts) == list(range(14, T))  # every window from 0 to 13 reaches into steps 10-13


def test_the_shipped_validation_demonstrations_start_check_sim_on_a_clean_clone(monkeypatch, tmp_path):
    """Without data/can_multimodal.hdf5, check-sim and compare-gradients start from the shipped
    validation demonstrations: 20 episodes with seeds, actions and every observation key."""
    from types import SimpleNamespace

    from eval.commands.common import valid_demos
    from eval.tasks.can import TASK

    monkeypatch.chdir(tmp_path)  # no data/ here ...
    (tmp_path / "data").mkdir()
    import shutil
    from pathlib import Path

    shutil.copy(Path(__file__).resolve().parents[4] / TASK.default_valid_data, tmp_path / TASK.default_valid_data)
    eps = valid_demos(SimpleNamespace(data=None), TASK)  # ... but the shipped file
    assert len(eps) == 20 and all(int(e.attrs["seed"]) >= 0 and len(e.actions) == e.num_samples for e in eps)
    assert set(TASK.obs_keys) <= set(eps[0].obs)
