"""Learned against simulated guidance gradients, state by state.

For each state (a demonstration's episode replayed to step t, exactly, from its seed) the
policy proposes a chunk; the gradient of the robustness objective J w.r.t. the chunk is
computed with the learned world model and with the simulator (central differences at
several step sizes, and the smoothed estimator). Reported per state: cosine similarity,
sign agreement, the norm ratio, the robustness each model predicts, and the phase (free
space, approach, grasp, transport, release for Can: ``Task.phase_of``). The cheap check needs two simulator rollouts: the simulator's
directional derivative of J along the learned gradient, and whether a step along it raises
the simulator's robustness.

``autodiff`` names a backend with an adjoint (``mjx``): its gradient by reverse mode through its
own rollout is the third column, compared with the learned one and with each finite-difference
estimate, and every full estimator gets the directional check. Rows are appended to
``rows.jsonl`` as they finish, so that a long comparison resumes where it stopped.
"""

from __future__ import annotations

import gzip
import json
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
from diffsim_guide.types import GuidanceConfig, Task
from eval.config import EvalConfig
from eval.store import packed


def _cos(a, b):
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(np.dot(a, b) / (na * nb)) if na > 0 and nb > 0 else float("nan")


def agreement(g_learned: np.ndarray, g_sim: np.ndarray, dims) -> dict:
    """Cosine, sign agreement (over the perturbed dimensions) and norm ratio of two gradients [H, A]."""
    return {"cos": _cos(g_learned.ravel(), g_sim.ravel()),
            "sign_agree": float(np.mean(np.sign(g_learned[:, dims]) == np.sign(g_sim[:, dims]))),
            "norm_ratio": float(np.linalg.norm(g_learned) / (np.linalg.norm(g_sim) + 1e-12))}


