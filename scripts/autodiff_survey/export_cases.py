"""Cases for the autodiff survey (issue 21), from the project's own environment.

    python scripts/autodiff_survey/export_cases.py [--states 10] --out runs/survey

Writes ``OUT/can.mjb`` (the physics model the engines step: robosuite's Can scene with the
parked objects switched off, MuJoCo 3.9's binary format), ``OUT/can.xml`` (robosuite's own XML
of the scene, for engines on another MuJoCo version) and ``OUT/cases.npz``: per case (a state
of a shipped validation demonstration, 16 random actions), the start (qpos, qvel,
qacc_warmstart), the controls the ported OSC_POSE and gripper controllers apply at every physics
substep under those actions, and MuJoCo C's qpos after every substep. A candidate engine that
replays these controls from the start and matches these qpos reproduces robosuite's env.step
(MuJoCo C does, to 1e-9: ``check-sim``); its controllers would still need a port.
"""

import argparse
from pathlib import Path

import mujoco
import numpy as np

from diffsim_guide.sim.mujoco_engine import MujocoEngine, physics_model
from eval.fidelity import demo_starts
from eval.tasks import get_task
from eval.tasks.robomimic import read_dataset


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--states", type=int, default=10)
    p.add_argument("--out", default="runs/survey")
    args = p.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    task = get_task("can")
    eps, _ = read_dataset(task.default_valid_data, task.state_layout, split="valid")
    env = task.make_env()
    rng = np.random.default_rng(0)
    rec = {k: [] for k in ("qpos0", "qvel0", "qacc0", "ctrl", "qpos", "seed", "t")}
    for seed, prefix in demo_starts(eps, args.states, task.prediction_horizon, seed=0):
        env.reset(seed)
        for a in prefix:
            env.step(a)
        scene, start = env.scene(), env.get_state()
        engine = MujocoEngine(scene, threads=1, compiled=False)
        ctrl, qpos = [], []

        def step(worlds, fn, _step=engine._step):  # record every substep's controls and result
            if fn is mujoco.mj_step2:
                ctrl.append(worlds[0].ctrl.copy())
            _step(worlds, fn)
            if fn is mujoco.mj_step2:
                qpos.append(worlds[0].qpos.copy())

        engine._step = step
        engine.rollout(start, rng.uniform(-1, 1, (1, 16, task.action_dim)), snapshots=True)
        for k, v in (("qpos0", start.data.qpos), ("qvel0", start.data.qvel), ("qacc0", start.data.qacc_warmstart),
                     ("ctrl", np.array(ctrl)), ("qpos", np.array(qpos)), ("seed", seed), ("t", len(prefix))):
            rec[k].append(np.array(v, copy=True))
    model = physics_model(scene)
    buf = np.empty(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    (out / "can.mjb").write_bytes(buf.tobytes())
    (out / "can.xml").write_text(env.env.sim.model.get_xml())
    np.savez(out / "cases.npz", substeps=scene.substeps, **{k: np.array(v) for k, v in rec.items()})
    print(f"wrote {out}/can.mjb, can.xml and cases.npz ({len(rec['seed'])} cases, {scene.substeps} substeps an action)")


if __name__ == "__main__":
    main()
