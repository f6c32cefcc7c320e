"""diffsim-guide: inference-time STL guidance for action-only diffusion policies.

The library, below any task: the types that cross module borders (``diffsim_guide.types``),
the dynamics registry and its backends (``diffsim_guide.dynamics``), the simulator engines and
gradient estimators (``diffsim_guide.sim``), the diffusion policy (``diffsim_guide.policy``),
the guided sampler and baselines (``diffsim_guide.guidance``) and checkpoints
(``diffsim_guide.checkpoint``). It never imports ``eval``: the command line, the runner and
the tasks live there.
"""

__version__ = "0.1.0"
