"""The learned world model: shapes, normalization, training, gradients, prediction errors."""

import numpy as np
import pytest
import torch

from learned_wm import WMTrainConfig, WorldModel, WorldModelConfig, state_windows, train_world_model
from learned_wm.evaluate import prediction_errors
from learned_wm.train import rollout_loss


def _toy_data(n=8, T=60, seed=0):
    """Linear dynamics s' = s + 0.1 * B a on 4 entries; entry 4 is a constant the model skips."""
    rng = np.random.default_rng(seed)
    B = rng.normal(size=(4, 2))
    S, A = [], []
    for _ in range(n):
        s = np.zeros((T, 5))
        s[0, :4] = rng.normal(size=4)
        s[:, 4] = 7.0
        a = rng.uniform(-1, 1, (T, 2))
        for t in range(T - 1):
            s[t + 1, :4] = s[t, :4] + 0.1 * B @ a[t]
        S.append(s)
        A.append(a)
    return S, A


def cfg(**kw):
    return WorldModelConfig(state_dim=5, action_dim=2, modeled=(0, 1, 2, 3), hidden=64, layers=2, horizon=8, **kw)


def test_shapes_and_unmodeled_entries_are_held():
    wm = WorldModel(cfg())
    out = wm.rollout(torch.randn(3, 5), torch.randn(3, 8, 2))
    assert out.shape == (3, 8, 5)
    with pytest.raises(ValueError, match="actions must be"):
        wm.rollout(torch.randn(3, 5), torch.randn(3, 8))


def test_the_normalizer_makes_the_model_blind_to_its_states_units():
    """The same network fit on states in other units (each entry scaled and shifted) predicts the
    same motion in those units, through ``step`` and ``rollout``: the network sees only
    standardized states, and its output is scaled back by the changes' own spread."""
    S, A = _toy_data()
    Sw, Aw = state_windows(S, A, 8)
    scale, shift = torch.tensor([1000.0, 0.01, 3.0, 1.0, 1.0]), torch.tensor([5.0, -2.0, 0.5, 100.0, 0.0])
    a, b = WorldModel(cfg()), WorldModel(cfg())
    torch.manual_seed(0)
    for p in a.net.parameters():  # a network that is not zero
        torch.nn.init.normal_(p, std=0.3)
    b.load_state_dict(a.state_dict())
    a.fit_normalizer(Sw[:, 0], Sw[:, 1])
    b.fit_normalizer(Sw[:, 0] * scale + shift, Sw[:, 1] * scale + shift)
    torch.testing.assert_close(a.s_mean * scale[:4] + shift[:4], b.s_mean, rtol=1e-4, atol=1e-4)
    s, act = Sw[:16, 0], Aw[:16, 0]
    torch.testing.assert_close(b.step(s * scale + shift, act), a.step(s, act) * scale + shift, rtol=1e-4, atol=1e-4)
    with torch.no_grad():
        ra, rb = a.rollout(s, Aw[:16]), b.rollout(s * scale + shift, Aw[:16])
    torch.testing.assert_close(rb, ra * scale + shift, rtol=1e-4, atol=1e-3)
    assert (ra[:, -1] - s[:, None]).abs().max() > 0.1  # the motion compared is not nothing


@pytest.mark.parametrize("loss", ["rollout", "one-step"])
def test_tiny_training_lowers_the_loss(tmp_path, loss):
    S, A = _toy_data()
    wm, report, history = train_world_model(S[:6], A[:6], S[6:], A[6:], cfg(),
                                            WMTrainConfig(steps=400, batch_size=64, lr=3e-3, loss=loss, eval_every=100))
    assert report["steps"] == 400 and history["valid_loss"][-1] == report["valid_rollout"]
    Sv, Av = state_windows(S[6:], A[6:], 8)
    untrained = WorldModel(cfg())  # zero-initialized output layer: predicts "nothing moves"
    untrained.fit_normalizer(Sv[:, 0], Sv[:, 1])
    with torch.no_grad():
        before = rollout_loss(untrained, Sv, Av, "rollout")
        after = rollout_loss(wm, Sv, Av, "rollout")
    assert after < 0.05 * before, (float(after), float(before))
    pred = wm.rollout(torch.as_tensor(S[7][:1], dtype=torch.float32), torch.as_tensor(A[7][None, :8], dtype=torch.float32))
    assert torch.all(pred[..., 4] == 7.0)  # the unmodeled entry is held


