"""STL robustness, forward + backward, batch of 256 trajectories of T = 64: this package against
stlcg++ (installed for the benchmark only, without its dependencies; never a dependency).

    python benchmarks/stl_robustness.py            # installs stlcgpp==0.0.2 --no-deps if missing

Prints, per formula, the time of each and the ratio stlcg++ / ours, twice: robustness at time 0
(what guidance differentiates; this package computes only the part of each sub-formula's trace
that time 0 needs) and the robustness trace at every time step (both libraries compute all of
it). stlcg++ takes one trace [T] per call; it is batched with torch.vmap as its documentation
does.
"""

from __future__ import annotations

import importlib
import sys
import time

import torch

import stl

B, T, REPEAT = 256, 64, 20


def _timeit(fn, repeat=REPEAT):
    fn()  # warm-up
    t = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t) / repeat


def ours(text, semantics, trace):
    f = stl.parse(text)
    x = torch.randn(B, T, requires_grad=True)
    y = torch.randn(B, T, requires_grad=True)
    fn = f.robustness_trace if trace else f.robustness

    def run():
        r = fn({"x": x, "y": y}, semantics=semantics, temperature=0.5, bounds="weak")
        r.sum().backward()

    return _timeit(run)


def stlcg_formulas(sg):
    px = sg.Predicate("x", lambda s: s[..., 0])
    py = sg.Predicate("y", lambda s: s[..., 1])
    return {
        "G[0,15](x > 0)": sg.Always(sg.GreaterThan(px, 0.0), interval=[0, 15]),
        "F[0,15](x > 0)": sg.Eventually(sg.GreaterThan(px, 0.0), interval=[0, 15]),
        "(x > 0) U[0,10] (y > 0)": sg.Until(sg.GreaterThan(px, 0.0), sg.GreaterThan(py, 0.0), interval=[0, 10]),
        "G[0,15](x > 0) & F[0,15](y > 0)": sg.And(sg.Always(sg.GreaterThan(px, 0.0), interval=[0, 15]),
                                                  sg.Eventually(sg.GreaterThan(py, 0.0), interval=[0, 15])),
    }


def theirs(formula, approx, trace):
    s = torch.randn(B, T, 2, requires_grad=True)
    kw = {"approx_method": "logsumexp", "temperature": 0.5} if approx else {}
    fn = formula.robustness_trace if trace else formula.robustness
    f = torch.vmap(lambda sig: fn(sig, **kw))

    def run():
        f(s).sum().backward()

    return _timeit(run, repeat=max(3, REPEAT // 4))


def main():
    torch.set_num_threads(1)
    try:
        sg = importlib.import_module("stlcgpp.formula")
    except ImportError:
        sys.exit("the comparator is missing: pip install --no-deps stlcgpp==0.0.2 (a comparator only, never a dependency)")
    print(f"forward+backward, batch {B}, T={T}, one thread; ms per call")
    print(f"{'formula':34s} {'semantics':9s} {'output':7s} {'ours':>9s} {'stlcg++':>9s} {'ratio':>7s}")
    worst = {"time 0": float("inf"), "trace": float("inf")}
    for text, formula in stlcg_formulas(sg).items():
        for sem in ("exact", "smooth"):
            for out in ("time 0", "trace"):
                a = ours(text, sem, out == "trace")
                try:
                    b = theirs(formula, sem == "smooth", out == "trace")
                    ratio = b / a
                    worst[out] = min(worst[out], ratio)
                    print(f"{text:34s} {sem:9s} {out:7s} {1e3 * a:9.3f} {1e3 * b:9.3f} {ratio:6.1f}x")
                except Exception as e:  # report, do not hide
                    print(f"{text:34s} {sem:9s} {out:7s} {1e3 * a:9.3f}   stlcg++ failed: {type(e).__name__}: {e}")
    for out, w in worst.items():
        print(f"smallest speed-up, {out}: {w:.1f}x (target: at least 10x)")


if __name__ == "__main__":
    main()
