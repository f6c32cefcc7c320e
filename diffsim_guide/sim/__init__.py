"""The simulator reference: robosuite's controllers over batched MuJoCo worlds, and gradients.

``controller.py`` (OSC_POSE and gripper, batched numpy), ``compiled.py`` (the same per world,
numba), ``mujoco_engine.py`` (the C engine), ``warp_engine.py`` (MuJoCo Warp, the controller as
a Warp kernel; optional), ``gradients.py`` (finite differences and Gaussian smoothing in a
torch.autograd.Function), ``backend.py`` (the ``mujoco`` and ``warp`` dynamics backends).
"""
