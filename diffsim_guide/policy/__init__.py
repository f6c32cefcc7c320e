"""The action-only diffusion policy: denoisers, normalizer, sampling, training."""

from diffsim_guide.policy.diffusion import (
    ActionQueue,
    DiffusionPolicy,
    IncompatibleCheckpoint,
    PolicyConfig,
    StepInfo,
)

__all__ = ["ActionQueue", "DiffusionPolicy", "IncompatibleCheckpoint", "PolicyConfig", "StepInfo"]
