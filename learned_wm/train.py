"""Training the world model on demonstration windows, with a multi-step rollout loss.

``loss="rollout"`` rolls the model over ``horizon`` steps from each window's first state and
averages the normalized squared error over every predicted step, so that errors cannot
compound unseen; ``loss="one-step"`` is the usual teacher-forced baseline.

``contact_weight``: windows in which the hand touches the object at some state (the task's
``contact``: the grasp, the carry, the release) are drawn this many times as often as the
others, so that the few steps where the object's motion depends on the actions weigh as much
in the fit as the many where it rests.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch
from tqdm import tqdm

from learned_wm.model import WorldModel, WorldModelConfig


@dataclass
class TrainingRun:
    """What every training run here shares (the world model's and the policy's): AdamW with a
    warmup and a cosine schedule over ``steps``, a validation every ``eval_every`` steps."""

    steps: int = 20000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-6
    warmup_steps: int = 200
    seed: int = 0
    eval_every: int = 1000
    device: str = "cpu"  # a torch device name
    time_limit_s: float | None = None  # stop (and save) after this much wall time

    def __post_init__(self):
        if self.steps < 1 or self.batch_size < 1 or not self.lr > 0:
            raise ValueError(f"steps and batch size must be at least 1 and lr positive, got steps={self.steps}, "
                             f"batch_size={self.batch_size}, lr={self.lr}")


@dataclass
class WMTrainConfig(TrainingRun):
    loss: str = "rollout"  # 'rollout' | 'one-step'
    contact_weight: float = 1.0  # how much more often a window with contact is drawn (1: uniformly)

    def __post_init__(self):
        if self.loss not in ("rollout", "one-step"):
            raise ValueError(f"loss must be 'rollout' or 'one-step', got {self.loss!r}")
        if not (math.isfinite(self.contact_weight) and self.contact_weight >= 1.0):
            raise ValueError(f"contact_weight must be a finite number >= 1, got {self.contact_weight!r}")
        super().__post_init__()


def state_windows(states: list[np.ndarray], actions: list[np.ndarray], horizon: int, flags: list[np.ndarray] | None = None):
    """Windows of ``horizon`` transitions: states [N, H+1, D], actions [N, H, A] (and with
    ``flags``, one bool array per episode's states, whether any of a window's states is flagged [N]).

    ``states[e][t]`` is the state before ``actions[e][t]``; an episode of T actions has T
    states here, so it yields T - horizon windows (none if shorter).
    """
    S, A, F = [], [], []
    for e, (s, a) in enumerate(zip(states, actions)):
        n = len(s) - horizon
        if n <= 0:
            continue
        si = np.arange(n)[:, None] + np.arange(horizon + 1)[None]
        S.append(s[si])
        A.append(a[si[:, :-1]])
        if flags is not None:
            F.append(np.asarray(flags[e], bool)[si].any(1))
    if not S:
        raise ValueError(f"no episode is longer than the horizon ({horizon} steps)")
    windows = torch.as_tensor(np.concatenate(S), dtype=torch.float32), torch.as_tensor(np.concatenate(A), dtype=torch.float32)
    return windows if flags is None else (*windows, torch.as_tensor(np.concatenate(F)))


def rollout_loss(wm: WorldModel, S: torch.Tensor, A: torch.Tensor, mode: str) -> torch.Tensor:
    if mode == "rollout":
        pred = wm.rollout(S[:, 0], A)
    else:  # teacher forcing: every step from the true state
        B, H = A.shape[:2]
        pred = wm.step(S[:, :-1].reshape(B * H, -1), A.reshape(B * H, -1)).reshape(B, H, -1)
    return wm.normalized_error(pred, S[:, 1:]).mean()


def train_world_model(train_states, train_actions, valid_states, valid_actions, config: WorldModelConfig,
                      tc: WMTrainConfig, contact=None, init: WorldModel | None = None) -> tuple[WorldModel, dict, dict]:
    """Train on per-episode arrays (states [T, D], actions [T, A]) -> (model on the CPU, report,
    loss history). The validation loss is always the multi-step rollout error, whichever loss is
    trained. ``contact``: the task's ``contact`` (states [T, D] -> bool [T]), which
    ``tc.contact_weight`` weighs. ``init``: a trained model to go on from (fine-tuning: its
    weights and its normalizer, which is not refitted; ``config`` must be its own). Writes
    nothing: ``diffsim_guide.checkpoint.save_trained`` does."""
    if config.horizon < 1:
        raise ValueError(f"the world model's horizon must be at least 1 step, got {config.horizon}")
    if tc.contact_weight != 1.0 and contact is None:
        raise ValueError("contact_weight needs the task's contact test")
    dev = torch.device(tc.device)
    torch.manual_seed(tc.seed)
    weights = None
    if tc.contact_weight != 1.0:
        S, A, touching = state_windows(train_states, train_actions, config.horizon, [contact(s) for s in train_states])
        weights = torch.where(touching, tc.contact_weight, 1.0).to(dev)
    else:
        S, A = state_windows(train_states, train_actions, config.horizon)
    Sv, Av = state_windows(valid_states, valid_actions, config.horizon) if valid_states else (None, None)
    if init is not None:
        if replace(init.config, horizon=config.horizon) != config:
            raise ValueError(f"the model to fine-tune has configuration {init.config}, not {config}")
        wm = WorldModel(config)
        wm.load_state_dict(init.state_dict())
    else:
        wm = WorldModel(config)
        wm.fit_normalizer(S[:, 0], S[:, 1])
    wm.to(dev)
    S, A = S.to(dev), A.to(dev)
    opt = torch.optim.AdamW(wm.net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / tc.warmup_steps) * 0.5 * (1 + math.cos(math.pi * min(s, tc.steps) / tc.steps)))
    gen = torch.Generator(device=dev).manual_seed(tc.seed)
    hist: dict[str, list] = {"step": [], "loss": [], "valid_step": [], "valid_loss": []}
    t0 = time.time()
    running = None
    step, stopped = 0, "steps"
    for step in tqdm(range(1, tc.steps + 1), desc=f"train-wm ({tc.loss})", unit="step"):
        if tc.time_limit_s is not None and time.time() - t0 > tc.time_limit_s:
            step, stopped = step - 1, "time_limit"
            break
        if weights is None:
            idx = torch.randint(0, len(S), (tc.batch_size,), device=dev, generator=gen)
        else:
            idx = torch.multinomial(weights, tc.batch_size, replacement=True, generator=gen)
        loss = rollout_loss(wm, S[idx], A[idx], tc.loss)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(wm.net.parameters(), 1.0)
        opt.step()
        sched.step()
        value = loss.item()
        if not math.isfinite(value):
            raise FloatingPointError(f"the training loss is {value} at step {step}: the run is stopped and no "
                                     "checkpoint is written (check the data, or lower --lr)")
        running = value if running is None else 0.98 * running + 0.02 * value
        if step % 50 == 0:
            hist["step"].append(step)
            hist["loss"].append(running)
        if Sv is not None and Av is not None and (step % tc.eval_every == 0 or step == tc.steps):
            with torch.no_grad():
                v = float(np.mean([rollout_loss(wm, Sv[i:i + 2048].to(dev), Av[i:i + 2048].to(dev), "rollout").item()
                                   for i in range(0, len(Sv), 2048)]))
            hist["valid_step"].append(step)
            hist["valid_loss"].append(v)
    wm = wm.to("cpu").eval()
    report = {"loss": tc.loss, "steps": step, "stopped": stopped, "final_loss": hist["loss"][-1] if hist["loss"] else None,
              "valid_rollout": hist["valid_loss"][-1] if hist["valid_loss"] else None,
              "wall_s": round(time.time() - t0, 1), "device": str(dev), "windows": len(S),
              "contact_windows": None if weights is None else int(touching.sum()),
              "params": sum(p.numel() for p in wm.net.parameters()), "fine_tuned": init is not None,
              "train_config": asdict(tc)}
    return wm, report, hist
