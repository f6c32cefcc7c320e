"""Guided sampling and the baselines on a toy problem with known dynamics."""

import math

import pytest
import torch

import stl
from diffsim_guide.dynamics import available, make_dynamics
from diffsim_guide.dynamics.learned import LearnedDynamics
from diffsim_guide.guidance import Objective, Request, Sampler, keeps_task
from diffsim_guide.policy import DiffusionPolicy, PolicyConfig
from diffsim_guide.types import Dynamics, GuidanceConfig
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
        x0 = torch.tensor(start, dtype=actions.dtype)[:, None] if isinstance(start, list) else float(start)
        x = x0 + 0.1 * torch.cumsum(actions[..., 0], -1)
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


def test_the_sample_target_guides_through_the_noisy_chunk(policy):
    """``target="sample"`` (the paper's form) takes the gradient at the noisy chunk a^k, not at
    the predicted clean one: other chunks than ``pred_x0``'s, which still raise the robustness
    over the base policy's on the same seeds (denoising guidance only: no final ascent)."""
    phi = stl.parse("F[0,15](x > 0.8) & G(x > -0.05)")
    chunks, rhos = {}, {}
    for target in ("sample", "pred_x0"):
        cfg = GuidanceConfig(scale=0.5, final_steps=0, target=target, margin=None, decline=False)
        s = Sampler(policy, "guided", Objective(policy, Integrator(), phi, cfg), cfg)
        out = [s.sample(OBS, 0.0, torch.Generator().manual_seed(seed)) for seed in range(8)]
        assert all(rec.guided_steps == 8 for _, rec in out)
        chunks[target] = torch.stack([c for c, _ in out])
        rhos[target] = [_rho(phi, 0.0, c) for c, _ in out]
    base = [_rho(phi, 0.0, Sampler(policy, "base").sample(OBS, 0.0, torch.Generator().manual_seed(seed))[0])
            for seed in range(8)]
    assert (chunks["sample"] - chunks["pred_x0"]).abs().max() > 1e-3
    assert sum(rhos["sample"]) / 8 > sum(base) / 8 + 0.1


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


def test_final_keep_best_returns_the_ascents_best_chunk(policy):
    """Steps far too long for a narrow band overshoot it: the last iterate can predict worse than
    the denoised chunk; with ``final_keep_best`` the returned chunk is the best iterate's."""
    phi = stl.parse("G(x < 0.05) & G(x > -0.05)")
    overshot = 0
    for seed in range(6):
        recs = {}
        for keep in (False, True):
            cfg = GuidanceConfig(final_steps=4, final_lr=3.0, margin=None, decline=False, last_k=1, final_keep_best=keep)
            obj = Objective(policy, Integrator(), phi, cfg)
            chunk, recs[keep] = Sampler(policy, "guided", obj, cfg).sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            fresh = float(obj(0.0, policy.action_normalizer.normalize(chunk[None]), semantics="exact")[0])
            assert recs[keep].rho_final == pytest.approx(fresh, abs=1e-5)
        assert recs[True].rho_denoised == recs[False].rho_denoised  # the same chunk before the ascent
        assert recs[True].rho_final >= recs[True].rho_denoised
        assert recs[True].rho_final >= recs[False].rho_final - 1e-6
        overshot += recs[False].rho_final < recs[False].rho_denoised
    assert overshot > 0  # the case the option is for happened


def test_formula_checks(policy):
    with pytest.raises(stl.MissingSignalError, match="can_tilt_deg.*known signals: \\['x', 'y'\\]"):
        Objective(policy, Integrator(), stl.parse("G(can_tilt_deg < 5)"), GuidanceConfig())
    with pytest.raises(stl.HorizonError, match="needs 20 steps"):
        Objective(policy, Integrator(), stl.parse("G[0,20](x > 0)"), GuidanceConfig())
    Objective(policy, Integrator(), stl.parse("G[0,20](x > 0)"), GuidanceConfig(truncate=True))
    for open_ended in ("F(x > 0)", "G(y < 1 -> F(x > 0))", "(y < 1) U (x > 0)"):  # no deadline: not in a chunk
        with pytest.raises(stl.HorizonError, match="has no deadline"):
            Objective(policy, Integrator(), stl.parse(open_ended), GuidanceConfig())
        Objective(policy, Integrator(), stl.parse(open_ended), GuidanceConfig(anchor="episode"))
    Objective(policy, Integrator(), stl.parse("G(x > 0) & F[0,10](y > 0)"), GuidanceConfig())
    with pytest.raises(ValueError, match="needs dynamics"):
        Sampler(policy, "guided")


