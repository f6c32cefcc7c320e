"""Training the diffusion policy: windows of demonstrations, EMA, AdamW, cosine schedule.

Resumable: ``<out>.last.pt`` holds weights, EMA, optimizer, scheduler, step and the loss
history; ``resume=True`` continues from it. The EMA weights are what ``<out>`` ships.
"""

from __future__ import annotations

import copy
import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from diffsim_guide import jsonio
from diffsim_guide.checkpoint import load_plain, save_trained
from diffsim_guide.device import pick_device
from diffsim_guide.policy.diffusion import DiffusionPolicy, PolicyConfig
from learned_wm.train import TrainingRun

log = logging.getLogger(__name__)


@dataclass
class TrainConfig(TrainingRun):
    """The policy's training run: the shared schedule (``learned_wm.train.TrainingRun``) with the
    policy's own learning rate and warmup, and an EMA of the weights."""

    lr: float = 1e-4
    warmup_steps: int = 500
    device: str = "auto"
    ema_max_decay: float = 0.9999
    ema_power: float = 0.75


def chunk_windows(obs_list: list[np.ndarray], act_list: list[np.ndarray], obs_horizon: int, horizon: int,
                  clean_list: list[np.ndarray] | None = None):
    """All training windows: obs [N, To, Do] and action chunks [N, H, A].

    Window t of an episode takes observations t-To+1..t (the first repeated before the start)
    and actions t..t+H-1 (the last repeated after the end), as Diffusion Policy pads. With
    ``clean_list`` (per episode, per step: the executed action was the label), only windows
    whose H steps were all executed clean are kept (see ``eval.demos.DemoNoise``).
    """
    O, A = [], []
    for e, (obs, act) in enumerate(zip(obs_list, act_list)):
        T = len(act)
        oi = np.clip(np.arange(T)[:, None] + np.arange(-obs_horizon + 1, 1)[None], 0, T - 1)
        ai = np.clip(np.arange(T)[:, None] + np.arange(horizon)[None], 0, T - 1)
        if clean_list is not None:
            keep = np.asarray(clean_list[e], bool)[ai].all(1)
            oi, ai = oi[keep], ai[keep]
        O.append(obs[oi])
        A.append(act[ai])
    return torch.as_tensor(np.concatenate(O), dtype=torch.float32), torch.as_tensor(np.concatenate(A), dtype=torch.float32)


class EMA:
    """Exponential moving average of weights with Diffusion Policy's warm-up schedule."""

    def __init__(self, model: torch.nn.Module, power: float, max_decay: float):
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.power, self.max_decay, self.step = power, max_decay, 0

    @torch.no_grad()
    def update(self, model: torch.nn.Module):
        self.step += 1
        decay = min(self.max_decay, max(0.0, 1 - (1 + self.step) ** -self.power))
        ema: list[torch.Tensor] = list(self.model.parameters())
        params = [p.detach() for p in model.parameters()]
        torch._foreach_mul_(ema, decay)
        torch._foreach_add_(ema, params, alpha=1 - decay)
        for e, b in zip(self.model.buffers(), model.buffers()):
            e.copy_(b)


