"""Exact robustness against rtamt's discrete-time offline monitor, and gradients."""

import math
import warnings

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import stl
from stl import Always, And, Comparison, Eventually, Historically, Implies, Not, Once, Or, Since, Until

rtamt = pytest.importorskip("rtamt")

SIGNALS = ("x", "y", "z")


def _interval(draw, max_t):
    a = draw(st.integers(0, max_t))
    b = draw(st.one_of(st.just(math.inf), st.integers(a, max_t + 4)))
    return a, b


@st.composite
def formulas(draw, depth=3):
    if depth == 0 or draw(st.integers(0, 3)) == 0:
        name = draw(st.sampled_from(SIGNALS))
        op = draw(st.sampled_from([">", ">=", "<", "<="]))
        return Comparison(name, op, float(draw(st.integers(-2, 2))))
    kind = draw(st.sampled_from(["not", "and", "or", "implies", "G", "F", "U", "O", "H", "S"]))
    sub = lambda: draw(formulas(depth=depth - 1))  # noqa: E731
    if kind == "not":
        return Not(sub())
    if kind in ("and", "or", "implies"):
        return {"and": And, "or": Or, "implies": Implies}[kind](sub(), sub())
    a, b = _interval(draw, 6)
    if kind in ("U", "S"):
        return (Until if kind == "U" else Since)(sub(), sub(), a, b)
    return {"G": Always, "F": Eventually, "O": Once, "H": Historically}[kind](sub(), a, b)


def to_rtamt(f, T: int) -> str:
    """rtamt syntax, fully parenthesized; rtamt has no 'inf' bound, and [a, inf] equals
    [a, T-1] on a trace of length T because windows are cut at its end."""

    def iv(a, b):
        if a == 0 and b == math.inf:
            return ""
        return f"[{a},{max(T - 1, a) if b == math.inf else b}]"

    if isinstance(f, Comparison):
        return f"({f.name} {f.op} {f.value})"
    if isinstance(f, Not):
        return f"(not {to_rtamt(f.phi, T)})"
    if isinstance(f, (And, Or, Implies)):
        op = {And: "and", Or: "or", Implies: "->"}[type(f)]
        return f"({to_rtamt(f.left, T)} {op} {to_rtamt(f.right, T)})"
    if isinstance(f, (Until, Since)):
        op = "until" if isinstance(f, Until) else "since"
        return f"({to_rtamt(f.phi, T)} {op}{iv(f.a, f.b)} {to_rtamt(f.psi, T)})"
    op = {Always: "always", Eventually: "eventually", Once: "once", Historically: "historically"}[type(f)]
    return f"({op}{iv(f.a, f.b)} {to_rtamt(f.phi, T)})"


def rtamt_trace(f, traces: dict[str, list[float]]) -> list[float]:
    T = len(traces["x"])
    spec = rtamt.StlDiscreteTimeOfflineSpecification()
    for v in SIGNALS:
        spec.declare_var(v, "float")
    spec.spec = to_rtamt(f, T)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec.parse()
        out = spec.evaluate({"time": list(range(T)), **traces})
    return [float(v) for _, v in out]


@st.composite
def past_and_future(draw):
    """A formula with at least one past and one future operator, either nested in the other."""
    inner = lambda: draw(formulas(depth=2))  # noqa: E731

    def wrap(kinds, f):
        kind = draw(st.sampled_from(kinds))
        a, b = _interval(draw, 6)
        if kind in ("U", "S"):
            other = inner()
            left, right = (f, other) if draw(st.booleans()) else (other, f)
            return (Until if kind == "U" else Since)(left, right, a, b)
        return {"G": Always, "F": Eventually, "O": Once, "H": Historically}[kind](f, a, b)

    past, future = ("O", "H", "S"), ("G", "F", "U")
    first, second = (past, future) if draw(st.booleans()) else (future, past)
    return wrap(second, wrap(first, inner()))


@settings(max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f=past_and_future(), data=st.data(), T=st.integers(2, 9))
def test_past_and_future_operators_match_rtamt(f, data, T):
    traces = {v: [float(x) for x in data.draw(st.lists(st.integers(-3, 3), min_size=T, max_size=T))] for v in SIGNALS}
    got = f.robustness_trace({k: torch.tensor(v, dtype=torch.float64) for k, v in traces.items()}, bounds="weak")
    assert got.tolist() == rtamt_trace(f, traces), (str(f), traces)
    assert stl.parse(str(f)) == f