def test_registry_finds_every_backend_and_refuses_unknown_ones(tmp_path):
    assert {"learned", "mujoco", "warp"} <= set(available())
    assert isinstance(Integrator(), Dynamics)
    with pytest.raises(ValueError, match="unknown dynamics 'nope'; available: .*learned"):
        make_dynamics("nope", TOY)
    with pytest.raises(FileNotFoundError, match="no checkpoint at"):
        make_dynamics("learned", TOY, wm=str(tmp_path / "none.pt"))
    with pytest.raises(ValueError, match="needs a world model checkpoint"):
        make_dynamics("learned", TOY, wm=None)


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
    g, _, _, _ = obj.grad(0.0, a)
    assert torch.all(g[..., 1] == 0) and torch.any(g[..., 0] != 0)
    easy = stl.parse("G(x > -100)")
    cfg = GuidanceConfig(margin=1.0)
    g, J, _, _ = Objective(policy, Integrator(), easy, cfg).grad(0.0, a)
    assert torch.all(J > 1.0) and torch.all(g == 0)  # satisfied by more than the margin: left alone


class Scaled(Integrator):
    """The integrator's x and a copy in other units, ``xc = c * x``."""

    signals = ("x", "y", "xc")

    def __init__(self, c):
        super().__init__()
        self.c = c

    def rollout(self, start, actions):
        out = super().rollout(start, actions)
        return {**out, "xc": self.c * out["x"]}


@pytest.mark.parametrize("c", [1000.0, 1e-3])
def test_the_same_wish_in_other_units_gives_the_same_chunk(policy, c):
    """x > 0.8 over x of scale 0.1, and xc > 0.8 c over xc = c x of scale 0.1 c: one wish,
    one guided chunk. Without normalization the units change the chunk."""
    dyn = Scaled(c)
    scales = {"x": 0.1, "xc": 0.1 * c, "y": 1.0}
    chunks = {}
    for normalize in (True, False):
        cfg = GuidanceConfig(normalize=normalize, unit_step=normalize, margin=0.2 if normalize else None)
        for name, text in (("x", "F[0,15](x > 0.8)"), ("xc", f"F[0,15](xc > {0.8 * c!r})")):
            s = Sampler(policy, "guided", Objective(policy, dyn, stl.parse(text), cfg, scales), cfg)
            chunks[normalize, name] = s.sample(OBS, 0.0, torch.Generator().manual_seed(3))[0]
    assert torch.allclose(chunks[True, "x"], chunks[True, "xc"], atol=1e-4)
    assert not torch.allclose(chunks[False, "x"], chunks[False, "xc"], atol=1e-2)


def test_branch_at_carries_the_policys_own_chunk(policy):
    """With branch_at, row 0 is the plain call's sample and row 1 the unguided sample from the
    same noise (what base draws with the same generator)."""
    plain = policy.sample(OBS, generator=torch.Generator().manual_seed(5))
    both = policy.sample(OBS, generator=torch.Generator().manual_seed(5), branch_at=4)
    assert both.shape[0] == 2
    assert torch.allclose(both[0], plain[0], atol=1e-6) and torch.allclose(both[1], plain[0], atol=1e-6)
    def push(info):  # guide from the branch on, the first row only
        if info.index < 4:
            return None
        assert info.mean.shape[0] == 2
        return torch.cat([torch.ones_like(info.mean[:1]), torch.zeros_like(info.mean[1:])])

    guided = policy.sample(OBS, generator=torch.Generator().manual_seed(5), branch_at=4, guide=push)
    assert torch.allclose(guided[1], plain[0], atol=1e-6) and not torch.allclose(guided[0], plain[0], atol=1e-2)


