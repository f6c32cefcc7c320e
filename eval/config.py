"""The harness's configuration: everything an evaluation worker needs to build its policy,
dynamics and environment, with the library's ``GuidanceConfig`` and ``SimConfig`` nested in it,
saved whole in every run's ``setup.json``."""

from __future__ import annotations

from dataclasses import dataclass, field

from diffsim_guide.types import GuidanceConfig, SimConfig, check_finite


@dataclass
class EvalConfig:
    """Everything an evaluation worker needs to build its policy, dynamics and environment."""

    task: str = "can"
    policy: str = "checkpoints/policy.pt"
    wm: str | None = "checkpoints/wm.pt"
    spec: str = "G(can_tilt_deg < 5)"
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    sampler: str | None = None  # override the checkpoint's sampler ('ddpm' | 'ddim')
    # guide (and rank) from the first step ('always'), or only while the task is in a phase of
    # its own (Can: 'transport', once the can is lifted)
    guide_during: str = "always"
    horizon_steps: int | None = None  # None: the task's
    # world-model data collection (eval/rollouts.py): keep each episode's state vectors and
    # executed actions, and add Gaussian noise of this std to the executed actions that
    # guidance may change (not the frozen ones)
    record: bool = False
    action_noise: float = 0.0
    score: tuple = ()  # more formulas every episode is scored against, beside ``spec`` (a suite's)

    def __post_init__(self):
        if isinstance(self.guidance, dict):
            self.guidance = GuidanceConfig(**self.guidance)
        if isinstance(self.sim, dict):
            self.sim = SimConfig(**self.sim)
        self.score = tuple(str(s) for s in self.score)
        if self.sampler not in (None, "ddpm", "ddim"):
            raise ValueError(f"sampler must be 'ddpm' or 'ddim', got {self.sampler!r}")
        check_finite("action_noise", self.action_noise, 0.0)
        if self.horizon_steps is not None and self.horizon_steps < 1:
            raise ValueError(f"horizon_steps must be at least 1, got {self.horizon_steps}")
