"""The action-only diffusion policy: denoisers, normalizer, sampling, training."""

from diffsim_guide.policy.diffusion import DiffusionPolicy, PolicyConfig, StepInfo

__all__ = ["DiffusionPolicy", "PolicyConfig", "StepInfo"]
