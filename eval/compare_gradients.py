"""Learned against simulated guidance gradients, state by state.

For each state (a demonstration's episode replayed to step t, exactly, from its seed) the
policy proposes a chunk; the gradient of the robustness objective J w.r.t. the chunk is
computed with the learned world model and with the simulator (central differences at
several step sizes, and the smoothed estimator). Reported per state: cosine similarity,
sign agreement, the norm ratio, the robustness each model predicts, and the phase (free
space, grasped, transport for Can: ``Task.phase_of``). The cheap check needs two simulator rollouts: the simulator's
directional derivative of J along the learned gradient, and whether a step along it raises
the simulator's robustness.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

import stl
from diffsim_guide import jsonio
from diffsim_guide.dynamics import make_dynamics
from diffsim_guide.guidance import Objective
from diffsim_guide.sim.gradients import jacobian_fd, jacobian_smooth
from diffsim_guide.types import EvalConfig, GuidanceConfig, Task


def _cos(a, b):
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(np.dot(a, b) / (na * nb)) if na > 0 and nb > 0 else float("nan")


def agreement(g_learned: np.ndarray, g_sim: np.ndarray, dims) -> dict:
    """Cosine, sign agreement (over the perturbed dimensions) and norm ratio of two gradients [H, A]."""
    return {"cos": _cos(g_learned.ravel(), g_sim.ravel()),
            "sign_agree": float(np.mean(np.sign(g_learned[:, dims]) == np.sign(g_sim[:, dims]))),
            "norm_ratio": float(np.linalg.norm(g_learned) / (np.linalg.norm(g_sim) + 1e-12))}


def compare(task: Task, policy, config: EvalConfig, episodes, n_states: int, full: int, steps=(1e-3, 1e-2, 5e-2),
            h_dir: float = 1e-2, samples: int = 32, seed: int = 0) -> dict:
    """The first ``full`` states also get full simulator gradients; all get the cheap check.
    ``config``: the world model, the formula and the simulator's threads."""
    env = task.make_env()
    spec = config.spec
    cfg = GuidanceConfig(semantics="smooth", margin=None, clip=None, frozen_dims=task.frozen_action_dims)
    learned = make_dynamics("learned", task, config)
    sim = make_dynamics("mujoco", task, config)
    obj_l = Objective(policy, learned, stl.parse(spec), cfg, {s.name: s.scale for s in task.signal_table})
    phi = obj_l.formula  # robustness in signal scales, as guidance takes it
    dims = [j for j in range(task.action_dim) if j not in task.frozen_action_dims]
    rng = np.random.default_rng(seed)
    rows = []
    t0 = time.time()
    for i in tqdm(range(n_states), desc="compare-gradients", unit="state"):
        ep = episodes[int(rng.integers(len(episodes)))]
        t = int(rng.integers(2, max(3, ep.num_samples - 16)))
        env.reset(int(ep.attrs["seed"]))
        sim.begin_episode(env)
        for a in ep.actions[:t]:
            env.step(a)
        s_start, l_start = env.get_state(), learned.start(env)
        keys = policy.config.obs_keys
        obs = torch.as_tensor(np.stack([np.concatenate([ep.obs[k][j] for k in keys]) for j in (t - 1, t)]), dtype=torch.float32)
        chunk = policy.sample(obs, generator=torch.Generator().manual_seed(seed + i))
        a_norm = policy.action_normalizer.normalize(chunk)
        g_l, J_l, _, _ = obj_l.grad(l_start, a_norm)
        g_l = g_l[0].numpy()
        raw = chunk[0].double().numpy()[: obj_l.horizon]
        scale = policy.action_normalizer.half_range.double().numpy()  # d raw / d normalized

        def J_sim(actions_raw):
            states = sim.engine.rollout(s_start, actions_raw[None])[0]
            sig = task.signals(torch.as_tensor(states), prev=torch.as_tensor(s_start.vector))
            return float(phi.robustness({k: sig[k][None] for k in phi.signals}, semantics="smooth", temperature=cfg.temperature, bounds="weak"))

        J0 = J_sim(raw)
        u = g_l / (np.linalg.norm(g_l) + 1e-12)
        up, down = J_sim(raw + h_dir * u * scale), J_sim(raw - h_dir * u * scale)
        row = {"state": i, "episode_seed": int(ep.attrs["seed"]), "t": t, "phase": task.phase_of(env),
               "rho_learned": float(J_l[0]), "rho_sim": J0, "learned_grad_norm": float(np.linalg.norm(g_l)),
               "dir_derivative_sim": (up - down) / (2 * h_dir), "step_raises_sim": bool(up > J0)}
        # the learned model's prediction error against the simulator over the horizon, per
        # signal of the formula
        with torch.no_grad():
            pl = learned.rollout(l_start, chunk[:, : obj_l.horizon])
        ps = task.signals(torch.as_tensor(sim.engine.rollout(s_start, raw[None])[0]), prev=torch.as_tensor(s_start.vector))
        row["errors"] = {k: (pl[k][0].double() - ps[k]).abs().tolist() for k in sorted(phi.signals)}
        if i < full:
            frozen = task.frozen_action_dims
            for name, est in [(f"fd_{h:g}", lambda h=h: jacobian_fd(sim.engine, s_start, raw, step=h, frozen=frozen))
                              for h in steps] + [
                    ("smooth", lambda: jacobian_smooth(sim.engine, s_start, raw, sigma=1e-2, samples=samples, frozen=frozen))]:
                tt = time.time()
                states, jac = est()
                s_t = torch.tensor(states, requires_grad=True)
                sig = task.signals(s_t, prev=torch.as_tensor(s_start.vector))
                J = phi.robustness({k: sig[k][None] for k in phi.signals}, semantics="smooth", temperature=cfg.temperature, bounds="weak")
                (gs,) = torch.autograd.grad(J.sum(), s_t)
                g_sim = np.einsum("hd,hdka->ka", gs.numpy(), jac) * scale  # w.r.t. normalized actions
                g_sim[:, list(frozen)] = 0.0
                gl = g_l[: obj_l.horizon]
                row[name] = {**agreement(gl, g_sim, dims), "s": time.time() - tt}
        rows.append(row)
    return {"spec": spec, "states": n_states, "full": full, "steps": list(steps), "h_dir": h_dir, "wall_s": time.time() - t0, "rows": rows}