@settings(max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    f=formulas(),  # every operator, past ones among them
    data=st.data(),
    T=st.integers(2, 9),  # rtamt needs two samples to infer its period
)
def test_exact_matches_rtamt(f, data, T):
    # values from a small integer set: ties are common
    traces = {v: [float(x) for x in data.draw(st.lists(st.integers(-3, 3), min_size=T, max_size=T))] for v in SIGNALS}
    expected = rtamt_trace(f, traces)
    got = f.robustness_trace({k: torch.tensor(v, dtype=torch.float64) for k, v in traces.items()}, bounds="weak")
    assert got.tolist() == expected, (str(f), traces)
    # time 0 alone (computed from only the prefixes it needs) is the trace's first entry
    at0 = f.robustness({k: torch.tensor(v, dtype=torch.float64) for k, v in traces.items()}, bounds="weak")
    assert at0.item() == expected[0], (str(f), traces)
    # and the text form parses back to the same formula
    assert stl.parse(str(f)) == f


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f=formulas(), data=st.data(), T=st.integers(1, 12), semantics=st.sampled_from(["exact", "smooth"]))
def test_time_zero_has_the_trace_gradient(f, data, T, semantics):
    """robustness() evaluates only the prefixes time 0 needs; its gradient is the full trace's."""
    vals = {v: data.draw(st.lists(st.integers(-3, 3), min_size=T, max_size=T)) for v in SIGNALS}
    grads = []
    for at0 in (True, False):
        sig = {k: torch.tensor(v, dtype=torch.float64, requires_grad=True) for k, v in vals.items()}
        kw = dict(semantics=semantics, temperature=0.5, bounds="weak")
        r = f.robustness(sig, **kw) if at0 else f.robustness_trace(sig, **kw)[..., 0]
        if r.requires_grad and torch.isfinite(r):
            r.backward()
        grads.append((r.item(), [sig[k].grad for k in SIGNALS]))
    (r0, g0), (r1, g1) = grads
    assert r0 == pytest.approx(r1, rel=1e-12, abs=1e-12) or (math.isinf(r0) and r0 == r1)
    for a, b in zip(g0, g1):
        assert (a is None and b is None) or torch.allclose(a if a is not None else torch.zeros_like(b),
                                                           b if b is not None else torch.zeros_like(a), atol=1e-12)


def test_batched_equals_one_by_one():
    torch.manual_seed(0)
    f = stl.parse("G[0,3](x > 0) & (y < 1 U[1,4] z > 0) | F[2,inf](x < -1)")
    sig = {k: torch.randn(5, 3, 12) for k in SIGNALS}
    batch = f.robustness_trace(sig, bounds="weak")
    for i in range(5):
        for j in range(3):
            one = f.robustness_trace({k: v[i, j] for k, v in sig.items()}, bounds="weak")
            torch.testing.assert_close(batch[i, j], one)


def test_strict_bounds_refuse_and_weak_truncates():
    f = stl.parse("G[0,15](x > 0)")
    sig = {"x": torch.ones(10)}
    with pytest.raises(stl.HorizonError, match="15 steps"):
        f.robustness(sig)
    assert f.robustness(sig, bounds="weak").item() == 1.0
    assert f.robustness({"x": torch.ones(16)}).item() == 1.0


def test_smooth_gradcheck():
    torch.manual_seed(0)
    for text in ["G[0,4](x > 0.1)", "F[1,5](x < 0) & y > 0", "(x > 0) U[0,4] (y > 0.5)", "G(x > 0 -> F[0,2] y > 0)"]:
        f = stl.parse(text)
        x = torch.randn(3, 8, dtype=torch.float64, requires_grad=True)
        y = torch.randn(3, 8, dtype=torch.float64, requires_grad=True)
        fn = lambda x, y: f.robustness({"x": x, "y": y}, semantics="smooth", temperature=0.3, bounds="weak")  # noqa: E731
        assert torch.autograd.gradcheck(fn, (x, y)), text


def test_smooth_bias_and_limit():
    torch.manual_seed(1)
    f = stl.parse("G[0,9](x > 0)")
    x = torch.randn(4, 10, dtype=torch.float64)
    exact = f.robustness({"x": x})
    for tau in (1.0, 0.1, 0.01):
        smooth = f.robustness({"x": x}, semantics="smooth", temperature=tau)
        # soft-min under-approximates, by at most tau log n
        assert torch.all(smooth <= exact + 1e-12)
        assert torch.all(smooth >= exact - tau * math.log(10) - 1e-12)