def test_decline_executes_the_policys_chunk_where_guidance_does_not_help(policy):
    """A backend whose gradient points the wrong way (it predicts -x): guidance lowers the true
    robustness, so every guided chunk is declined and the policy's own is executed."""

    class Wrong(Integrator):
        def rollout(self, start, actions):
            out = super().rollout(start, actions)
            return {**out, "x": out["x"].detach() * 2 - out["x"]}  # the value of x, the gradient of -x

    phi = stl.parse("F[0,15](x > 0.8)")
    base = Sampler(policy, "base")
    for decline in (True, False):
        cfg = GuidanceConfig(decline=decline, margin=None)
        s = Sampler(policy, "guided", Objective(policy, Wrong(), phi, cfg, {"x": 0.1}), cfg)
        for seed in range(3):
            own, _ = base.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            chunk, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            if decline:
                assert rec.declined and torch.allclose(chunk, own, atol=1e-6)
                assert rec.rho_final == rec.rho_first
            else:
                assert not rec.declined and _rho(phi, 0.0, chunk) < _rho(phi, 0.0, own)


def test_decline_for_progress_keeps_the_policys_chunk_where_the_wish_stalls_the_task(policy):
    """The task's progress is x (higher further) and the wish drives x down: a guided chunk
    that beats the policy's own on the formula but predicts more than ``progress_tol`` less
    progress is declined for progress; without the comparison, or with a tolerance wider
    than the loss, it is executed."""
    phi = stl.parse("F[0,15](x < -0.8)")
    base = Sampler(policy, "base")
    progress = lambda sig: sig["x"]  # noqa: E731
    for tol, declined in ((0.0, True), (None, False), (100.0, False)):
        cfg = GuidanceConfig(margin=None, progress_tol=tol, progress_keep=1.0)
        s = Sampler(policy, "guided", Objective(policy, Integrator(), phi, cfg, {"x": 0.1}, progress), cfg)
        for seed in range(3):
            own, _ = base.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            chunk, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            assert rec.declined is declined and rec.declined_progress is declined
            if declined:
                assert torch.allclose(chunk, own, atol=1e-6)
                assert rec.progress_guided < rec.progress_own
            else:
                assert _rho(phi, 0.0, chunk) > _rho(phi, 0.0, own)
                if tol is not None:
                    x_end = float(Integrator().rollout(0.0, chunk[None])["x"][0, -1])
                    assert rec.progress_guided == pytest.approx(x_end, abs=1e-5)


def test_progress_keep_lets_a_wish_slow_the_task_by_that_share(policy):
    """The rule: a guided chunk that predicts better is declined for progress exactly where its
    progress at the prediction's end falls below the policy's own, less ``progress_tol``, less
    the share ``1 - progress_keep`` of what the policy's own chunk makes over its prediction."""
    phi = stl.parse("F[0,15](x < -0.8)")
    base = Sampler(policy, "base")
    progress = lambda sig: sig["x"]  # noqa: E731
    decisions = {}
    for keep in (1.0, 0.5, 0.0):
        cfg = GuidanceConfig(margin=None, progress_tol=0.0, progress_keep=keep)
        s = Sampler(policy, "guided", Objective(policy, Integrator(), phi, cfg, {"x": 0.1}, progress), cfg)
        for seed in range(6):
            own, _ = base.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            _, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            x = Integrator().rollout(0.0, own[None])["x"][0]
            made = max(0.0, float(x[-1] - x[0]))
            assert rec.progress_own == pytest.approx(float(x[-1]), abs=1e-5)
            assert rec.declined_progress == (rec.progress_guided < rec.progress_own - (1.0 - keep) * made)
            decisions[keep, seed] = rec.declined_progress
    assert any(decisions[1.0, s] for s in range(6))
    assert all(decisions[1.0, s] >= decisions[0.5, s] >= decisions[0.0, s] for s in range(6))  # a lower share declines less