def test_gradient_matches_finite_differences_of_the_model():
    torch.manual_seed(0)
    wm = WorldModel(cfg()).double()
    for p in wm.net.parameters():
        torch.nn.init.normal_(p, std=0.3)
    start = torch.randn(1, 5, dtype=torch.float64)
    a = torch.randn(1, 8, 2, dtype=torch.float64, requires_grad=True)
    J = lambda a: torch.logsumexp(wm.rollout(start, a)[..., 0] * 3, -1).sum()  # noqa: E731
    (g,) = torch.autograd.grad(J(a), a)
    eps = 1e-6
    fd = torch.zeros_like(a)
    with torch.no_grad():
        for i in range(8):
            for j in range(2):
                e = torch.zeros_like(a)
                e[0, i, j] = eps
                fd[0, i, j] = (J(a + e) - J(a - e)) / (2 * eps)
    torch.testing.assert_close(g, fd, rtol=1e-5, atol=1e-7)


def _step_by_step(wm, start, actions):
    """The rollout as H calls of ``step``: the definition the fast rollout must reproduce."""
    out, s = [], start
    for t in range(actions.shape[1]):
        s = wm.step(s, actions[:, t])
        out.append(s)
    return torch.stack(out, 1)


@pytest.mark.parametrize("layers", [1, 3])
def test_rollout_and_both_backwards_match_step_by_step(layers):
    # Training differentiates through every operation, a frozen model (guidance) through the
    # hand-written backward; both must agree with autograd over ``step`` applied H times.
    torch.manual_seed(0)
    wm = WorldModel(WorldModelConfig(state_dim=5, action_dim=2, modeled=(0, 2, 3), hidden=32, layers=layers, horizon=8)).double()
    for p in wm.net.parameters():
        torch.nn.init.normal_(p, std=0.3)
    wm.s_std.uniform_(0.5, 2.0)
    wm.d_std.uniform_(0.1, 1.0)
    wm.s_mean.normal_()
    start = torch.randn(3, 5, dtype=torch.float64, requires_grad=True)
    a = torch.randn(3, 8, 2, dtype=torch.float64, requires_grad=True)
    w = torch.randn(3, 8, 5, dtype=torch.float64)
    ref = _step_by_step(wm, start, a)
    g_ref = torch.autograd.grad((w * ref).sum(), (start, a))
    for frozen in (False, True):
        wm.requires_grad_(not frozen)
        out = wm.rollout(start, a)
        torch.testing.assert_close(out, ref)
        torch.testing.assert_close(torch.autograd.grad((w * out).sum(), (start, a)), g_ref)
    assert torch.autograd.gradcheck(lambda s, x: wm.rollout(s, x), (start[:1], a[:1, :4]))


@pytest.mark.parametrize("bad", [{"steps": 0}, {"steps": -5}, {"batch_size": 0}, {"lr": 0.0}])
def test_training_refuses_an_empty_schedule(bad):
    with pytest.raises(ValueError, match="steps and batch size must be at least 1"):
        WMTrainConfig(**bad)


def test_prediction_errors_report():
    S, A = _toy_data()
    wm = WorldModel(cfg())
    sig = lambda s: {"a": s[..., 0], "px": s[..., 1], "py": s[..., 2], "pz": s[..., 3]}  # noqa: E731
    r = prediction_errors(wm, S, A, sig, ("a",), {"position": ("px", "py", "pz")})
    assert r["windows"] == 8 * (60 - 8) and len(r["a"]["median_per_step"]) == 8 and "px" not in r
    # the untrained model holds every state: its error is the true change over the window
    Sw, _ = state_windows(S, A, 8)
    true = np.linalg.norm((Sw[:, -1, 1:4] - Sw[:, 0, 1:4]).numpy(), axis=1)
    assert r["position"]["median_at_H"] == pytest.approx(float(np.median(true)), rel=1e-5)


