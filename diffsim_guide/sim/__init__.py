"""The simulator reference: robosuite's controllers over batched MuJoCo worlds, and gradients.

``controller.py`` (OSC_POSE and gripper, batched numpy), ``mujoco_engine.py`` (the C engine),
``gradients.py`` (finite differences and Gaussian smoothing in a torch.autograd.Function),
``backend.py`` (the ``mujoco`` dynamics backend).
"""