def test_keeps_task_the_rule_and_the_budget():
    """keeps_task by hand: progress is minus the way left (0 at success). The rule compares the
    ends; the budget keeps a candidate that falls short where its pace over the prediction
    (metres a step) covers the way left within the share of the steps left after it."""
    H = 5
    ref = torch.tensor([[-1.0, -0.9, -0.8, -0.7, -0.6]])  # 0.1 a step
    slow = torch.tensor([[-1.0, -0.99, -0.98, -0.97, -0.96]])  # 0.01 a step: 0.96 m left, 96 steps at that pace
    stall = torch.full((1, H), -1.0)
    done = torch.tensor([[-0.1, -0.05, 0.0, 0.0, 0.0]])
    cfg = GuidanceConfig(progress_tol=0.02, progress_keep=0.5)
    assert keeps_task(cfg, torch.cat([ref, slow, stall, done]), ref)[0].tolist() == [True, False, False, True]
    budget = GuidanceConfig(progress_tol=0.02, progress_keep=0.5, progress_budget=0.5)
    for steps_left, slow_kept in ((5 + 2 * 96, True), (5 + 2 * 96 - 2, False)):
        left = torch.full((4,), steps_left)
        keeps, budgeted = keeps_task(budget, torch.cat([ref, slow, stall, done]), ref, left)
        assert keeps.tolist() == [True, slow_kept, False, True]  # a stall has no pace: never kept by the budget
        assert budgeted.tolist() == [False, slow_kept, False, False]  # kept by the budget alone
    assert keeps_task(budget, slow, ref)[0].tolist() == [False]  # no steps left known: the rule alone


def test_a_chunk_that_waits_where_the_policy_would_finish_is_a_stall():
    """Near the end the policy's own chunk gains less than the tolerance: a candidate that gains
    nothing is within it, but it is a stall (it would wait there for ever) and is declined; one
    that gains a little is not; without the stall test (None) the tolerance alone keeps both."""
    ref = torch.tensor([[-0.02, -0.015, -0.01, -0.005, 0.0]])  # the policy's own finishes
    wait = torch.full((1, 5), -0.02)
    creep = torch.tensor([[-0.02, -0.018, -0.016, -0.014, -0.012]])  # gains 8 mm
    at_goal = torch.zeros(1, 5)
    cfg = GuidanceConfig(progress_tol=0.02, progress_keep=0.5)
    assert keeps_task(cfg, torch.cat([wait, creep, at_goal]), ref)[0].tolist() == [False, True, True]
    old = GuidanceConfig(progress_tol=0.02, progress_keep=0.5, progress_stall=None)
    assert keeps_task(old, torch.cat([wait, creep, at_goal]), ref)[0].tolist() == [True, True, True]
    idle_ref = torch.full((1, 5), -0.5)  # the policy's own waits too (gains nothing): waiting is no stall
    assert keeps_task(cfg, wait - 0.48, idle_ref)[0].tolist() == [True]


def test_the_budget_lets_a_slow_wish_run_while_there_is_time(policy):
    """A wish that slows the task is declined by the rule; with a budget it runs while, at its
    predicted pace, the way left fits the steps left, and the record says it ran on the budget;
    with no room after the prediction the rule decides again. (The progress here gains 1 cm a
    step whatever the chunk, and x a tenth of that: every chunk has a pace, the wish lowers x.)"""
    phi = stl.parse("G(x < 0.1)")
    progress = lambda sig: 0.01 * torch.arange(sig["x"].shape[-1]) + 0.1 * sig["x"] - 2.0  # noqa: E731
    out = {}
    for budget, steps_left in ((None, 10_000), (1.0, 10_000), (1.0, 17)):
        cfg = GuidanceConfig(margin=None, progress_tol=0.0, progress_keep=1.0, progress_budget=budget)
        s = Sampler(policy, "guided", Objective(policy, Integrator(), phi, cfg, {"x": 0.1}, progress), cfg)
        out[budget, steps_left] = [
            s.sample_many([Request(OBS, torch.Generator().manual_seed(seed), 0.0, steps_left=steps_left)])[0][1]
            for seed in range(6)]
    short = [r.declined_progress for r in out[None, 10_000]]
    assert any(short)  # the rule alone declines some
    budgeted = [r.budgeted for r in out[1.0, 10_000]]
    assert budgeted == short  # the budget keeps exactly those (each has a pace, and the time)
    assert not any(r.declined_progress for r in out[1.0, 10_000])
    assert all(r.progress_guided < r.progress_own for r, b in zip(out[1.0, 10_000], budgeted) if b)
    # one step left after the prediction: no room, the rule's decisions again
    assert [r.declined_progress for r in out[1.0, 17]] == short and not any(r.budgeted for r in out[1.0, 17])