def test_exact_gradient_matches_finite_differences():
    torch.manual_seed(2)
    f = stl.parse("G[0,5](x > 0) | F[0,3](y < 0.2) & (x > -1 U[1,4] y > 0)")
    x = torch.randn(8, dtype=torch.float64, requires_grad=True)
    y = torch.randn(8, dtype=torch.float64, requires_grad=True)
    rho = f.robustness({"x": x, "y": y}, bounds="weak")
    gx, gy = torch.autograd.grad(rho, (x, y))
    eps = 1e-6
    for v, g in ((x, gx), (y, gy)):
        for i in range(8):
            with torch.no_grad():
                v[i] += eps
                up = f.robustness({"x": x, "y": y}, bounds="weak")
                v[i] -= 2 * eps
                down = f.robustness({"x": x, "y": y}, bounds="weak")
                v[i] += eps
            assert abs((up - down).item() / (2 * eps) - g[i].item()) < 1e-6


def test_ties_share_the_gradient():
    x = torch.tensor([1.0, 0.5, 0.5, 2.0], requires_grad=True)
    stl.parse("G(x > 0)").robustness({"x": x}).backward()
    assert x.grad.tolist() == [0.0, 0.5, 0.5, 0.0]


def test_empty_windows_give_infinities():
    x = torch.tensor([1.0, 2.0, 3.0])
    assert stl.parse("G[5,6](x > 0)").robustness({"x": x}, bounds="weak").item() == math.inf
    assert stl.parse("F[5,6](x > 0)").robustness({"x": x}, bounds="weak").item() == -math.inf
    assert stl.parse("(x > 0) U[5,6] (x > 0)").robustness({"x": x}, bounds="weak").item() == -math.inf
    # also in smooth semantics, with finite gradients elsewhere
    x.requires_grad_(True)
    r = stl.parse("G[1,inf](x > 0)").robustness_trace({"x": x}, semantics="smooth", bounds="weak")
    assert r[-1].item() == math.inf
    r[0].backward()
    assert torch.isfinite(x.grad).all()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(f=formulas(), data=st.data(), T=st.integers(2, 9))
def test_the_unknown_future_bounds_every_continuation(f, data, T):
    """With ``known=L`` the robustness ignores the steps after L and is at least the robustness
    of every continuation of the known steps (the best the formula can still reach)."""
    L = data.draw(st.integers(0, T))
    draw = lambda: {v: torch.tensor([float(x) for x in data.draw(st.lists(st.integers(-3, 3), min_size=T, max_size=T))],  # noqa: E731
                                    dtype=torch.float64) for v in SIGNALS}
    a, b = draw(), draw()
    b = {k: torch.cat([a[k][:L], b[k][L:]]) for k in SIGNALS}  # the same known steps, another continuation
    ra, rb = (f.robustness(s, bounds="weak", known=L).item() for s in (a, b))
    assert ra == rb
    assert ra >= f.robustness(a, bounds="weak").item() and ra >= f.robustness(b, bounds="weak").item()
    assert f.robustness(a, bounds="weak", known=T).item() == f.robustness(a, bounds="weak").item()


def test_held_antecedents_keep_the_robustness_and_guide_only_the_consequent():
    import stl

    phi = stl.parse("G(near < 0.03 -> tilt < 3)")
    held = stl.held_antecedents(phi)
    near = torch.tensor([[0.01, 0.02, 0.05, 0.01]], requires_grad=True)
    tilt = torch.tensor([[3.01, 1.0, 9.0, 3.01]], requires_grad=True)  # violated where the hand is near
    for semantics in ("exact", "smooth"):
        a = phi.robustness({"near": near, "tilt": tilt}, semantics=semantics, temperature=0.05)
        b = held.robustness({"near": near, "tilt": tilt}, semantics=semantics, temperature=0.05)
        torch.testing.assert_close(a, b)
        g_free = torch.autograd.grad(a.sum(), (near, tilt), allow_unused=True)
        g_held = torch.autograd.grad(b.sum(), (near, tilt), allow_unused=True)
        assert g_held[0] is None or g_held[0].abs().sum() == 0  # held: never push the hand away from the can
        assert g_held[1].abs().sum() > 0  # the tilt is still guided
        if semantics == "smooth":  # guided: the max shares its gradient with the antecedent too
            assert g_free[0].abs().sum() > 0
    assert str(held) == str(phi) and held.horizon == phi.horizon


def test_an_always_over_a_past_window_has_a_gradient_at_time_zero():
    """G(H[2,inf](x > 0)) on 10 steps, exact: the inner window reads a trace longer than its own
    windows (a backward that returned a gradient of the windows' length failed here)."""
    x = torch.zeros(1, 10, requires_grad=True)
    rho = stl.parse("G(H[2,inf](x > 0))").robustness({"x": x}, semantics="exact")
    (g,) = torch.autograd.grad(rho.sum(), x)
    assert g.shape == x.shape and torch.isfinite(g).all() and float(g.sum()) == pytest.approx(1.0)
