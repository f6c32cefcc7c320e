"""STL formulas as small operator classes, and their robustness in torch.

Discrete time, the semantics of rtamt's discrete-time offline monitor:

- ``x > c`` and ``x >= c`` give ``x - c``; ``x < c`` and ``x <= c`` give ``c - x``.
- ``~phi`` is ``-rho(phi)``; ``&`` is a min, ``|`` a max; ``a >> b`` (implies) is ``~a | b``.
- ``Always(phi, a, b)`` at t is the min of phi over ``[t+a, t+b]``, ``Eventually`` the max;
  windows are cut at the end of the trace; an empty window gives +inf for ``Always`` and
  -inf for ``Eventually`` and ``Until``. ``b`` may be ``math.inf``.
- ``Until(phi, psi, a, b)`` at t is ``max_{t' in [t+a, t+b]} min(psi(t'), min_{t'' in [t, t')} phi(t''))``:
  phi must hold from t up to, not including, t'.
- Past time: ``Once(phi, a, b)`` at t is the max of phi over ``[t-b, t-a]``, ``Historically``
  the min, windows cut at the trace's start (empty: -inf and +inf); ``Since(phi, psi, a, b)`` at
  t is ``max_{t' in [t-b, t-a]} min(psi(t'), min_{t'' in (t', t]} phi(t''))``.

The unknown future (``known=L``): steps ``L..T-1`` of the trace are not known yet, and every
atom there takes its most favourable value (robustness +inf under an even number of negations,
-inf under an odd one). The result is then an upper bound of what the formula can still reach:
an eventuality not yet due costs nothing, what the known steps already violate still counts.

Smooth semantics replace min and max by a log-sum-exp with temperature ``tau``:
``softmin(x) = -tau * log(sum(exp(-x / tau)))``. Soft-min under-approximates the min and
soft-max over-approximates the max, each by at most ``tau * log(n)`` for ``n`` operands
(``min - tau log n <= softmin <= min``). The smooth value tends to the exact one as
``tau -> 0``. Internally infinities are carried as a large finite sentinel so that gradients
stay finite; results at or beyond the sentinel are reported as +-inf.

Every operator is vectorized over time: windows are built with ``unfold`` (cost
O(T x window) per operator), never with a Python loop over time steps.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import torch

from stl.errors import HorizonError, MissingSignalError

_BIG = 1e30  # finite stand-in for infinity in smooth semantics
_OPS = (">", ">=", "<", "<=")


class Formula:
    """Base class. Compose with ``&``, ``|``, ``~`` and ``>>`` (implies)."""

    # -- composition -------------------------------------------------------------------
    def __and__(self, other: "Formula") -> "Formula":
        return And(self, other)

    def __or__(self, other: "Formula") -> "Formula":
        return Or(self, other)

    def __invert__(self) -> "Formula":
        return Not(self)

    def __rshift__(self, other: "Formula") -> "Formula":
        return Implies(self, other)

    # -- introspection -----------------------------------------------------------------
    @property
    def children(self) -> tuple["Formula", ...]:
        return ()

    @property
    def signals(self) -> frozenset[str]:
        """Names of the signals the formula reads."""
        out: set[str] = set()
        for c in self.children:
            out |= c.signals
        return frozenset(out)

    @property
    def horizon(self) -> float:
        """Steps of future the formula needs at time 0 (``math.inf`` if unbounded)."""
        return max((c.horizon for c in self.children), default=0)

    @property
    def bounded_horizon(self) -> int:
        """The horizon counting only bounded intervals (unbounded ones run to the trace end)."""
        return max((c.bounded_horizon for c in self.children), default=0)

    # -- semantics ---------------------------------------------------------------------
    def robustness_trace(
        self,
        signals: Mapping[str, torch.Tensor],
        *,
        semantics: str = "exact",
        temperature: float = 0.1,
        bounds: str = "strict",
        known: int | None = None,
        _steps: int | None = None,
    ) -> torch.Tensor:
        """Robustness at every time step.

        signals: name -> tensor ``[..., T]`` (batch shapes broadcast). ``known``: only the first
        ``known`` steps are known, the rest is the unknown future (see the module's docstring).
        Returns ``[..., T]`` in the signals' floating dtype; integer signals give torch's default
        dtype, float16 ones float32 (too narrow for the smooth semantics' sentinel).
        """
        if semantics not in ("exact", "smooth"):
            raise ValueError(f"semantics must be 'exact' or 'smooth', got {semantics!r}")
        if bounds not in ("strict", "weak"):
            raise ValueError(f"bounds must be 'strict' or 'weak', got {bounds!r}")
        if semantics == "smooth" and not temperature > 0:
            raise ValueError(f"temperature must be > 0, got {temperature!r}")
        missing = sorted(self.signals - set(signals))
        if missing:
            raise MissingSignalError(missing, sorted(signals))
        tensors = {k: torch.as_tensor(signals[k]) for k in self.signals}
        if not tensors:
            raise ValueError("formula reads no signal")
        shapes = {k: tuple(v.shape) for k, v in tensors.items()}
        try:
            shape = torch.broadcast_shapes(*shapes.values())
        except RuntimeError as e:
            raise ValueError(f"signal shapes do not broadcast: {shapes}") from e
        if len(shape) == 0:
            raise ValueError("signals need a time axis: shape [..., T]")
        T = shape[-1]
        if bounds == "strict" and self.bounded_horizon > T - 1:
            raise HorizonError(
                f"formula needs {self.bounded_horizon} steps of future but the trace has "
                f"T={T} (T-1={T - 1} steps); pass bounds='weak' to truncate windows"
            )
        dtype = functools.reduce(torch.promote_types, (v.dtype for v in tensors.values()))
        if not dtype.is_floating_point:
            dtype = torch.get_default_dtype()
        if torch.finfo(dtype).max < _BIG:  # float16: too narrow for the sentinel
            dtype = torch.float32
        tensors = {k: v.to(dtype).expand(shape) for k, v in tensors.items()}
        if known is not None and not 0 <= known <= T:
            raise ValueError(f"known must be between 0 and the trace's length {T}, got {known!r}")
        ctx = _Ctx(smooth=semantics == "smooth", tau=float(temperature), T=T, known=known)
        out = self._eval(tensors, ctx, T if _steps is None else _steps)
        if ctx.smooth:  # sentinel back to infinity
            out = torch.where(out >= _BIG / 2, math.inf, torch.where(out <= -_BIG / 2, -math.inf, out))
        return out

    def robustness(self, signals: Mapping[str, torch.Tensor], **kw) -> torch.Tensor:
        """Robustness at time 0: ``[...]``. Only the part of each sub-formula's trace that
        time 0 depends on is computed (for ``G[0,15] phi``, phi over steps 0..15)."""
        return self.robustness_trace(signals, _steps=1, **kw)[..., 0]

    def _eval(self, sig: dict[str, torch.Tensor], ctx: "_Ctx", n: int) -> torch.Tensor:
        """Robustness at times ``0 .. n-1``: ``[..., n]`` (windows still end at ``ctx.T``)."""
        raise NotImplementedError(type(self).__name__)


@dataclass(frozen=True)
class _Ctx:
    smooth: bool
    tau: float
    T: int  # length of the trace: windows are cut here
    known: int | None = None  # steps from here on are the unknown future (atoms at their most favourable)
    polarity: int = 1  # -1 under an odd number of negations

    def negated(self) -> "_Ctx":
        return dataclasses.replace(self, polarity=-self.polarity)

    @property
    def inf(self) -> float:
        return _BIG if self.smooth else math.inf

    def min(self, x: torch.Tensor, dim: int) -> torch.Tensor:
        if self.smooth:
            return -self.tau * torch.logsumexp(-x / self.tau, dim=dim)
        return torch.amin(x, dim=dim)  # ties share the gradient

    def max(self, x: torch.Tensor, dim: int) -> torch.Tensor:
        if self.smooth:
            return self.tau * torch.logsumexp(x / self.tau, dim=dim)
        return torch.amax(x, dim=dim)

    def min2(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        """min of two traces (``&``); ties share the gradient equally, as for ``amin``."""
        if self.smooth:
            return -self.tau * torch.logaddexp(-a / self.tau, -b / self.tau)
        return torch.minimum(a, b)

    def max2(self, a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        if self.smooth:
            return self.tau * torch.logaddexp(a / self.tau, b / self.tau)
        return torch.maximum(a, b)

    def cummin(self, x: torch.Tensor, dim: int) -> torch.Tensor:
        if self.smooth:
            return -self.tau * torch.logcumsumexp(-x / self.tau, dim=dim)
        return torch.cummin(x, dim=dim).values


class _WindowExtremum(torch.autograd.Function):
    """Exact min (or max) over windows ``x[t+a .. t+b]`` at times ``0..n-1``, ``pad`` past the
    end of x: [..., n].

    Forward: ``max_pool1d`` twice, from the left and from the right, which gives each window's
    first and last extremal index. The backward shares the gradient equally between tied
    extrema (as ``amin`` does). Where no window holds a tie (first == last everywhere, the
    usual case for real-valued signals) that is one scatter-add to the extremal indices;
    otherwise every tie is found and shared with W slice-adds."""

    @staticmethod
    def forward(ctx, x, a: int, b: int, pad: float, is_max: bool, n: int):
        m, W = x.shape[-1], b - a + 1
        L = n + W - 1  # x[a .. a+n+W-2], padded
        xp = torch.nn.functional.pad(x, (0, max(0, a + L - m)), value=pad)[..., a : a + L]
        v = xp.reshape(-1, 1, L)
        v = v if is_max else -v
        out, first = torch.nn.functional.max_pool1d(v, W, 1, return_indices=True)
        _, last = torch.nn.functional.max_pool1d(v.flip(-1), W, 1, return_indices=True)
        ties = bool((first != (L - 1) - last.flip(-1)).any())
        out = (out if is_max else -out).reshape(*x.shape[:-1], n)
        ctx.save_for_backward(x, out, first.reshape(*x.shape[:-1], n))
        ctx.args = (a, b, pad, ties)
        return out

    @staticmethod
    def backward(ctx, g):
        x, out, first = ctx.saved_tensors
        a, b, pad, ties = ctx.args
        m, n = x.shape[-1], out.shape[-1]
        gx = g.new_zeros(*out.shape[:-1], max(m, n + b + 1))  # x may hold more steps than the windows read
        if not ties:
            gx[..., a:].scatter_add_(-1, first, g)
            return gx[..., :m], None, None, None, None, None
        hit = (_windows(x, a, b, pad, n) == out.unsqueeze(-1)).to(g.dtype)  # [..., n, W]: ties
        share = hit * (g / hit.sum(-1).clamp(min=1)).unsqueeze(-1)
        for k in range(b - a + 1):  # a loop over window offsets on [..., n] slices, not over time
            gx[..., a + k : a + k + n] += share[..., k]
        return gx[..., :m], None, None, None, None, None


def _window_extremum(x: torch.Tensor, a: int, b: int, pad: float, is_max: bool, n: int) -> torch.Tensor:
    """Exact windowed min/max at times ``0..n-1``. Few outputs (robustness at time 0): autograd
    through ``amin``/``amax``, which shares the gradient between ties the same way; many: the
    pooling forward and scatter backward above, which avoid autograd's [..., n, W] gradient of
    ``unfold``."""
    if n * (b - a + 1) <= 64:
        w = _windows(x, a, b, pad, n)
        return w.amax(-1) if is_max else w.amin(-1)
    return _WindowExtremum.apply(x, a, b, pad, is_max, n)


def _windows(x: torch.Tensor, a: int, b: int, pad: float, n: int | None = None) -> torch.Tensor:
    """``[..., m] -> [..., n, b-a+1]``: entry (t, k) is ``x[t+a+k]``, ``pad`` past the end of x
    (n defaults to m)."""
    m = x.shape[-1]
    n = m if n is None else n
    width = b - a + 1
    padded = torch.nn.functional.pad(x, (0, max(0, n + a + width - m)), value=pad)
    return padded[..., a:].unfold(-1, width, 1)[..., :n, :]


def _need(n: int, b: int, T: int) -> int:
    """Steps of a child's trace that outputs at times ``0..n-1`` with windows up to ``+b`` read."""
    return min(T, n + b)


def _interval(a: int, b: float, T: int) -> tuple[int, int]:
    """Clip ``[a, b]`` to what a trace of length T can see (at most T-1 steps ahead)."""
    return a, int(min(b, max(T - 1, a)))


def _check_interval(a, b) -> tuple[int, float]:
    if isinstance(a, bool) or not float(a).is_integer() or a < 0:
        raise ValueError(f"interval start must be a non-negative integer, got {a!r}")
    if b != math.inf and (isinstance(b, bool) or not float(b).is_integer()):
        raise ValueError(f"interval end must be an integer or inf, got {b!r}")
    if b < a:
        raise ValueError(f"interval [{a}, {b}] is empty")
    return int(a), (math.inf if b == math.inf else int(b))


def _fmt_interval(a: int, b: float, default: bool) -> str:
    if default:
        return ""
    return f"[{a},{'inf' if b == math.inf else b}]"


# ---------------------------------------------------------------------------------------
# Atoms
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Predicate(Formula):
    """A named signal; compare it with a number to get an atomic formula:
    ``Predicate("can_rzz") > 0.996``."""

    name: str

    def _cmp(self, op: str, value) -> "Comparison":
        return Comparison(self.name, op, float(value))

    def __gt__(self, v):  # type: ignore[override]
        return self._cmp(">", v)

    def __ge__(self, v):  # type: ignore[override]
        return self._cmp(">=", v)

    def __lt__(self, v):  # type: ignore[override]
        return self._cmp("<", v)

    def __le__(self, v):  # type: ignore[override]
        return self._cmp("<=", v)

    @property
    def signals(self) -> frozenset[str]:
        return frozenset((self.name,))

    def _eval(self, sig, ctx, n):
        raise TypeError(f"Predicate({self.name!r}) is a signal, not a formula: compare it, e.g. > 0")

    def __str__(self) -> str:
        return self.name


@dataclass(frozen=True)
class Comparison(Formula):
    """``signal OP value`` with OP one of ``> >= < <=``; robustness ``(x - value) / scale``
    (or its negative), so ``scale`` sets the unit robustness is counted in (``normalize``)."""

    name: str
    op: str
    value: float
    scale: float = 1.0

    def __post_init__(self):
        if self.op not in _OPS:
            raise ValueError(f"comparison must be one of {_OPS}, got {self.op!r}")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"the scale of {self.name!r} must be a finite number > 0, got {self.scale!r}")

    @property
    def signals(self) -> frozenset[str]:
        return frozenset((self.name,))

    def _eval(self, sig, ctx, n):
        x = sig[self.name][..., :n]
        rho = x - self.value if self.op in (">", ">=") else self.value - x
        if self.scale != 1.0:
            rho = rho / self.scale
        if ctx.known is not None and ctx.known < rho.shape[-1]:  # the unknown future: as favourable as can be
            unknown = torch.arange(rho.shape[-1], device=rho.device) >= ctx.known
            rho = torch.where(unknown, ctx.polarity * ctx.inf, rho)
        return rho

    def __str__(self) -> str:
        return f"({self.name} {self.op} {self.value!r})"


# ---------------------------------------------------------------------------------------
# Boolean operators
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Not(Formula):
    phi: Formula

    @property
    def children(self):
        return (self.phi,)

    def _eval(self, sig, ctx, n):
        return -self.phi._eval(sig, ctx.negated(), n)

    def __str__(self) -> str:
        return f"(not {self.phi})"


@dataclass(frozen=True)
class And(Formula):
    left: Formula
    right: Formula

    @property
    def children(self):
        return (self.left, self.right)

    def _eval(self, sig, ctx, n):
        return ctx.min2(self.left._eval(sig, ctx, n), self.right._eval(sig, ctx, n))

    def __str__(self) -> str:
        return f"({self.left} and {self.right})"


@dataclass(frozen=True)
class Or(Formula):
    left: Formula
    right: Formula

    @property
    def children(self):
        return (self.left, self.right)

    def _eval(self, sig, ctx, n):
        return ctx.max2(self.left._eval(sig, ctx, n), self.right._eval(sig, ctx, n))

    def __str__(self) -> str:
        return f"({self.left} or {self.right})"


@dataclass(frozen=True)
class Implies(Formula):
    left: Formula
    right: Formula

    @property
    def children(self):
        return (self.left, self.right)

    def _eval(self, sig, ctx, n):
        return Or(Not(self.left), self.right)._eval(sig, ctx, n)

    def __str__(self) -> str:
        return f"({self.left} -> {self.right})"


@dataclass(frozen=True)
class Held(Formula):
    """``child`` with the same robustness and no gradient (a stop-gradient): what guidance may
    read but not change. ``held_antecedents`` puts every implication's antecedent in one."""

    child: Formula

    @property
    def children(self):
        return (self.child,)

    def _eval(self, sig, ctx, n):
        return self.child._eval(sig, ctx, n).detach()

    def __str__(self) -> str:
        return str(self.child)


def _node(formula: Formula) -> Any:
    """A formula as the dataclass every concrete node is (``dataclasses.fields`` reads it)."""
    assert dataclasses.is_dataclass(formula), type(formula)
    return formula


def held_antecedents(formula: Formula) -> Formula:
    """The same formula, the same robustness, with every implication's antecedent ``Held``: a
    gradient ascent on it can raise an implication only through its consequent, never by
    falsifying the antecedent (a wish about the grasp met by never grasping)."""
    if isinstance(formula, Implies):
        return Implies(Held(held_antecedents(formula.left)), held_antecedents(formula.right))
    if not formula.children or isinstance(formula, Held):
        return formula
    fields = {f.name: getattr(formula, f.name) for f in dataclasses.fields(_node(formula))}
    for k, v in fields.items():
        if isinstance(v, Formula):
            fields[k] = held_antecedents(v)
    return type(formula)(**fields)


def clauses(formula: Formula) -> list[Formula]:
    """The conjuncts of a formula whose robustness is their minimum: an ``And`` split into its
    sides, and ``G[a,b](x & y)`` into ``G[a,b] x`` and ``G[a,b] y`` (always distributes over and),
    recursively. A formula of one clause gives ``[formula]``."""
    if isinstance(formula, And):
        return clauses(formula.left) + clauses(formula.right)
    if isinstance(formula, Always) and isinstance(formula.phi, And):
        return [Always(c, formula.a, formula.b) for c in clauses(formula.phi)]
    return [formula]


# ---------------------------------------------------------------------------------------
# Temporal operators
# ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Temporal(Formula):
    phi: Formula
    a: int = 0
    b: float = math.inf

    def __post_init__(self):
        a, b = _check_interval(self.a, self.b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)

    @property
    def children(self):
        return (self.phi,)

    @property
    def horizon(self) -> float:
        return self.b + self.phi.horizon

    @property
    def bounded_horizon(self) -> int:
        own = self.a if self.b == math.inf else int(self.b)
        return own + self.phi.bounded_horizon


@dataclass(frozen=True)
class Always(_Temporal):
    """``G[a,b] phi``: phi holds at every step of ``[t+a, t+b]``."""

    def _eval(self, sig, ctx, n):
        a, b = _interval(self.a, self.b, ctx.T)
        x = self.phi._eval(sig, ctx, _need(n, b, ctx.T))
        if not ctx.smooth:
            return _window_extremum(x, a, b, ctx.inf, False, n)
        return ctx.min(_windows(x, a, b, ctx.inf, n), -1)

    def __str__(self) -> str:
        return f"(G{_fmt_interval(self.a, self.b, self.a == 0 and self.b == math.inf)} {self.phi})"


@dataclass(frozen=True)
class Eventually(_Temporal):
    """``F[a,b] phi``: phi holds at some step of ``[t+a, t+b]``."""

    def _eval(self, sig, ctx, n):
        a, b = _interval(self.a, self.b, ctx.T)
        x = self.phi._eval(sig, ctx, _need(n, b, ctx.T))
        if not ctx.smooth:
            return _window_extremum(x, a, b, -ctx.inf, True, n)
        return ctx.max(_windows(x, a, b, -ctx.inf, n), -1)

    def __str__(self) -> str:
        return f"(F{_fmt_interval(self.a, self.b, self.a == 0 and self.b == math.inf)} {self.phi})"


@dataclass(frozen=True)
class _BinaryTemporal(Formula):
    """``phi OP[a,b] psi`` (until, since)."""

    phi: Formula
    psi: Formula
    a: int = 0
    b: float = math.inf

    def __post_init__(self):
        a, b = _check_interval(self.a, self.b)
        object.__setattr__(self, "a", a)
        object.__setattr__(self, "b", b)

    @property
    def children(self):
        return (self.phi, self.psi)


@dataclass(frozen=True)
class Until(_BinaryTemporal):
    """``phi U[a,b] psi``: psi holds at some t' in ``[t+a, t+b]`` and phi over ``[t, t')``."""

    @property
    def horizon(self) -> float:
        return self.b + max(self.phi.horizon, self.psi.horizon)

    @property
    def bounded_horizon(self) -> int:
        own = self.a if self.b == math.inf else int(self.b)
        return own + max(self.phi.bounded_horizon, self.psi.bounded_horizon)

    def _eval(self, sig, ctx, n):
        _, b = _interval(self.a, self.b, ctx.T)
        b = max(b, self.a)
        x = self.phi._eval(sig, ctx, _need(n, b, ctx.T))
        y = self.psi._eval(sig, ctx, _need(n, b, ctx.T))
        # phi over [t, t+k) for k = 0..b: exclusive running min of windows starting at t.
        phi_w = _windows(x, 0, b, ctx.inf, n)  # [..., n, b+1]: phi[t+k]
        first = torch.full_like(phi_w[..., :1], ctx.inf)
        phi_before = ctx.cummin(torch.cat([first, phi_w[..., :-1]], -1), -1)  # min phi[t..t+k-1]
        psi_w = _windows(y, 0, b, -ctx.inf, n)  # psi[t+k], -inf past the end
        both = ctx.min2(psi_w, phi_before)[..., self.a :]
        return ctx.max(both, -1)

    def __str__(self) -> str:
        iv = _fmt_interval(self.a, self.b, self.a == 0 and self.b == math.inf)
        return f"({self.phi} U{iv} {self.psi})"


# ---------------------------------------------------------------------------------------
# Past-time operators: windows reach back, cut at the trace's start
# ---------------------------------------------------------------------------------------
def _past_windows(x: torch.Tensor, a: int, b: int, pad: float, n: int) -> torch.Tensor:
    """``[..., m] -> [..., n, b-a+1]``: entry (t, k) is ``x[t-b+k]`` (offsets ``b`` back to ``a``
    back), ``pad`` before the trace's start."""
    xp = torch.nn.functional.pad(x[..., :n], (b, 0), value=pad)  # xp[i] = x[i - b]
    return _windows(xp, 0, b - a, pad, n)


def _past_interval(a: int, b: float, n: int) -> int:
    """``b`` clipped to how far back a trace of ``n`` steps reaches (at least ``a``)."""
    return int(min(b, max(n - 1, a)))


@dataclass(frozen=True)
class _PastTemporal(_Temporal):
    """``phi`` over ``[t-b, t-a]``: reads no future of its own, only ``phi``'s."""

    @property
    def horizon(self) -> float:
        return self.phi.horizon

    @property
    def bounded_horizon(self) -> int:
        return self.phi.bounded_horizon

    def _past(self, sig, ctx, n, is_max: bool) -> torch.Tensor:
        b = _past_interval(self.a, self.b, n)
        x = self.phi._eval(sig, ctx, n)
        pad = -ctx.inf if is_max else ctx.inf  # an empty window: Once false, Historically true
        if not ctx.smooth:
            return _window_extremum(torch.nn.functional.pad(x, (b, 0), value=pad), 0, b - self.a, pad, is_max, n)
        w = _past_windows(x, self.a, b, pad, n)
        return ctx.max(w, -1) if is_max else ctx.min(w, -1)


@dataclass(frozen=True)
class Once(_PastTemporal):
    """``O[a,b] phi``: phi held at some step of ``[t-b, t-a]`` (steps before 0 do not exist)."""

    def _eval(self, sig, ctx, n):
        return self._past(sig, ctx, n, True)

    def __str__(self) -> str:
        return f"(O{_fmt_interval(self.a, self.b, self.a == 0 and self.b == math.inf)} {self.phi})"


@dataclass(frozen=True)
class Historically(_PastTemporal):
    """``H[a,b] phi``: phi held at every step of ``[t-b, t-a]`` (true when none exists yet)."""

    def _eval(self, sig, ctx, n):
        return self._past(sig, ctx, n, False)

    def __str__(self) -> str:
        return f"(H{_fmt_interval(self.a, self.b, self.a == 0 and self.b == math.inf)} {self.phi})"


@dataclass(frozen=True)
class Since(_BinaryTemporal):
    """``phi S[a,b] psi``: psi held at some t' in ``[t-b, t-a]`` and phi over ``(t', t]``."""

    def _eval(self, sig, ctx, n):
        b = _past_interval(self.a, self.b, n)
        x = self.phi._eval(sig, ctx, n)
        y = self.psi._eval(sig, ctx, n)
        # offsets k = 0..b back from t: phi[t-k], psi[t-k] (the windows reversed)
        phi_w = _past_windows(x, 0, b, ctx.inf, n).flip(-1)
        psi_w = _past_windows(y, 0, b, -ctx.inf, n).flip(-1)  # -inf before the trace's start
        first = torch.full_like(phi_w[..., :1], ctx.inf)
        phi_after = ctx.cummin(torch.cat([first, phi_w[..., :-1]], -1), -1)  # min phi[t-k+1 .. t]
        both = ctx.min2(psi_w, phi_after)[..., self.a :]
        return ctx.max(both, -1)

    def __str__(self) -> str:
        iv = _fmt_interval(self.a, self.b, self.a == 0 and self.b == math.inf)
        return f"({self.phi} S{iv} {self.psi})"


def normalize(formula: Formula, scales: Mapping[str, float]) -> Formula:
    """The same formula with every comparison's robustness counted in its signal's scale:
    ``x > c`` becomes ``(x - c) / scales[x]``. Satisfaction is unchanged; robustness becomes
    unit-free, so that a temperature, a margin or a min over clauses means the same whatever
    unit each signal is written in. Signals missing from ``scales`` keep scale 1."""
    if isinstance(formula, Comparison):
        return dataclasses.replace(formula, scale=float(scales.get(formula.name, 1.0)))
    if not formula.children:
        return formula
    fields = {f.name: getattr(formula, f.name) for f in dataclasses.fields(_node(formula))}
    for k, v in fields.items():
        if isinstance(v, Formula):
            fields[k] = normalize(v, scales)
    return type(formula)(**fields)


def conjunction(formulas: Sequence[Formula]) -> Formula:
    """``f1 & f2 & ...`` of a non-empty sequence."""
    if not formulas:
        raise ValueError("conjunction of no formula")
    out = formulas[0]
    for f in formulas[1:]:
        out = out & f
    return out