def test_rank_keeps_task_ranks_only_draws_that_keep_the_rule(policy):
    """rank_keeps_task: the best draw among those whose predicted progress keeps the rule against
    the first draw; without it, the best of all (the paper's baseline)."""
    phi = stl.parse("G(x < -0.3)")  # the wish: x low; progress: x high
    progress = lambda sig: sig["x"]  # noqa: E731
    N = 10
    seen_refusal = False
    for seed in range(4):
        draws = policy.sample(OBS, generator=torch.Generator().manual_seed(seed), num_samples=N)
        x = torch.stack([Integrator().rollout(0.0, d[None])["x"][0] for d in draws])
        rhos = torch.tensor([_rho(phi, 0.0, d) for d in draws])
        made = (x[0, -1] - x[0, 0]).clamp(min=0.0)
        ok = x[:, -1] >= x[0, -1] - 0.01 - 0.5 * made
        ok[0] = True
        for protect in (False, True):
            cfg = GuidanceConfig(rank_samples=N, progress_tol=0.01, progress_keep=0.5, rank_keeps_task=protect)
            s = Sampler(policy, "rank", Objective(policy, Integrator(), phi, cfg, progress=progress), cfg)
            chunk, rec = s.sample(OBS, 0.0, torch.Generator().manual_seed(seed))
            want = torch.where(ok, rhos, -math.inf).max() if protect else rhos.max()
            assert _rho(phi, 0.0, chunk) == pytest.approx(float(want), abs=1e-5)
            if protect:
                assert rec.declined_progress == bool(rhos.max() > want + 1e-6)
                seen_refusal |= rec.declined_progress
    assert seen_refusal


@pytest.fixture
def float64():
    before = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    yield
    torch.set_default_dtype(before)


@pytest.mark.parametrize("method, cfg", [
    ("base", GuidanceConfig()),
    ("rank", GuidanceConfig(rank_samples=6)),
    ("guided", GuidanceConfig(final_steps=3, margin=0.5)),  # some episodes start above the margin
    ("guided", GuidanceConfig(decline=False, last_k=3, final_steps=2, margin=None)),
    ("guided", GuidanceConfig(anchor="episode", final_steps=2)),  # histories of different lengths
    ("judged", GuidanceConfig(judge_samples=3, final_steps=1, margin=None)),  # a refining dynamics judges 2 x 3
])
def test_a_batch_of_episodes_samples_what_each_alone_does(policy, method, cfg, float64):
    """Lockstep: five episodes (their own observations, starts, histories and generators) in
    one sample_many call give each the chunk and the record that sample gives it alone. In
    float64, so that the batched network's rounding (float32: up to 3e-5 after guidance's
    unit steps) does not hide a difference of logic."""
    import copy

    policy = copy.deepcopy(policy).double()
    phi = stl.parse("F[0,30](x > 0.6) & G(y < 0.5)" if cfg.anchor == "episode" else "F[0,15](x > 0.6) & G(y < 0.5)")
    obj = Objective(policy, Integrator(), phi, cfg, {"x": 0.1, "y": 0.1}) if method != "base" else None
    refine = Objective(policy, Integrator(), phi, cfg, {"x": 0.1, "y": 0.1}, lambda sig: sig["x"]) if method == "judged" else None
    s = Sampler(policy, "guided" if method == "judged" else method, obj, cfg, refine=refine)
    g = torch.Generator().manual_seed(7)
    starts = [0.0, 0.55, -0.2, 0.9, 0.3]
    hist = [{"x": torch.rand(n, generator=g) * 0.5, "y": torch.zeros(n)} if cfg.anchor == "episode" else None
            for n in (3, 8, 1, 12, 5)]
    obs = [torch.randn(2, 3, generator=g) for _ in starts]
    requests = lambda: [Request(o, torch.Generator().manual_seed(100 + e), x, h, x)  # noqa: E731
                        for e, (o, x, h) in enumerate(zip(obs, starts, hist))]
    alone = [s.sample_many([r])[0] for r in requests()]
    requests = requests()
    together = s.sample_many(requests)
    for (c1, r1), (c2, r2) in zip(alone, together):
        torch.testing.assert_close(c2, c1, atol=1e-10, rtol=0)
        for field in ("rho_first", "rho_denoised", "rho_final"):
            a, b = getattr(r1, field), getattr(r2, field)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, abs=1e-10), field
        assert (r1.guided_steps, r1.skipped_nonfinite, r1.declined) == (r2.guided_steps, r2.skipped_nonfinite, r2.declined)
    if method == "guided" and cfg.margin == 0.5:
        assert len({r.rho_denoised > 0.5 for _, r in alone}) == 2  # the batch mixes rows above and below the margin


