"""The learned MLP world model: data windows, training, differentiable rollout.

Knows nothing of MuJoCo or the task: it sees state vectors and actions.
"""

from learned_wm.model import IncompatibleWorldModel, WorldModel, WorldModelConfig
from learned_wm.train import WMTrainConfig, state_windows, train_world_model

__all__ = ["IncompatibleWorldModel", "WMTrainConfig", "WorldModel", "WorldModelConfig", "state_windows", "train_world_model"]
