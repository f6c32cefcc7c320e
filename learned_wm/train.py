"""Training the world model on demonstration windows, with a multi-step rollout loss.

``loss="rollout"`` rolls the model over ``horizon`` steps from each window's first state and
averages the normalized squared error over every predicted step, so that errors cannot
compound unseen; ``loss="one-step"`` is the usual teacher-forced baseline.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from learned_wm.model import WorldModel, WorldModelConfig


@dataclass
class WMTrainConfig:
    steps: int = 20000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-6
    warmup_steps: int = 200
    loss: str = "rollout"  # 'rollout' | 'one-step'
    seed: int = 0
    eval_every: int = 1000
    device: str = "auto"
    time_limit_s: float | None = None  # stop (and save) after this much wall time

    def __post_init__(self):
        if self.loss not in ("rollout", "one-step"):
            raise ValueError(f"loss must be 'rollout' or 'one-step', got {self.loss!r}")


def state_windows(states: list[np.ndarray], actions: list[np.ndarray], horizon: int):
    """Windows of ``horizon`` transitions: states [N, H+1, D], actions [N, H, A].

    ``states[e][t]`` is the state before ``actions[e][t]``; an episode of T actions has T
    states here, so it yields T - horizon windows (none if shorter).
    """
    S, A = [], []
    for s, a in zip(states, actions):
        n = len(s) - horizon
        if n <= 0:
            continue
        si = np.arange(n)[:, None] + np.arange(horizon + 1)[None]
        S.append(s[si])
        A.append(a[si[:, :-1]])
    if not S:
        raise ValueError(f"no episode is longer than the horizon ({horizon} steps)")
    return torch.as_tensor(np.concatenate(S), dtype=torch.float32), torch.as_tensor(np.concatenate(A), dtype=torch.float32)


def rollout_loss(wm: WorldModel, S: torch.Tensor, A: torch.Tensor, mode: str) -> torch.Tensor:
    if mode == "rollout":
        pred = wm.rollout(S[:, 0], A)
    else:  # teacher forcing: every step from the true state
        B, H = A.shape[:2]
        pred = wm.step(S[:, :-1].reshape(B * H, -1), A.reshape(B * H, -1)).reshape(B, H, -1)
    return wm.normalized_error(pred, S[:, 1:]).mean()


def pick_device(name: str) -> torch.device:
    """'auto' -> cuda when available, else cpu; any other name as given."""
    return torch.device("cuda" if (name == "auto" and torch.cuda.is_available()) else ("cpu" if name == "auto" else name))


def train_world_model(train_states, train_actions, valid_states, valid_actions, out, config: WorldModelConfig,
                      tc: WMTrainConfig) -> dict:
    """Train; write ``out`` and ``<out>.train.json`` with train and validation curves (valid
    loss is always the multi-step rollout error, whichever loss is trained)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    dev = pick_device(tc.device)
    torch.manual_seed(tc.seed)
    S, A = state_windows(train_states, train_actions, config.horizon)
    Sv, Av = state_windows(valid_states, valid_actions, config.horizon) if valid_states else (None, None)
    wm = WorldModel(config)
    wm.fit_normalizer(S[:, 0], S[:, 1])
    wm.to(dev)
    S, A = S.to(dev), A.to(dev)
    opt = torch.optim.AdamW(wm.net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / tc.warmup_steps) * 0.5 * (1 + math.cos(math.pi * min(s, tc.steps) / tc.steps)))
    gen = torch.Generator(device=dev).manual_seed(tc.seed)
    hist = {"step": [], "loss": [], "valid_step": [], "valid_rollout": []}
    t0 = time.time()
    running = None
    step, stopped = 0, "steps"
    for step in tqdm(range(1, tc.steps + 1), desc=f"train-wm ({tc.loss})", unit="step"):
        if tc.time_limit_s is not None and time.time() - t0 > tc.time_limit_s:
            step, stopped = step - 1, "time_limit"
            break
        idx = torch.randint(0, len(S), (tc.batch_size,), device=dev, generator=gen)
        loss = rollout_loss(wm, S[idx], A[idx], tc.loss)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(wm.net.parameters(), 1.0)
        opt.step()
        sched.step()
        running = loss.item() if running is None else 0.98 * running + 0.02 * loss.item()
        if step % 50 == 0:
            hist["step"].append(step)
            hist["loss"].append(running)
        if Sv is not None and (step % tc.eval_every == 0 or step == tc.steps):
            with torch.no_grad():
                v = float(np.mean([rollout_loss(wm, Sv[i:i + 2048].to(dev), Av[i:i + 2048].to(dev), "rollout").item()
                                   for i in range(0, len(Sv), 2048)]))
            hist["valid_step"].append(step)
            hist["valid_rollout"].append(v)
    wm = wm.to("cpu").eval()
    wm.save(out, extra={"train_config": asdict(tc)})
    report = {"loss": tc.loss, "steps": step, "stopped": stopped, "final_loss": hist["loss"][-1] if hist["loss"] else None,
              "valid_rollout": hist["valid_rollout"][-1] if hist["valid_rollout"] else None,
              "wall_s": round(time.time() - t0, 1), "device": str(dev), "windows": len(S),
              "params": sum(p.numel() for p in wm.net.parameters())}
    out.with_suffix(".train.json").write_text(json.dumps({**report, "history": hist}, indent=1))
    plot_history(hist, out.with_suffix(".loss.png"), f"world model ({tc.loss} loss)")
    return report


def plot_history(hist: dict, path, title: str) -> None:
    """Training loss and validation 16-step rollout error against step (skipped without matplotlib)."""
    try:
        import matplotlib
    except ImportError:
        return
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(hist["step"], hist["loss"], label="train loss (smoothed)")
    if hist["valid_rollout"]:
        ax.plot(hist["valid_step"], hist["valid_rollout"], "o-", label="valid: rollout error")
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("normalized squared error")
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