rtamt = pytest.importorskip("rtamt")


def _rtamt_at0(text: str, traces: dict) -> float:
    import warnings

    spec = rtamt.StlDiscreteTimeOfflineSpecification()
    for v in traces:
        spec.declare_var(v, "float")
    spec.spec = text
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec.parse()
        out = spec.evaluate({"time": list(range(len(traces["x"]))), **traces})
    return float(out[0][1])


@pytest.mark.parametrize("text, favourable", [  # favourable: the signals' values that help every atom
    ("eventually[0,30](x > 0.9)", {"x": 1e6, "y": 0.0}),
    ("always[0,30](x < 0.9)", {"x": -1e6, "y": 0.0}),
    ("(x < 0.7) until[0,40] (y > 0.5)", {"x": -1e6, "y": 1e6}),
    ("always[5,25]((x > 0.2) -> (eventually[0,6](y < 0)))", {"x": -1e6, "y": -1e6}),
])
@pytest.mark.parametrize("future", ["weak", "optimistic"])
def test_episode_anchor_robustness_equals_rtamt_on_history_and_prediction(policy, text, favourable, future):
    """anchor='episode': J is the formula at the episode's first step over the executed history
    followed by the prediction. 'weak': exactly rtamt's robustness of that trace; 'optimistic':
    rtamt's of that trace continued, up to the formula's horizon, by the values most favourable
    to every atom (the unknown future)."""
    g = torch.Generator().manual_seed(1)
    hist = {"x": torch.rand(12, generator=g, dtype=torch.float64) * 0.8,
            "y": torch.rand(12, generator=g, dtype=torch.float64) - 0.5}
    start = float(hist["x"][-1])
    cfg = GuidanceConfig(anchor="episode", normalize=False, future=future)
    phi = stl.parse(text.replace("eventually", "F").replace("always", "G").replace("until", "U"))
    obj = Objective(policy, Integrator(), phi, cfg)
    a_norm = torch.rand(2, 16, 2, generator=g, dtype=torch.float64) * 2 - 1
    got = obj(start, a_norm, "exact", hist)
    for i in range(2):
        pred = Integrator().rollout(start, policy.action_normalizer.unnormalize(a_norm[i : i + 1].float()).double())
        trace = {k: torch.cat([hist[k], pred[k][0]]).tolist() for k in ("x", "y")}
        if future == "optimistic":
            pad = max(1, phi.bounded_horizon + 1 - len(trace["x"]))
            trace = {k: v + [favourable[k]] * pad for k, v in trace.items()}
        want = _rtamt_at0(text, trace)
        if math.isinf(got[i].item()):  # the unknown future decides it: rtamt sees the huge favourable values
            assert got[i].item() > 0 and want > 1e5
        else:
            assert got[i].item() == pytest.approx(want, abs=1e-6)
    if future == "optimistic" and text.startswith("eventually"):
        assert torch.isinf(got).all()  # a deadline beyond the prediction costs nothing yet


