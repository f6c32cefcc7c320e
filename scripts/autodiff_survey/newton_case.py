"""Newton (Warp-based, differentiable solvers) on the survey's scene: does robosuite's Can
MJCF load, and does a differentiable step give a finite gradient.

    python scripts/autodiff_survey/newton_case.py runs/survey [--steps 25]

Runs in its own environment (``pip install newton==1.8.0`` brings warp-lang 1.20, beside the
pinned 1.19). Loads ``can.xml`` with ``ModelBuilder.add_mjcf``, steps ``--steps`` substeps with
the semi-implicit solver under ``wp.Tape`` and takes the gradient of the can's final height
with respect to the initial body velocities. Prints each stage or the error that stopped it.
"""

import argparse
import time
from pathlib import Path


def main():
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("folder")
    p.add_argument("--steps", type=int, default=25)
    args = p.parse_args()
    import newton
    import numpy as np
    import warp as wp

    wp.config.quiet = True
    print(f"newton {newton.__version__}, warp {wp.__version__}")
    builder = newton.ModelBuilder()
    t = time.perf_counter()
    try:
        builder.add_mjcf(str(Path(args.folder) / "can.xml"))
        model = builder.finalize(device="cpu", requires_grad=True)
    except Exception as e:  # noqa: BLE001
        print(f"add_mjcf/finalize failed: {type(e).__name__}: {str(e)[:500]}")
        return
    print(f"loaded in {time.perf_counter() - t:.1f} s: {model.body_count} bodies, {model.joint_count} joints, "
          f"{model.shape_count} shapes")
    try:
        solver = newton.solvers.SolverSemiImplicit(model)
        states = [model.state(requires_grad=True) for _ in range(args.steps + 1)]
        control = model.control()
        contacts = model.collide(states[0])
        dt = 0.002
        tape = wp.Tape()
        t = time.perf_counter()
        with tape:
            for k in range(args.steps):
                states[k].clear_forces()
                solver.step(states[k], states[k + 1], control, contacts, dt)
        names = list(builder.body_label)
        can = next(i for i, n in enumerate(names) if n.endswith("/Can_main"))
        z = wp.zeros(1, dtype=float, requires_grad=True, device="cpu")

        @wp.kernel
        def height(q: wp.array(dtype=wp.transform), i: int, out: wp.array(dtype=float)):
            out[0] = wp.transform_get_translation(q[i])[2]

        with tape:
            wp.launch(height, 1, inputs=[states[-1].body_q, can], outputs=[z], device="cpu")
        tape.backward(loss=z)
        g = states[0].body_qd.grad.numpy()  # the semi-implicit solver integrates maximal coordinates
        print(f"{args.steps} semi-implicit substeps and the backward pass in {time.perf_counter() - t:.1f} s; "
              f"gradient of body {names[can] if names else can}'s final height w.r.t. the initial body velocities: "
              f"finite {bool(np.isfinite(g).all())}, norm {float(np.linalg.norm(g)):.3e}")
    except Exception as e:  # noqa: BLE001
        print(f"differentiable step failed: {type(e).__name__}: {str(e)[:500]}")


if __name__ == "__main__":
    main()