def test_contact_windows_are_flagged_by_any_of_their_states():
    S, A = _toy_data(n=2, T=20)
    flags = [np.zeros(20, bool), np.zeros(20, bool)]
    flags[1][15] = True
    _, _, F = state_windows(S, A, 8, flags)
    assert F.tolist() == [False] * 12 + [i + 8 >= 15 for i in range(12)]


def test_contact_weight_fits_the_contact_windows_better():
    """Two regimes the model cannot tell apart (contact episodes move the other way): drawing
    the contact windows 20 times as often fits them better than drawing uniformly."""
    S, A = _toy_data()
    for s in S[:2]:  # the contact episodes: s' = s - 0.1 B a, mirrored about their start
        s[1:, :4] = 2 * s[0, :4] - s[1:, :4]
    flags = {id(s): i < 2 for i, s in enumerate(S)}
    contact = lambda s: np.full(len(s), flags[id(s)])  # noqa: E731
    losses = {}
    for k in (1.0, 20.0):
        wm, report, _ = train_world_model(S, A, [], [], cfg(), WMTrainConfig(steps=300, batch_size=64, lr=3e-3, contact_weight=k),
                                          contact=contact)
        Sc, Ac = state_windows(S[:2], A[:2], 8)
        with torch.no_grad():
            losses[k] = float(rollout_loss(wm, Sc, Ac, "rollout"))
        assert report["contact_windows"] == (None if k == 1.0 else 2 * (60 - 8))
    assert losses[20.0] < 0.5 * losses[1.0], losses
    with pytest.raises(ValueError, match="contact_weight must be"):
        WMTrainConfig(contact_weight=0.5)
    with pytest.raises(ValueError, match="needs the task's contact test"):
        train_world_model(S, A, [], [], cfg(), WMTrainConfig(steps=1, contact_weight=2.0))


def test_fine_tuning_starts_from_the_model_and_keeps_its_normalizer():
    S, A = _toy_data()
    base, _, _ = train_world_model(S[:6], A[:6], [], [], cfg(), WMTrainConfig(steps=100, batch_size=64, lr=3e-3))
    shifted = [s * 10.0 for s in S]  # other data: a refit normalizer would differ
    tuned, report, _ = train_world_model(shifted, A, [], [], cfg(), WMTrainConfig(steps=1, batch_size=8, lr=1e-9),
                                         init=base)
    assert report["fine_tuned"]
    for name in ("s_mean", "s_std", "d_std"):
        torch.testing.assert_close(getattr(tuned, name), getattr(base, name))
    torch.testing.assert_close(tuned.net[0].weight, base.net[0].weight, rtol=0, atol=1e-6)
    with pytest.raises(ValueError, match="configuration"):
        train_world_model(S, A, [], [], WorldModelConfig(state_dim=5, action_dim=2, hidden=32, layers=2, horizon=8),
                          WMTrainConfig(steps=1), init=base)


def test_prediction_errors_on_the_contact_windows_alone():
    S, A = _toy_data(n=3, T=30)
    wm = WorldModel(cfg())
    Sw, _ = state_windows(S, A, 8)
    wm.fit_normalizer(Sw[:, 0], Sw[:, 1])
    signal_fn = lambda x: {"s0": x[..., 0]}  # noqa: E731
    flagged = {id(S[0])}
    contact = lambda s: np.full(len(s), id(s) in flagged)  # noqa: E731
    every = prediction_errors(wm, S, A, signal_fn, ("s0",))
    touching = prediction_errors(wm, S, A, signal_fn, ("s0",), contact=contact, windows="contact")
    free = prediction_errors(wm, S, A, signal_fn, ("s0",), contact=contact, windows="no-contact")
    assert (every["windows"], touching["windows"], free["windows"]) == (66, 22, 44)
    with pytest.raises(ValueError, match="no contact window"):
        prediction_errors(wm, S, A, signal_fn, ("s0",), contact=lambda s: np.zeros(len(s), bool), windows="contact")
    with pytest.raises(ValueError, match="windows must be"):
        prediction_errors(wm, S, A, signal_fn, ("s0",), windows="contact")
