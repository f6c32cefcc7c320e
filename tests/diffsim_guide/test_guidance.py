"""Guided sampling and the baselines on a toy problem with known dynamics."""


import pytest
import torch

import stl
from diffsim_guide.dynamics import available, make_dynamics
from diffsim_guide.dynamics.learned import LearnedDynamics
from diffsim_guide.guidance import Objective, Sampler
from diffsim_guide.policy import DiffusionPolicy, PolicyConfig
from diffsim_guide.types import Dynamics, EvalConfig, GuidanceConfig
from eval.tasks.toy import TASK as TOY


class Integrator:
    """x_{t+1} = x_t + 0.1 * a_t[0]: robustness is a known smooth function of the actions."""

    name = "integrator"
    horizon = 16
    signals = ("x", "y")
    gradient_in_forward = False

    def __init__(self, poison=False):
        self.poison = poison

    def begin_episode(self, env):
        pass

    def start(self, env):
        return 0.0

    def rollout(self, start, actions):
        x = float(start) + 0.1 * torch.cumsum(actions[..., 0], -1)
        if self.poison:
            x = x * torch.tensor(float("nan"))
        return {"x": x, "y": actions[..., 1]}


@pytest.fixture(scope="module")
def policy():
    torch.manual_seed(0)
    cfg = PolicyConfig(obs_dim=3, action_dim=2, denoiser="mlp", mlp_hidden=32, mlp_layers=1, step_embed_dim=16, sampler="ddim", num_inference_steps=8)
    p = DiffusionPolicy(cfg).eval()
    return p


OBS = torch.zeros(2, 3)


def _rho(formula, start, chunk):
    return float(formula.robustness(Integrator().rollout(start, chunk[None]), bounds="weak")[0])


def test_guidance_raises_robustness(policy):
    phi = stl.parse("F[0,15](x > 0.8) & G(x > -0.05)")  # feasible: x can rise 0.1 a step
    obj = Objective(policy, Integrator(), phi, GuidanceConfig())
    base = Sampler(policy, "base")
    guided = Sampler(policy, "guided", obj, GuidanceConfig(scale=0.5, final_steps=5, final_lr=0.5))
    rb, rg = [], []
    for seed in range(8):
        cb, _ = base.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
        cg, rec = guided.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
        rb.append(_rho(phi, 0.0, cb))
        rg.append(_rho(phi, 0.0, cg))
        assert rec.rho_final == pytest.approx(rg[-1], abs=1e-4)
        assert rec.guided_steps == 8 and rec.guidance_ms > 0
    assert sum(rg) / 8 > sum(rb) / 8 + 0.1
    assert sum(r > 0 for r in rg) > sum(r > 0 for r in rb)


def test_last_k_and_pred_x0_options(policy):
    phi = stl.parse("F[0,15](x > 0.3)")
    for cfg in (GuidanceConfig(last_k=3), GuidanceConfig(last_k=None, target="pred_x0", semantics="exact")):
        s = Sampler(policy, "guided", Objective(policy, Integrator(), phi, cfg), cfg)
        _, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(0))
        assert rec.guided_steps == (3 if cfg.last_k else 8)


def test_sample_and_rank_picks_the_best(policy):
    phi = stl.parse("G(y < 0.2)")
    cfg = GuidanceConfig(rank_samples=10)
    s = Sampler(policy, "rank", Objective(policy, Integrator(), phi, cfg), cfg)
    chunk, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(4))
    draws = policy.sample(OBS, generator=torch.Generator().manual_seed(4), num_samples=10)
    rhos = [_rho(phi, 0.0, d) for d in draws]
    assert _rho(phi, 0.0, chunk) == pytest.approx(max(rhos), abs=1e-6)
    assert rec.rho_final == pytest.approx(max(rhos), abs=1e-5)


def test_nonfinite_gradients_are_counted_and_skipped(policy):
    phi = stl.parse("G(x > 0.5)")
    cfg = GuidanceConfig(final_steps=2)
    s = Sampler(policy, "guided", Objective(policy, Integrator(poison=True), phi, cfg), cfg)
    chunk, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(0))
    assert rec.skipped_nonfinite == 8 + 1  # every guided step; the final ascent stops at its first (it would repeat)
    assert torch.isfinite(chunk).all()
    base, _ = Sampler(policy, "base").sample(OBS, 0.0, torch.Generator().manual_seed(0))
    torch.testing.assert_close(chunk, base)  # nothing reached the actions