def _phases(rows) -> list:
    return list(dict.fromkeys(r["phase"] for r in rows))


def summarize(report: dict) -> dict:
    rows = report["rows"]
    out = {}
    for ph in _phases(rows) + ["all"]:
        rs = [r for r in rows if ph == "all" or r["phase"] == ph]
        if not rs:
            continue
        d = {"states": len(rs),
             "step_raises_sim": float(np.mean([r["step_raises_sim"] for r in rs])),
             "dir_derivative_sim_median": float(np.median([r["dir_derivative_sim"] for r in rs])),
             "learned_grad_norm_median": float(np.median([r["learned_grad_norm"] for r in rs])),
             "error_at_H_median": {k: float(np.median([r["errors"][k][-1] for r in rs])) for k in rs[0]["errors"]}}
        for name in [k for k in rs[0] if k.startswith("fd_") or k == "smooth"]:
            full = [r[name] for r in rs if name in r]
            if full:
                d[name] = {k: float(np.nanmedian([f[k] for f in full])) for k in ("cos", "sign_agree", "norm_ratio", "s")}
                d[name]["n"] = len(full)
        out[ph] = d
    return out


def write_report(report: dict, out_dir) -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summ = summarize(report)
    (out_dir / "gradients.json").write_text(jsonio.dumps({**report, "summary": summ}, indent=1))
    rows = report["rows"]
    fd_keys = [k for k in rows[0] if k.startswith("fd_") or k == "smooth"] if rows else []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    phases = _phases(rows)
    signal = sorted(rows[0]["errors"])[0] if rows else ""
    for ph in phases:
        c = [r["fd_0.01"]["cos"] for r in rows if r["phase"] == ph and "fd_0.01" in r]
        if c:
            axes[0].hist(c, bins=np.linspace(-1, 1, 21), alpha=0.6, label=f"{ph} ({len(c)})")
    axes[0].set_xlabel("cosine(learned, simulator FD 1e-2)")
    axes[0].legend(fontsize=8)
    H = len(rows[0]["errors"][signal]) if rows else 0
    for ph in phases:
        e = [r["errors"][signal] for r in rows if r["phase"] == ph]
        if e:
            axes[1].plot(range(1, H + 1), np.median(e, 0), label=ph)
    axes[1].set_xlabel("prediction step")
    axes[1].set_ylabel(f"median |{signal} learned - simulated|")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_dir / "gradients.png", dpi=120)
    plt.close(fig)
    lines = [f"# Learned vs simulated gradients: `{report['spec']}`", "",
             f"{report['states']} states ({report['full']} with full simulator gradients), wall time {report['wall_s']:.0f} s.", "",
             "| phase | states | step along learned gradient raises sim robustness | median prediction error at H | "
             + " | ".join(f"{k}: cos / sign / norm ratio" for k in fd_keys) + " |",
             "|---" * (4 + len(fd_keys)) + "|"]
    for ph, d in summ.items():
        cells = [f"{d[k]['cos']:.2f} / {d[k]['sign_agree']:.2f} / {d[k]['norm_ratio']:.2f} (n={d[k]['n']})" if k in d else "-" for k in fd_keys]
        err = ", ".join(f"{k} {v:.3g}" for k, v in d["error_at_H_median"].items())
        lines.append(f"| {ph} | {d['states']} | {100 * d['step_raises_sim']:.0f}% | {err} | " + " | ".join(cells) + " |")
    lines += ["", "![](gradients.png)", ""]
    (out_dir / "gradients.md").write_text("\n".join(lines))
    return summ
