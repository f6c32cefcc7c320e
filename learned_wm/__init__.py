"""The learned MLP world model: data windows, training, differentiable rollout, prediction errors.

Knows nothing of MuJoCo or of any task: it sees state vectors and actions, and reports the
errors of the signals it is told.
"""

from learned_wm.model import WorldModel, WorldModelConfig
from learned_wm.train import WMTrainConfig, state_windows, train_world_model

__all__ = ["WMTrainConfig", "WorldModel", "WorldModelConfig", "state_windows", "train_world_model"]