def test_records_match_the_returned_chunk(policy):
    # The records reuse each gradient's forward pass; they must equal a fresh evaluation.
    phi = stl.parse("F[0,15](x > 0.8) & G(y < 0.0)")
    for margin in (None, 1.0, -100.0):  # -100: every chunk is above it, so the final ascent stops at once
        cfg = GuidanceConfig(final_steps=3, margin=margin)
        obj = Objective(policy, Integrator(), phi, cfg)
        chunk, rec = Sampler(policy, "guided", obj, cfg).sample(OBS, 0.0, torch.Generator().manual_seed(1))
        a_norm = policy.action_normalizer.normalize(chunk[None])
        assert rec.rho_final == pytest.approx(float(obj(0.0, a_norm, semantics="exact")[0]), abs=1e-5)
        assert rec.guided_steps == policy.config.num_inference_steps
        if margin == -100.0:
            assert rec.rho_denoised == rec.rho_final


def test_formula_checks(policy):
    with pytest.raises(stl.MissingSignalError, match="can_tilt_deg.*known signals: \\['x', 'y'\\]"):
        Objective(policy, Integrator(), stl.parse("G(can_tilt_deg < 5)"), GuidanceConfig())
    with pytest.raises(stl.HorizonError, match="needs 20 steps"):
        Objective(policy, Integrator(), stl.parse("G[0,20](x > 0)"), GuidanceConfig())
    Objective(policy, Integrator(), stl.parse("G[0,20](x > 0)"), GuidanceConfig(truncate=True))
    with pytest.raises(ValueError, match="needs dynamics"):
        Sampler(policy, "guided")


def test_registry_finds_every_backend_and_refuses_unknown_ones(tmp_path):
    assert {"learned", "mujoco", "warp"} <= set(available())
    assert isinstance(Integrator(), Dynamics)
    with pytest.raises(ValueError, match="unknown dynamics 'nope'; available: .*learned"):
        make_dynamics("nope", TOY, EvalConfig(task="toy"))
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        make_dynamics("learned", TOY, EvalConfig(task="toy", wm=str(tmp_path / "none.pt")))
    with pytest.raises(ValueError, match="needs a world model checkpoint"):
        make_dynamics("learned", TOY, EvalConfig(task="toy", wm=None))


def test_learned_backend_returns_named_signals_with_gradients():
    from learned_wm import WorldModel, WorldModelConfig

    torch.manual_seed(0)
    wm = WorldModel(WorldModelConfig(state_dim=4, action_dim=2, hidden=16, layers=1, horizon=16))
    torch.nn.init.normal_(wm.net[-1].weight, std=0.1)  # the last layer starts at zero: give it a response
    d = LearnedDynamics(wm, TOY)
    assert isinstance(d, Dynamics) and d.signals == tuple(s.name for s in TOY.signal_table)
    a = torch.randn(4, 16, 2, requires_grad=True)
    sig = d.rollout(torch.zeros(4), a)
    assert sig["hand_x"].shape == (4, 16)
    sig["hand_x"].sum().backward()
    assert a.grad.abs().sum() > 0 and torch.isfinite(a.grad).all()


def test_frozen_dims_and_margin(policy):
    phi = stl.parse("F[0,15](x > 0.8) & G(y < 0.0)")
    cfg = GuidanceConfig(frozen_dims=(1,))
    obj = Objective(policy, Integrator(), phi, cfg)
    a = torch.randn(3, 16, 2)
    g, _, _ = obj.grad(0.0, a)
    assert torch.all(g[..., 1] == 0) and torch.any(g[..., 0] != 0)
    easy = stl.parse("G(x > -100)")
    cfg = GuidanceConfig(margin=1.0)
    g, J, _ = Objective(policy, Integrator(), easy, cfg).grad(0.0, a)
    assert torch.all(J > 1.0) and torch.all(g == 0)  # satisfied by more than the margin: left alone