def train_policy(train_obs, train_act, valid_obs, valid_act, out, config: PolicyConfig, tc: TrainConfig, resume: bool = False,
                 train_clean=None, valid_clean=None, task: str | None = None) -> dict:
    """Train on per-episode arrays (obs [T, Do], actions [T, A]); write ``out`` (EMA policy),
    ``<out>.last.pt`` (resume state), ``<out>.loss.png`` and ``<out>.train.json``.
    ``*_clean``: per-episode step masks for ``chunk_windows`` (None: every window). ``task``: the
    task's name, recorded in the checkpoint (``checkpoint.load`` checks it)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    last = out.with_suffix(".last.pt")
    dev = pick_device(tc.device)
    torch.manual_seed(tc.seed)
    O, A = chunk_windows(train_obs, train_act, config.obs_horizon, config.horizon, train_clean)
    Ov, Av = chunk_windows(valid_obs, valid_act, config.obs_horizon, config.horizon, valid_clean) if valid_obs else (None, None)
    policy = DiffusionPolicy(config)
    policy.obs_normalizer.fit(O[:, -1])
    policy.action_normalizer.fit(A.flatten(0, 1))
    policy.to(dev)
    # fused: one kernel for the whole update on a GPU, where the small models are launch-bound
    opt = torch.optim.AdamW(policy.model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay, fused=dev.type == "cuda")
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda s: min(1.0, (s + 1) / tc.warmup_steps) * 0.5 * (1 + math.cos(math.pi * min(s, tc.steps) / tc.steps)))
    ema = EMA(policy, tc.ema_power, tc.ema_max_decay)
    history: dict[str, list] = {"step": [], "loss": [], "valid_step": [], "valid_loss": []}
    step = 0
    run = _run_record(config, tc)
    if resume and last.exists():
        st = load_plain(last, map_location=dev, what="training state")
        _check_resume(st, config, tc, last)
        policy.load_state_dict(st["policy"])
        ema.model.load_state_dict(st["ema"])
        ema.step = st["ema_step"]
        opt.load_state_dict(st["opt"])
        sched.load_state_dict(st["sched"])
        step, history = st["step"], st["history"]
        torch.set_rng_state(st["rng"])
        log.info("resumed from %s at step %d", last, step)
    O, A = O.to(dev), A.to(dev)
    gen = torch.Generator(device=dev).manual_seed(tc.seed + step)
    t0 = time.time()
    bar = tqdm(total=tc.steps, initial=step, desc="train-policy", unit="step")
    running = None
    stopped = "steps"
    while step < tc.steps:
        if tc.time_limit_s is not None and time.time() - t0 > tc.time_limit_s:
            stopped = "time_limit"
            log.warning("time limit %.0f s reached at step %d of %d", tc.time_limit_s, step, tc.steps)
            break
        idx = torch.randint(0, len(O), (tc.batch_size,), device=dev, generator=gen)
        loss = policy.loss(O[idx], A[idx], generator=gen)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        ema.update(policy)
        step += 1
        # kept on the device and read every 50 steps: a read per step would wait for the GPU
        running = loss.detach() if running is None else 0.98 * running + 0.02 * loss.detach()
        if step % 50 == 0:
            history["step"].append(step)
            history["loss"].append(float(running))
            bar.set_postfix(loss=f"{history['loss'][-1]:.4f}")
            _check_finite(history["loss"][-1], step)
        if Ov is not None and Av is not None and (step % tc.eval_every == 0 or step == tc.steps):
            history["valid_step"].append(step)
            history["valid_loss"].append(_valid_loss(ema.model, Ov.to(dev), Av.to(dev), tc.seed))
        if step % tc.eval_every == 0 or step == tc.steps:
            _save_last(last, policy, ema, opt, sched, step, history, run)
        bar.update(1)
    bar.close()
    if running is not None:
        _check_finite(float(running), step)  # before anything is written as if it were good
    if stopped == "time_limit":
        _save_last(last, policy, ema, opt, sched, step, history, run)
    final = ema.model.to("cpu")
    report = {"steps": step, "stopped": stopped, "final_loss": history["loss"][-1] if history["loss"] else None,
              "valid_loss": history["valid_loss"][-1] if history["valid_loss"] else None,
              "wall_s": round(time.time() - t0, 1), "device": str(dev),
              "params": sum(p.numel() for p in final.parameters()), "windows": len(O)}  # the denoiser's (the normalizers hold buffers)
    save_trained(out, "diffusion_policy", final, report, history, "policy: epsilon MSE",
                 extra={"train_config": asdict(tc), "steps": step, **({"task": task} if task else {})})
    return report


def _check_finite(loss: float, step: int) -> None:
    if not math.isfinite(loss):
        raise FloatingPointError(f"the training loss is {loss} at step {step}: the run is stopped and no checkpoint "
                                 "is written (check the data, or lower --lr)")


# TrainConfig fields a resumed run may change: where it runs, for how long this time, and to which step
RESUME_FREE = ("device", "time_limit_s", "steps")


def _run_record(config: PolicyConfig, tc: TrainConfig) -> dict:
    """What the resume state records of the run: the policy's and the training's configuration."""
    return jsonio.finite({"policy": asdict(config),
                          "train": {k: v for k, v in asdict(tc).items() if k not in RESUME_FREE}})


def _check_resume(st: dict, config: PolicyConfig, tc: TrainConfig, last) -> None:
    """Refuse to continue a run with other settings than it started with (every field of the policy's
    and the training's configuration but ``RESUME_FREE``), or one whose state records none."""
    old, new = st.get("run"), _run_record(config, tc)
    if old is None:
        raise ValueError(f"{last} records no configuration (written before resumes were checked): its steps' "
                         "settings are unknown, so it is not resumed; start again without --resume")
    diff = [f"{part}.{k}: {old[part].get(k)!r} there, {v!r} now" for part in ("policy", "train")
            for k, v in new[part].items() if old[part].get(k) != v]
    if diff:
        raise ValueError(f"--resume with other settings than {last} ({'; '.join(diff[:4])}"
                         f"{' ...' if len(diff) > 4 else ''}): continue it with the same options, or start again")


def _save_last(last, policy, ema, opt, sched, step, history, run: dict):
    torch.save({"policy": policy.state_dict(), "ema": ema.model.state_dict(), "ema_step": ema.step,
                "opt": opt.state_dict(), "sched": sched.state_dict(), "step": step, "history": history,
                "rng": torch.get_rng_state(), "run": run}, last)


@torch.no_grad()
def _valid_loss(policy, O, A, seed: int, n: int = 4096) -> float:
    g = torch.Generator(device=O.device).manual_seed(seed)
    idx = torch.randint(0, len(O), (min(n, len(O)),), device=O.device, generator=g)
    return float(policy.loss(O[idx], A[idx], generator=g))