def compare(task: Task, policy, config: EvalConfig, episodes, n_states: int, full: int, steps=(1e-3, 1e-2, 5e-2),
            h_dir: float = 1e-2, samples: int = 32, seed: int = 0, autodiff: str | None = None,
            rows_file=None, first_state: int = 0, per_phase: int | None = None, sim_rows: dict | None = None) -> dict:
    """The first ``full`` states also get full simulator gradients (and ``autodiff``'s, a
    backend with an adjoint); all get the cheap check. ``config``: the world model, the formula
    and the simulator's threads. ``rows_file``: each finished row is appended there, and the
    rows already there are kept, not recomputed (a resumed comparison must ask for the same).
    ``first_state``: skip the states before it (drawn all the same, so that the states are the
    ones a whole run has): processes that share a comparison each take a range, and their
    ``rows.jsonl`` files, concatenated, resume as one. ``per_phase``: draw up to ``n_states``
    states as before, but compare (in full) only while the state's phase has fewer than this many
    rows, so that rare phases (the grasp) get as many as common ones; the other draws are
    skipped, and a row keeps the index of its draw (runs with the same seed share states).
    ``sim_rows``: the rows (by state index) of a comparison of the same states with another
    world model (the same seed, policy, formula, steps and ``per_phase``): its simulator
    gradients, which do not depend on the world model, are taken from there, not estimated again."""
    env = task.make_env()
    spec = config.spec
    cfg = GuidanceConfig(semantics="smooth", margin=None, clip=None, frozen_dims=task.frozen_action_dims)
    learned = make_dynamics("learned", task, wm=config.wm)
    sim = make_dynamics("mujoco", task, sim=config.sim)
    obj_l = Objective(policy, learned, stl.parse(spec), cfg, {s.name: s.scale for s in task.signal_table})
    phi = obj_l.formula  # robustness in signal scales, as guidance takes it
    dims = [j for j in range(task.action_dim) if j not in task.frozen_action_dims]
    adj = make_dynamics(autodiff, task, sim=config.sim) if autodiff else None
    rng = np.random.default_rng(seed)
    done = _read_rows(rows_file)
    rows = []
    counts: dict[str, int] = {}
    phases = task.comparison_phases
    if per_phase is not None:
        full = n_states
    t0 = time.time()
    for i in tqdm(range(n_states), desc="compare-gradients", unit="state"):
        ep = episodes[int(rng.integers(len(episodes)))]
        t = int(rng.integers(2, max(3, ep.num_samples - 1)))  # to the demonstration's end: its release too
        if per_phase is not None and len(counts) >= len(phases) and min(counts.values()) >= per_phase:
            break  # every phase has its rows
        if i in done:  # the same draws, so that the states after it are the same too
            rows.append(done[i])
            counts[done[i]["phase"]] = counts.get(done[i]["phase"], 0) + 1
            continue
        if i < first_state:
            continue
        env.reset(int(ep.attrs["seed"]))
        sim.begin_episode(env)
        for a in ep.actions[:t]:
            env.step(a)
        phase = task.phase_of(env)
        if per_phase is not None:
            if counts.get(phase, 0) >= per_phase:
                continue
            counts[phase] = counts.get(phase, 0) + 1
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
        row = {"state": i, "episode_seed": int(ep.attrs["seed"]), "t": t, "phase": phase,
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

            def grad_of_states(states):  # d J / d states of a rollout [H, D]
                s_t = torch.tensor(states, requires_grad=True)
                sig = task.signals(s_t, prev=torch.as_tensor(s_start.vector))
                J = phi.robustness({k: sig[k][None] for k in phi.signals}, semantics="smooth", temperature=cfg.temperature, bounds="weak")
                return torch.autograd.grad(J.sum(), s_t)[0].numpy()

            def jacobian_grad(est):  # an estimated Jacobian [H, D, H, A] -> d J / d actions [H, A]
                states, jac = est()
                return np.einsum("hd,hdka->ka", grad_of_states(states), jac)

            estimators = [(f"fd_{h:g}", lambda h=h: jacobian_grad(lambda: jacobian_fd(sim.engine, s_start, raw, step=h, frozen=frozen)))
                          for h in steps]
            estimators.append(("smooth", lambda: jacobian_grad(
                lambda: jacobian_smooth(sim.engine, s_start, raw, sigma=1e-2, samples=samples, frozen=frozen))))
            if adj is not None:
                estimators.append(("autodiff", lambda: _adjoint_grad(adj, env, raw, grad_of_states)))
            grads = {}
            reuse = _same_state(sim_rows, i, row)
            for name, est in estimators:
                if name in reuse:  # the other comparison's simulator gradient of this very state and chunk
                    old = reuse[name]
                    g_sim = np.asarray(old["g"])
                    grads[name] = g_sim
                    row[name] = {**agreement(g_l[: obj_l.horizon], g_sim, dims), "s": old["s"], "g": old["g"],
                                 "dir_derivative_sim": old["dir_derivative_sim"], "step_raises_sim": old["step_raises_sim"]}
                    continue
                tt = time.time()
                g_sim = est() * scale  # w.r.t. normalized actions
                g_sim[:, list(frozen)] = 0.0
                secs = time.time() - tt
                grads[name] = g_sim
                u_s = g_sim / (np.linalg.norm(g_sim) + 1e-12)  # the directional check along this gradient
                up_s, down_s = J_sim(raw + h_dir * u_s * scale), J_sim(raw - h_dir * u_s * scale)
                row[name] = {**agreement(g_l[: obj_l.horizon], g_sim, dims), "s": secs, "g": g_sim.tolist(),
                             "dir_derivative_sim": (up_s - down_s) / (2 * h_dir), "step_raises_sim": bool(up_s > J0)}
            if "autodiff" in grads:
                row["autodiff"]["vs"] = {k: agreement(grads["autodiff"], g, dims) for k, g in grads.items() if k != "autodiff"}
        rows.append(row)
        if rows_file is not None:
            with open(rows_file, "a") as f:
                f.write(jsonio.dumps(row) + "\n")
    return {"spec": spec, "states": n_states, "full": full, "steps": list(steps), "h_dir": h_dir, "autodiff": autodiff,
            "wall_s": time.time() - t0, "rows": rows}


def _same_state(sim_rows: dict | None, i: int, row: dict) -> dict:
    """The estimators of ``sim_rows``' row ``i`` that stored their gradient, after checking
    that it is the same draw (a comparison of other states cannot lend its gradients)."""
    other = (sim_rows or {}).get(i)
    if other is None:
        return {}
    same_chunk = bool(np.isclose(other["rho_sim"], row["rho_sim"], rtol=1e-9, atol=0.0, equal_nan=True))
    if (other["episode_seed"], other["t"]) != (row["episode_seed"], row["t"]) or not same_chunk:
        raise ValueError(f"--sim-from: state {i} there is episode {other['episode_seed']} step {other['t']}, here "
                         f"episode {row['episode_seed']} step {row['t']}: not the same comparison's states")
    return {k: v for k, v in other.items() if isinstance(v, dict) and "g" in v}


def _adjoint_grad(dyn, env, raw, grad_of_states):
    """d J / d actions [H, A] by reverse mode through the backend's own rollout (its adjoint)."""
    dyn.begin_episode(env)
    start = dyn.start(env)
    postures = None if start.posture is None else start.posture[None]
    states, pullback = start.engine.adjoint([start.state], raw[None], postures=postures)
    return pullback(grad_of_states(states[0])[None])[0]


def read_rows(path) -> list:
    """The rows a comparison wrote to ``path``, ordered by state, with the NaNs that JSON holds
    as null restored."""
    def nan(x):
        if isinstance(x, dict):
            return {k: nan(v) for k, v in x.items()}
        if isinstance(x, list):
            return [nan(v) for v in x]
        return float("nan") if x is None else x

    lines = _text(Path(path)).splitlines() if path is not None else []
    rows = []
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if n == len(lines):  # the last line of a run cut mid-write: that state is compared again
                continue
            raise ValueError(f"{path}, line {n}: not a row (torn or edited): remove it to resume") from None
        rows.append(nan(row))
    first = {r["state"]: r for r in reversed(rows)}  # a state twice (a packed run unpacked by hand): the first
    return sorted(first.values(), key=lambda r: r["state"])


def _text(path: Path) -> str:
    """A rows file's text: a committed run's packed ``rows.jsonl.gz`` (``scripts/pack_results.py``),
    then ``rows.jsonl`` (a resume's new rows); neither: ''."""
    gz = packed(path)
    text = gzip.decompress(gz.read_bytes()).decode() if gz.exists() else ""
    if text and not text.endswith("\n"):
        text += "\n"
    return text + (path.read_text() if path.exists() else "")


def _read_rows(path) -> dict:
    """The rows a previous run of the same comparison wrote, by state index."""
    return {r["state"]: r for r in read_rows(path)}


def _estimators(rows) -> list:
    """The full-gradient columns present in the rows, in order (FD steps, smooth, autodiff)."""
    return list(dict.fromkeys(k for r in rows for k in r if k.startswith("fd_") or k in ("smooth", "autodiff")))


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
        for name in _estimators(rs):
            full = [r[name] for r in rs if name in r]
            if full:
                d[name] = {k: float(np.nanmedian([f[k] for f in full])) for k in ("cos", "sign_agree", "norm_ratio", "s")}
                d[name]["n"] = len(full)
                if "step_raises_sim" in full[0]:
                    d[name]["step_raises_sim"] = float(np.mean([f["step_raises_sim"] for f in full]))
                if "vs" in full[0]:  # autodiff against each estimator
                    d[name]["vs"] = {k: {m: float(np.nanmedian([f["vs"][k][m] for f in full])) for m in ("cos", "sign_agree", "norm_ratio")}
                                     for k in full[0]["vs"]}
        out[ph] = d
    return out


def write_report(report: dict, out_dir) -> dict:
    from matplotlib.figure import Figure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summ = summarize(report)
    (out_dir / "gradients.json").write_text(jsonio.dumps({**report, "summary": summ}, indent=1))
    rows = report["rows"]
    fd_keys = _estimators(rows)
    fig = Figure(figsize=(10, 3.6))
    axes = fig.subplots(1, 2)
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
    lines = [f"# Learned vs simulated gradients: `{report['spec']}`", "",
             f"{len(report['rows'])} states ({sum(any(k in r for k in fd_keys) for r in report['rows'])} with full "
             f"simulator gradients; {report['states']} drawn at most)"
             + (f", wall time {report['wall_s']:.0f} s." if np.isfinite(report["wall_s"]) else "."), "",
             "| phase | states | step along learned gradient raises sim robustness | median prediction error at H | "
             + " | ".join(f"{k}: cos / sign / norm ratio" for k in fd_keys) + " |",
             "|---" * (4 + len(fd_keys)) + "|"]
    for ph, d in summ.items():
        cells = [f"{d[k]['cos']:.2f} / {d[k]['sign_agree']:.2f} / {d[k]['norm_ratio']:.2f} (n={d[k]['n']})" if k in d else "-" for k in fd_keys]
        err = ", ".join(f"{k} {v:.3g}" for k, v in d["error_at_H_median"].items())
        lines.append(f"| {ph} | {d['states']} | {100 * d['step_raises_sim']:.0f}% | {err} | " + " | ".join(cells) + " |")
    if fd_keys:  # the directional check and the cost of each full estimator
        lines += ["", "A step of 1e-2 along each gradient: the share of states where it raises the simulator's robustness "
                  "(MuJoCo C on the live model), and the median seconds per gradient.", "",
                  "| phase | learned | " + " | ".join(fd_keys) + " |", "|---" * (2 + len(fd_keys)) + "|"]
        for ph, d in summ.items():
            cells = [f"{100 * d[k]['step_raises_sim']:.0f}% of {d[k]['n']}, {d[k]['s']:.1f} s"
                     if k in d and "step_raises_sim" in d[k] else "-" for k in fd_keys]
            lines.append(f"| {ph} | {100 * d['step_raises_sim']:.0f}% of {d['states']} | " + " | ".join(cells) + " |")
    vs = [k for k in fd_keys if k != "autodiff"]
    if "autodiff" in fd_keys:
        lines += ["", f"The autodiff gradient ({report.get('autodiff')}) against each estimator: cos / sign / norm ratio "
                  "(medians).", "", "| phase | " + " | ".join(vs) + " |", "|---" * (1 + len(vs)) + "|"]
        for ph, d in summ.items():
            a = d.get("autodiff", {}).get("vs", {})
            cells = [f"{a[k]['cos']:.2f} / {a[k]['sign_agree']:.2f} / {a[k]['norm_ratio']:.2f}" if k in a else "-" for k in vs]
            lines.append(f"| {ph} | " + " | ".join(cells) + " |")
    lines += ["", "![](gradients.png)", ""]
    (out_dir / "gradients.md").write_text("\n".join(lines))
    return summ
