"""The diffusion policy: shapes, schedulers against diffusers, training."""

import numpy as np
import pytest
import torch

from diffsim_guide.checkpoint import load_policy
from diffsim_guide.policy import PolicyConfig
from diffsim_guide.policy.diffusion import make_scheduler, step_mean_std
from diffsim_guide.policy.networks import ConditionalUnet1D, MLPDenoiser
from diffsim_guide.policy.train import TrainConfig, chunk_windows, train_policy


def small(**kw):
    return PolicyConfig(obs_dim=5, action_dim=3, down_dims=(16, 32), n_groups=4, step_embed_dim=16, mlp_hidden=64, mlp_layers=2, **kw)


@pytest.mark.parametrize("net", ["unet", "mlp"])
def test_denoiser_shapes(net):
    x = torch.randn(4, 16, 7)
    cond = torch.randn(4, 46)
    m = ConditionalUnet1D(7, 46, (16, 32, 64), 16, 5, 4) if net == "unet" else MLPDenoiser(7, 16, 46, 64, 2, 16)
    assert m(x, torch.tensor([3, 5, 7, 9]), cond).shape == (4, 16, 7)
    assert m(x, 5, cond).shape == (4, 16, 7)


@pytest.mark.parametrize("kind, steps", [("ddpm", None), ("ddim", 16), ("ddim", 10)])
def test_reverse_step_matches_diffusers(kind, steps):
    cfg = PolicyConfig(obs_dim=23, action_dim=7)
    sched = make_scheduler(cfg, kind, steps)
    torch.manual_seed(0)
    for k in sched.timesteps.tolist()[::7] + [int(sched.timesteps[-1])]:
        x = torch.randn(2, 16, 7)
        eps = torch.randn(2, 16, 7)
        mean, std, x0 = step_mean_std(sched, eps, k, x)
        if kind == "ddpm":
            # diffusers adds std * noise drawn from its generator; reproduce with the same draw
            g = torch.Generator().manual_seed(k)
            ref = sched.step(eps, k, x, generator=g).prev_sample
            g = torch.Generator().manual_seed(k)
            ours = mean + std * torch.randn(x.shape, generator=g) if k > 0 else mean
        else:
            ref = sched.step(eps, k, x, eta=0.0).prev_sample
            ours = mean
        torch.testing.assert_close(ours, ref, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(x0, sched.step(eps, k, x, **({"eta": 0.0} if kind == "ddim" else {})).pred_original_sample, rtol=1e-5, atol=1e-5)


def _toy_episodes(n=6, T=40, seed=0):
    rng = np.random.default_rng(seed)
    obs, act = [], []
    for _ in range(n):
        o = rng.normal(size=(T, 5)).cumsum(0) * 0.1
        obs.append(o)
        act.append(np.tanh(o[:, :3] + 0.1 * rng.normal(size=(T, 3))))
    return obs, act


def test_windows_pad_like_diffusion_policy():
    obs = [np.arange(5, dtype=float)[:, None]]
    act = [np.arange(5, dtype=float)[:, None]]
    O, A = chunk_windows(obs, act, 2, 4)
    assert O.shape == (5, 2, 1) and A.shape == (5, 4, 1)
    assert O[0, :, 0].tolist() == [0, 0] and O[3, :, 0].tolist() == [2, 3]
    assert A[3, :, 0].tolist() == [3, 4, 4, 4]


def test_tiny_training_lowers_loss_and_round_trips(tmp_path):
    obs, act = _toy_episodes()
    cfg = small()
    rep = train_policy(obs, act, obs[:1], act[:1], tmp_path / "p.pt", cfg, TrainConfig(steps=300, batch_size=64, lr=1e-3, warmup_steps=10, eval_every=100, device="cpu"))
    hist = __import__("json").loads((tmp_path / "p.train.json").read_text())["history"]
    assert hist["loss"][-1] < 0.6 * hist["loss"][0]
    assert (tmp_path / "p.loss.png").exists()
    p = load_policy(tmp_path / "p.pt", expect=cfg)
    o = torch.as_tensor(np.stack([obs[0][0], obs[0][1]]), dtype=torch.float32)
    a1 = p.sample(o, generator=torch.Generator().manual_seed(3))
    a2 = p.sample(o, generator=torch.Generator().manual_seed(3))
    assert a1.shape == (1, 16, 3) and torch.equal(a1, a2)  # same seed, same chunk
    assert p.sample(o, num_samples=5, sampler="ddpm").shape == (5, 16, 3)
    assert rep["steps"] == 300


def test_resume_continues(tmp_path):
    """--resume restores the weights, the EMA and the optimizer, not only the step count: resumed
    with nothing left to train it writes the same EMA weights, and more steps continue AdamW's
    own count and moments."""
    import torch

    obs, act = _toy_episodes()
    tc = TrainConfig(steps=100, batch_size=32, warmup_steps=10, eval_every=50, device="cpu")
    train_policy(obs, act, [], [], tmp_path / "p.pt", small(), tc)
    first = torch.load(tmp_path / "p.pt", weights_only=True)["state_dict"]
    before = torch.load(tmp_path / "p.last.pt", weights_only=True)
    train_policy(obs, act, [], [], tmp_path / "p.pt", small(), tc, resume=True)  # nothing left to train
    again = torch.load(tmp_path / "p.pt", weights_only=True)["state_dict"]
    assert all(torch.equal(first[k], again[k]) for k in first)  # the EMA restored, not rebuilt
    tc.steps = 120
    rep = train_policy(obs, act, [], [], tmp_path / "p.pt", small(), tc, resume=True)
    after = torch.load(tmp_path / "p.last.pt", weights_only=True)
    assert rep["steps"] == 120
    state0, state1 = before["opt"]["state"][0], after["opt"]["state"][0]
    assert float(state1["step"]) == float(state0["step"]) + 20  # AdamW continued, not restarted at 1
    changed = [k for k in before["policy"] if not torch.equal(before["policy"][k], after["policy"][k])]
    assert changed  # the weights went on from the restored ones


def test_resume_with_other_settings_is_refused(tmp_path):
    """--resume continues only the run it started: a new learning rate, batch size or model is
    refused before any step, naming the field; more steps are allowed; a state that records no
    configuration is refused."""
    import dataclasses

    import torch

    obs, act = _toy_episodes()
    tc = TrainConfig(steps=40, batch_size=32, warmup_steps=10, eval_every=50, device="cpu")
    train_policy(obs, act, [], [], tmp_path / "p.pt", small(), tc)
    for changed, field in ((dataclasses.replace(tc, lr=1e-3), "train.lr"),
                           (dataclasses.replace(tc, batch_size=16), "train.batch_size")):
        with pytest.raises(ValueError, match=f"{field}: .* there, .* now"):
            train_policy(obs, act, [], [], tmp_path / "p.pt", small(), changed, resume=True)
    bigger = dataclasses.replace(small(), down_dims=(16, 64))
    with pytest.raises(ValueError, match="policy.down_dims"):
        train_policy(obs, act, [], [], tmp_path / "p.pt", bigger, tc, resume=True)
    assert train_policy(obs, act, [], [], tmp_path / "p.pt", small(), dataclasses.replace(tc, steps=50),
                        resume=True)["steps"] == 50
    st = torch.load(tmp_path / "p.last.pt", weights_only=True)
    del st["run"]
    torch.save(st, tmp_path / "p.last.pt")
    with pytest.raises(ValueError, match="records no configuration"):
        train_policy(obs, act, [], [], tmp_path / "p.pt", small(), tc, resume=True)
