"""diffsim-guide: inference-time STL guidance for action-only diffusion policies.

The library is task-agnostic: the dynamics interface (``diffsim_guide.dynamics``), the
diffusion policy (``diffsim_guide.policy``), the guided sampler and baselines
(``diffsim_guide.guidance``). The command line (``diffsim_guide.cli``) is the one place that
wires the Can task (``eval``) into it.
"""

__version__ = "0.1.0"
