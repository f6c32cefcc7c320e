"""Checkpoints: one format for the policy and the world model, and clear refusals."""

import pytest
import torch

from diffsim_guide.checkpoint import IncompatibleCheckpoint, load_policy, load_world_model, save
from diffsim_guide.policy import DiffusionPolicy, PolicyConfig
from learned_wm import WorldModel, WorldModelConfig


def _policy(**kw):
    return DiffusionPolicy(PolicyConfig(obs_dim=5, action_dim=3, denoiser="mlp", mlp_hidden=16, mlp_layers=1,
                                        step_embed_dim=8, **kw))


def test_round_trip_keeps_weights_normalizers_and_config(tmp_path):
    p = _policy()
    p.action_normalizer.fit(torch.randn(50, 3))
    save(tmp_path / "p.pt", "diffusion_policy", p)
    q = load_policy(tmp_path / "p.pt")
    assert q.config == p.config
    for (k, a), (_, b) in zip(p.state_dict().items(), q.state_dict().items()):
        assert torch.equal(a, b), k
    assert load_policy(tmp_path / "p.pt", sampler="ddim").config.sampler == "ddim"  # a sampler may differ
    wm = WorldModel(WorldModelConfig(state_dim=4, action_dim=2, hidden=8, layers=1))
    save(tmp_path / "w.pt", "world_model", wm)
    assert load_world_model(tmp_path / "w.pt", state_dim=4).config == wm.config


def test_refuses_another_configuration_naming_the_fields(tmp_path):
    save(tmp_path / "p.pt", "diffusion_policy", _policy())
    with pytest.raises(IncompatibleCheckpoint, match="horizon: expected 8, checkpoint has 16"):
        load_policy(tmp_path / "p.pt", expect={"horizon": 8})
    save(tmp_path / "w.pt", "world_model", WorldModel(WorldModelConfig(state_dim=4, action_dim=2, hidden=8, layers=1)))
    with pytest.raises(IncompatibleCheckpoint, match="state_dim: expected 36, checkpoint has 4"):
        load_world_model(tmp_path / "w.pt", state_dim=36, action_dim=2)


@pytest.mark.parametrize("content, message", [
    (b"", "not a torch checkpoint"),
    (bytes(range(256)) * 4, "not a torch checkpoint"),
    (None, "is a directory"),
    ("world_model", "not a diffusion policy checkpoint \\(kind='world_model'\\)"),
])
def test_refuses_what_is_not_a_policy_checkpoint(tmp_path, content, message):
    path = tmp_path / "p.pt"
    if content is None:
        path.mkdir()
    elif isinstance(content, str):
        torch.save({"kind": content}, path)
    else:
        path.write_bytes(content)
    with pytest.raises(IncompatibleCheckpoint, match=message):
        load_policy(path)
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        load_policy(tmp_path / "missing.pt")