class Counting(Integrator):
    """The integrator, counting its rollouts with and without gradient."""

    def __init__(self, gain=0.1):
        super().__init__()
        self.gain, self.calls = gain, {"grad": 0, "plain": 0}

    def rollout(self, start, actions):
        self.calls["grad" if actions.requires_grad else "plain"] += 1
        x = float(start) + self.gain * torch.cumsum(actions[..., 0], -1)
        return {"x": x, "y": actions[..., 1]}


def test_a_refining_objective_takes_the_final_steps_and_the_do_no_harm_check(policy):
    """guided-<a>+<b>: the reverse steps are guided by a's gradients, the final ascent and the
    comparison with the policy's own chunk by b's, and the records are b's robustness."""
    phi = stl.parse("F[0,15](x > 0.8)")
    cfg = GuidanceConfig(last_k=3, final_steps=2, margin=None)
    guide, refine = Counting(), Counting(gain=0.05)  # the refining dynamics moves half as far
    s = Sampler(policy, "guided", Objective(policy, guide, phi, cfg), cfg, refine=Objective(policy, refine, phi, cfg))
    chunk, rec = s.sample_many([Request(OBS, torch.Generator().manual_seed(0), 0.0, None, 0.0)])[0]
    assert guide.calls == {"grad": 3, "plain": 0}  # one gradient a guided reverse step, nothing after
    assert refine.calls["grad"] == 2 and refine.calls["plain"] >= 1  # the ascent, then the policy's own chunk
    executed = float(Objective(policy, Counting(gain=0.05), phi, cfg)(0.0, policy.action_normalizer.normalize(chunk)[None], "exact")[0])
    assert rec.rho_final == pytest.approx(executed, abs=1e-4)
    with pytest.raises(ValueError, match="only guidance takes a refining objective"):
        Sampler(policy, "rank", Objective(policy, guide, phi, cfg), cfg, refine=Objective(policy, refine, phi, cfg))


@pytest.mark.parametrize("K", [2, 4])
def test_the_refining_dynamics_judges_k_guided_chunks_and_their_own(policy, K):
    """judge_samples K: K guided rows and their K unguided copies are measured by the refining
    dynamics, and the chunk that runs is the best of them under it (never worse than the
    reference copy), its record the refining dynamics' exact robustness; with the task's
    progress, the chunk that runs keeps the rule against the reference."""
    phi = stl.parse("F[0,15](x > 0.8)")
    truth = lambda: Counting(gain=0.05)  # noqa: E731
    for progress in (None, lambda sig: -sig["x"]):  # the second: progress falls as the wish is met
        cfg = GuidanceConfig(last_k=3, final_steps=0, margin=None, judge_samples=K,
                             progress_tol=0.0 if progress else None, progress_keep=1.0)
        guide = Counting(gain=-0.1)  # a model whose gradient points the wrong way
        s = Sampler(policy, "guided", Objective(policy, guide, phi, cfg), cfg,
                    refine=Objective(policy, truth(), phi, cfg, progress=progress))
        for seed in range(3):
            req = Request(OBS, torch.Generator().manual_seed(seed), 0.0, None, 0.0)
            chunk, rec = s.sample_many([req])[0]
            J, p = Objective(policy, truth(), phi, cfg, progress=progress).measure(
                0.0, policy.action_normalizer.normalize(chunk)[None])
            assert rec.rho_final == pytest.approx(float(J[0]), abs=1e-4)
            assert rec.rho_final >= rec.rho_first - 1e-9
            if progress is not None:
                assert float(p[0, -1]) >= rec.progress_own - 1e-6
    with pytest.raises(ValueError, match="judge_samples must be at least 1"):
        GuidanceConfig(judge_samples=0)
