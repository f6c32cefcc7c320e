"""The action-only diffusion policy: configuration, reverse steps, sampling.

The policy is pi(a_{t:t+H} | o_{t-To+1:t}): it generates a chunk of H actions from the last
To observations; it predicts no states. The normalizer and the configuration live inside
the checkpoint (``diffsim_guide.checkpoint``), so a loaded checkpoint is self-contained.

Every reverse step is exposed as ``(mean, std)`` with ``a^{k-1} = mean + std * noise`` so a
guidance term can be added between the mean and the noise (``sample(..., guide=...)``);
plain and guided sampling share this one loop. The coefficients come from diffusers'
DDPMScheduler / DDIMScheduler and are checked against their ``step()`` in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import torch
from torch import nn

from diffsim_guide.policy.networks import ConditionalUnet1D, MLPDenoiser
from diffsim_guide.policy.normalizer import MinMaxNormalizer


@dataclass
class PolicyConfig:
    obs_keys: tuple = ()  # the task's observation keys, concatenated in this order
    obs_dim: int = 0  # their total size
    action_dim: int = 0
    obs_horizon: int = 2  # To
    horizon: int = 16  # H, the prediction horizon
    n_action_steps: int = 8  # executed per chunk
    denoiser: str = "unet"  # 'unet' | 'mlp'
    down_dims: tuple = (48, 96, 192)
    kernel_size: int = 5
    n_groups: int = 8
    step_embed_dim: int = 64
    mlp_hidden: int = 512
    mlp_layers: int = 4
    num_train_timesteps: int = 100
    beta_schedule: str = "squaredcos_cap_v2"
    prediction_type: str = "epsilon"
    clip_sample: bool = True
    sampler: str = "ddpm"  # 'ddpm' | 'ddim'
    num_inference_steps: int = 16  # for DDIM; DDPM always uses every training step

    def __post_init__(self):
        self.obs_keys = tuple(self.obs_keys)
        self.down_dims = tuple(self.down_dims)
        if self.denoiser not in ("unet", "mlp"):
            raise ValueError(f"denoiser must be 'unet' or 'mlp', got {self.denoiser!r}")
        if self.sampler not in ("ddpm", "ddim"):
            raise ValueError(f"sampler must be 'ddpm' or 'ddim', got {self.sampler!r}")
        if self.obs_dim < 1 or self.action_dim < 1:
            raise ValueError(f"obs_dim and action_dim must be positive, got {self.obs_dim} and {self.action_dim}")
        if not 0 < self.n_action_steps <= self.horizon:
            raise ValueError("n_action_steps must be in [1, horizon]")

    # fields that change the weights' meaning; sampler settings may differ at load time
    ARCH_FIELDS = ("obs_keys", "obs_dim", "action_dim", "obs_horizon", "horizon", "denoiser", "down_dims",
                   "kernel_size", "n_groups", "step_embed_dim", "mlp_hidden", "mlp_layers", "num_train_timesteps",
                   "beta_schedule", "prediction_type")


@dataclass
class StepInfo:
    """What a guidance callback sees at one reverse step (normalized action space)."""

    index: int  # 0 .. num_steps-1, in sampling order
    num_steps: int
    timestep: int  # the diffusion timestep k
    sample: torch.Tensor  # a^k  [B, H, A]
    pred_x0: torch.Tensor  # the predicted clean chunk  [B, H, A]
    mean: torch.Tensor  # the step's mean  [B, H, A]
    std: float
    next_sample: torch.Tensor | None = None  # a^{k-1}, set by the sampling loop


class DiffusionPolicy(nn.Module):
    def __init__(self, config: PolicyConfig):
        super().__init__()
        self.config = config
        c = config
        cond_dim = c.obs_dim * c.obs_horizon
        self.model: nn.Module
        if c.denoiser == "unet":
            self.model = ConditionalUnet1D(c.action_dim, cond_dim, c.down_dims, c.step_embed_dim, c.kernel_size, c.n_groups)
        else:
            self.model = MLPDenoiser(c.action_dim, c.horizon, cond_dim, c.mlp_hidden, c.mlp_layers, c.step_embed_dim)
        self.obs_normalizer = MinMaxNormalizer(c.obs_dim)
        self.action_normalizer = MinMaxNormalizer(c.action_dim)
        self.train_scheduler = make_scheduler(c, "ddpm")

    # -- training ----------------------------------------------------------------------------
    def loss(self, obs: torch.Tensor, actions: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """obs: [B, To, Do] raw, actions: [B, H, A] raw -> epsilon-prediction MSE."""
        cond = self.obs_normalizer.normalize(obs).flatten(1)
        x0 = self.action_normalizer.normalize(actions)
        noise = torch.randn(x0.shape, generator=generator, device=x0.device)
        k = torch.randint(0, self.config.num_train_timesteps, (x0.shape[0],), generator=generator, device=x0.device)
        xk = self.train_scheduler.add_noise(x0, noise, k)
        return nn.functional.mse_loss(self.model(xk, k, cond), noise)

    # -- sampling ----------------------------------------------------------------------------
    def sample(
        self,
        obs: torch.Tensor,
        *,
        generator: torch.Generator | list[torch.Generator | None] | None = None,
        num_samples: int = 1,
        guide: Callable[[StepInfo], torch.Tensor | None] | None = None,
        sampler: str | None = None,
        num_inference_steps: int | None = None,
        branch_at: int | None = None,
    ) -> torch.Tensor:
        """obs: [To, Do] or [B, To, Do] raw observations -> actions [B*num_samples, H, A] raw.

        ``guide(info)`` may return a tensor added to the step's mean (normalized units).
        ``branch_at``: from that reverse step (an index in sampling order) on, the batch also
        carries an unguided copy of every sample, drawn with the same noise; the result is then
        ``[2B, H, A]``, the guided samples first, and the first B rows are exactly what the call
        without ``branch_at`` returns (the generator is drawn from the same way). The copies are
        what the policy itself would have sampled: the guided chunk's reference.

        ``generator``: one generator for the whole batch, or a list of one per observation row
        (lockstep evaluation: many episodes in one call). With a list, row i's noise is drawn
        from generator i exactly as a call on row i alone draws it, so each row's samples equal
        that call's up to the batched network's rounding.
        """
        c = self.config
        if obs.ndim == 2:
            obs = obs[None]
        if obs.shape[1:] != (c.obs_horizon, c.obs_dim):
            raise ValueError(f"obs must be [B, {c.obs_horizon}, {c.obs_dim}], got {list(obs.shape)}")
        if isinstance(generator, (list, tuple)) and len(generator) != obs.shape[0]:
            raise ValueError(f"one generator per observation row: {len(generator)} for {obs.shape[0]} rows")
        obs = obs.repeat_interleave(num_samples, 0)
        cond = self.obs_normalizer.normalize(obs.to(self.action_normalizer.center)).flatten(1)
        B = cond.shape[0]
        x = _randn((B, c.horizon, c.action_dim), generator, cond.device)
        for info in self.reverse_steps(x, cond, sampler=sampler, num_inference_steps=num_inference_steps,
                                       branch_at=branch_at):
            mean = info.mean
            if guide is not None:
                delta = guide(info)
                if delta is not None:
                    mean = mean + delta
            noise: torch.Tensor | float = 0.0
            if info.std > 0:
                noise = _randn((B, *mean.shape[1:]), generator, mean.device)
                if mean.shape[0] > B:  # the unguided copies share the noise
                    noise = noise.repeat(mean.shape[0] // B, 1, 1)
            x = mean + info.std * noise
            info.next_sample = x  # read by reverse_steps
        return self.action_normalizer.unnormalize(x)

    def num_reverse_steps(self, sampler: str | None = None) -> int:
        """How many reverse steps ``sample`` takes (DDPM: every training step)."""
        c = self.config
        return c.num_train_timesteps if (sampler or c.sampler) == "ddpm" else c.num_inference_steps

    def reverse_steps(self, x: torch.Tensor, cond: torch.Tensor, sampler=None, num_inference_steps=None,
                      branch_at: int | None = None):
        """Yield a ``StepInfo`` per reverse step; the caller sets ``info.next_sample``. From step
        ``branch_at`` on, the batch is ``[x, copy of x]`` (see ``sample``)."""
        c = self.config
        sched = make_scheduler(c, sampler or c.sampler, num_inference_steps or c.num_inference_steps)
        steps = list(sched.timesteps.tolist())
        for i, k in enumerate(steps):
            if i == branch_at:
                x, cond = torch.cat([x, x]), torch.cat([cond, cond])
            with torch.no_grad():
                eps = self.model(x, k, cond)
            mean, std, x0 = step_mean_std(sched, eps, k, x, clip=c.clip_sample)
            info = StepInfo(i, len(steps), int(k), x, x0, mean, std)
            yield info
            if info.next_sample is None:
                raise RuntimeError("reverse_steps: the caller set no next_sample")
            x = info.next_sample


def _randn(shape: tuple, generator, device) -> torch.Tensor:
    """Standard normal noise of ``shape``; with a list of generators, block i of the first axis
    (of ``shape[0] // len(generators)`` rows) is drawn from generator i."""
    if not isinstance(generator, (list, tuple)):
        return torch.randn(shape, generator=generator, device=device)
    rows = shape[0] // len(generator)
    return torch.cat([torch.randn((rows, *shape[1:]), generator=g, device=device) for g in generator])


def make_scheduler(c: PolicyConfig, kind: str, num_inference_steps: int | None = None):
    from diffusers import DDIMScheduler, DDPMScheduler

    common = dict(num_train_timesteps=c.num_train_timesteps, beta_schedule=c.beta_schedule,
                  prediction_type=c.prediction_type, clip_sample=c.clip_sample)
    s: Any  # diffusers' schedulers carry their attributes in decorated configs the checker does not see
    if kind == "ddpm":
        s = DDPMScheduler(variance_type="fixed_small", **common)
        s.set_timesteps(c.num_train_timesteps)
    elif kind == "ddim":
        s = DDIMScheduler(set_alpha_to_one=True, steps_offset=0, **common)
        s.set_timesteps(num_inference_steps or c.num_inference_steps)
    else:
        raise ValueError(f"sampler must be 'ddpm' or 'ddim', got {kind!r}")
    return s


def step_mean_std(sched, eps: torch.Tensor, k: int, x: torch.Tensor, clip: bool = True):
    """One reverse step of ``sched`` split into ``(mean, std, pred_x0)``, epsilon prediction.

    DDPM: the posterior mean of q(a^{k-1} | a^k, a^0_hat) and its fixed-small std.
    DDIM (eta = 0): deterministic, std = 0.
    """
    from diffusers import DDIMScheduler

    ac = sched.alphas_cumprod.to(x.dtype)
    a_t = ac[k]
    x0 = (x - (1 - a_t).sqrt() * eps) / a_t.sqrt()
    if clip:
        x0 = x0.clamp(-1.0, 1.0)
    if isinstance(sched, DDIMScheduler):
        ddim: Any = sched  # (its attributes: make_scheduler)
        prev = k - ddim.config.num_train_timesteps // ddim.num_inference_steps
        a_prev = ac[prev] if prev >= 0 else ddim.final_alpha_cumprod.to(x.dtype)
        return a_prev.sqrt() * x0 + (1 - a_prev).sqrt() * eps, 0.0, x0
    prev = k - 1
    a_prev = ac[prev] if prev >= 0 else torch.tensor(1.0, dtype=x.dtype)
    beta = 1 - a_t / a_prev
    mean = (a_prev.sqrt() * beta / (1 - a_t)) * x0 + ((1 - beta).sqrt() * (1 - a_prev) / (1 - a_t)) * x
    var = ((1 - a_prev) / (1 - a_t) * beta).clamp(min=1e-20)
    return mean, (float(var.sqrt()) if k > 0 else 0.0), x0
