"""The ``diffsim-guide`` command line: a thin layer over library functions.

    diffsim-guide demos --num 200 --out data/can_multimodal.hdf5 --seed 0
    diffsim-guide train-policy --data data/can_multimodal.hdf5 --out checkpoints/policy.pt
    diffsim-guide train-wm --data data/can_multimodal.hdf5 --out checkpoints/wm.pt
    diffsim-guide eval --episodes 50 --workers 2 --out runs/eval

Run ``diffsim-guide COMMAND --help`` for each command's options.
"""

from __future__ import annotations

import os

# One BLAS thread: with robosuite's imports loaded, OpenBLAS's threads made a batched 7x7
# inverse take 67 ms instead of 0.2 ms here. Must be set before numpy loads.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

DEFAULT_DATA = "data/can_multimodal.hdf5"
DEFAULT_POLICY = "checkpoints/policy.pt"
DEFAULT_WM = "checkpoints/wm.pt"
DEFAULT_SPEC = "G(can_tilt_deg < 5)"
GRIPPER_DIM = 6


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return value


def _parse_mixture(text: str) -> dict:
    out = {}
    for part in text.split(","):
        try:
            k, v = part.split("=")
            out[k.strip()] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"mixture must look like 'upright=0.25,tilt=0.75', got {text!r}")
    return out


def cmd_demos(args) -> int:
    from eval.demos import DemoNoise, generate

    noise = DemoNoise(pos=args.noise_pos, rot=args.noise_rot, hold=args.noise_hold, gap=args.noise_gap)
    summary = generate(args.num, args.out, seed=args.seed, mixture=args.mixture, workers=args.workers, noise=noise)
    print(json.dumps(summary, indent=2))
    print(f"wrote {args.out}, its .summary.json and .tilt_hist.png")
    return 0


def cmd_arrays(args) -> int:
    from diffsim_guide.policy.diffusion import ROBOMIMIC_OBS_KEYS
    from eval.dataset import export_arrays

    export_arrays(args.data, args.out, ROBOMIMIC_OBS_KEYS)
    print(f"wrote {args.out}")
    return 0


def _training_arrays(path, obs_keys, split):
    """(obs, executed actions, states) per episode from a robomimic HDF5 or an exported .npz."""
    from eval.dataset import episode_arrays, load_arrays, read_dataset

    if str(path).endswith(".npz"):
        return load_arrays(path, split)
    eps, _ = read_dataset(path, split=split)
    return episode_arrays(eps, obs_keys)


def _joined(paths, load) -> tuple[list, ...]:
    """``load(path)`` gives a tuple of per-episode lists; the same tuple over every path in turn."""
    parts = [load(path) for path in paths]
    return tuple([x for part in parts for x in part[i]] for i in range(len(parts[0])))


def cmd_train_policy(args) -> int:
    from diffsim_guide.policy import PolicyConfig
    from diffsim_guide.policy.train import TrainConfig, train_policy
    from eval.dataset import policy_arrays

    cfg = PolicyConfig(denoiser=args.denoiser, down_dims=tuple(args.down_dims), mlp_hidden=args.mlp_hidden,
                       mlp_layers=args.mlp_layers, sampler=args.sampler, num_inference_steps=args.inference_steps)
    o, a, clean = _joined(args.data, lambda path: policy_arrays(path, cfg.obs_keys, "train"))
    ov, av, clean_v = _joined(args.data, lambda path: policy_arrays(path, cfg.obs_keys, "valid"))
    tc = TrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, seed=args.seed, device=args.device,
                     time_limit_s=args.time_limit)
    report = train_policy(o, a, ov, av, args.out, cfg, tc, resume=args.resume, train_clean=clean, valid_clean=clean_v)
    print(json.dumps(report, indent=2))
    return 0


def _wm_config(horizon=16, hidden=512, layers=4):
    from eval.can_env import ACTION_DIM
    from eval.signals import STATE_DIM, WM_MODELED
    from learned_wm import WorldModelConfig

    return WorldModelConfig(state_dim=STATE_DIM, action_dim=ACTION_DIM, modeled=WM_MODELED, hidden=hidden, layers=layers, horizon=horizon)


def _joined_arrays(paths, split):
    """(executed actions, states) per episode, the episodes of every path in turn."""
    return _joined(paths, lambda path: _training_arrays(path, (), split)[1:])


def cmd_train_wm(args) -> int:
    from learned_wm import WMTrainConfig, train_world_model

    a, s = _joined_arrays(args.data, "train")
    av, sv = _joined_arrays(args.data, "valid")
    cfg = _wm_config(args.horizon, args.hidden, args.layers)
    tc = WMTrainConfig(steps=args.steps, batch_size=args.batch_size, lr=args.lr, loss=args.loss, seed=args.seed,
                       device=args.device, time_limit_s=args.time_limit)
    print(json.dumps(train_world_model(s, a, sv, av, args.out, cfg, tc), indent=2))
    return 0


def cmd_eval_wm(args) -> int:
    from eval.signals import can_signals
    from learned_wm import WorldModel
    from learned_wm.evaluate import plot_errors, prediction_errors

    a, s = _joined_arrays(args.data, args.split)
    reports = {}
    for path in args.wm:
        wm = WorldModel.load(path)
        reports[path] = prediction_errors(wm, s, a, can_signals)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(reports, indent=1))
    if args.plot:
        plot_errors(reports, args.plot)
    for path, r in reports.items():
        t, p = r["can_tilt_deg"], r["position"]
        print(f"{path}: {r['windows']} windows of {r['horizon']} steps; tilt error median {t['median_all']:.2f} deg, "
              f"p90 {t['p90_all']:.2f} deg (all steps), at step {r['horizon']}: median {t['median_at_H']:.2f}, p90 {t['p90_at_H']:.2f}; "
              f"eef position error at step {r['horizon']}: median {100 * p['median_at_H']:.2f} cm")
    return 0


def _eval_setup(args, **extra):
    """The EvalSetup of the options shared by ``eval`` and ``rollouts``."""
    from eval.runner import EvalSetup

    if args.last_k < 0:
        raise ValueError(f"--last-k must be 0 (every step) or a positive count, got {args.last_k}")
    guidance = {"scale": args.scale, "final_steps": args.final_steps, "final_lr": args.final_lr, "semantics": args.semantics,
                "temperature": args.temperature, "rank_samples": args.rank_samples, "target": args.target,
                "last_k": args.last_k or None, "truncate": args.truncate, "margin": args.margin,
                # robosuite's gripper action goes through sign(): its true gradient is zero, and a
                # guidance step across zero would drop the can. Guidance leaves it alone.
                "frozen_dims": (GRIPPER_DIM,)}
    sim = {"estimator": args.sim_estimator, "step": args.sim_step, "samples": args.sim_samples, "threads": args.sim_threads}
    return EvalSetup(policy_path=args.policy, wm_path=args.wm, spec=args.spec, guidance=guidance, sampler=args.sampler,
                     sim_options=sim, guide_during=args.guide_during, **extra)


def cmd_eval(args) -> int:
    from types import SimpleNamespace

    import stl
    from diffsim_guide.guidance import check_formula
    from eval.demos import EVAL_SEED_BASE
    from eval.report import markdown_table, write_report
    from eval.runner import run_evaluation
    from eval.signals import SIGNALS

    # a malformed formula, an unknown signal or too long a horizon fails here, before any episode
    check_formula(stl.parse(args.spec), SimpleNamespace(signals=SIGNALS, horizon=16), 16, args.truncate)
    methods = args.methods or ["base", "rank-learned", "guided-learned"]
    for d in args.dynamics or []:
        if d != "learned":
            methods += [f"guided-{d}"]
    setup = _eval_setup(args)
    seeds = [EVAL_SEED_BASE + i for i in range(args.episodes)]
    t0 = time.time()
    episodes = run_evaluation(setup, methods, seeds, args.out, workers=args.workers, resume=args.resume,
                              ray_address=args.ray, time_limit=args.time_limit)
    summary = write_report([e for e in episodes if e["method"] in methods and e["seed"] in seeds], args.out)
    print(markdown_table(summary))
    print(f"\nwall time {time.time() - t0:.0f} s; results in {args.out}/ (summary.json, table.md, episodes.jsonl, plots)")
    return 0


def cmd_rollouts(args) -> int:
    from eval.rollouts import collect

    setup = _eval_setup(args, action_noise=args.action_noise)
    summary = collect(setup, args.methods, args.episodes, args.out, workers=args.workers, resume=args.resume,
                      successful_only=args.successful_only, first=args.first_seed)
    print(json.dumps(summary, indent=2))
    print(f"wrote {summary['path']}: train a world model on it with "
          f"'diffsim-guide train-wm --data data/can_arrays.npz {summary['path']}'")
    return 0


def cmd_check_sim(args) -> int:
    from eval.fidelity import (
        compare_cases,
        demo_starts,
        load_cases,
        record_cases,
        save_cases,
    )

    if args.cases:  # recorded elsewhere: no robosuite needed here
        cases = load_cases(args.cases)
    else:
        from eval.dataset import read_dataset

        eps, _ = read_dataset(args.data, split="valid")
        cases = record_cases(demo_starts(eps, args.states, args.seed), seed=args.seed)
    if args.save_cases:
        save_cases(args.save_cases, cases)
        print(f"wrote {len(cases)} cases to {args.save_cases}")
        if args.no_engine:
            return 0
    options = {"device": args.device} if args.engine == "warp" and args.device else {}
    report = compare_cases(cases, engine=args.engine, threads=args.threads, engine_options=options)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1))
    keys = ("engine", "states", "max", "floor_max", "median", "p90", "floor_median", "fraction_within_1e-4",
            "fraction_within_1e-3", "reproducible", "beyond_floors", "robosuite_s_per_chunk", "engine_s_per_chunk")
    print(json.dumps({k: report[k] for k in keys}, indent=1))
    return 0


def cmd_compare_gradients(args) -> int:
    from diffsim_guide.policy import DiffusionPolicy
    from eval.compare_gradients import compare, write_report
    from eval.dataset import read_dataset

    eps, _ = read_dataset(args.data, split="valid")
    policy = DiffusionPolicy.load(args.policy)
    report = compare(policy, args.wm, eps, args.spec, args.states, args.full, steps=tuple(args.steps), seed=args.seed, threads=args.threads)
    write_report(report, args.out)
    print((Path(args.out) / "gradients.md").read_text())
    return 0


def _add_run_options(v) -> None:
    """Checkpoints, formula, guidance and simulator options of ``eval`` and ``rollouts``."""
    v.add_argument("--policy", default=DEFAULT_POLICY)
    v.add_argument("--wm", default=DEFAULT_WM)
    v.add_argument("--spec", default=DEFAULT_SPEC, help=f"STL formula over the Can signals (default {DEFAULT_SPEC!r})")
    v.add_argument("--scale", type=float, default=0.5, help="guidance scale lambda (normalized action units)")
    v.add_argument("--final-steps", type=int, default=5)
    v.add_argument("--final-lr", type=float, default=0.5)
    v.add_argument("--semantics", choices=["exact", "smooth"], default="smooth")
    v.add_argument("--temperature", type=float, default=0.5)
    v.add_argument("--target", choices=["sample", "pred_x0"], default="pred_x0",
                   help="roll the dynamics over the noisy chunk or the predicted clean chunk (default)")
    v.add_argument("--last-k", type=int, default=10,
                   help="guide only the last k reverse steps (default 10: on 50 new seeds it matched guiding all 100 "
                   "at a third of the cost; 0 guides every step, as in the paper)")
    v.add_argument("--margin", type=float, default=1.0, help="guide only chunks whose predicted robustness is below this (default 1.0)")
    v.add_argument("--no-margin", dest="margin", action="store_const", const=None, help="guide every chunk")
    v.add_argument("--rank-samples", type=int, default=16)
    v.add_argument("--truncate", action="store_true", help="accept formulas longer than the prediction, truncating windows")
    v.add_argument("--sampler", choices=["ddpm", "ddim"], default=None, help="override the checkpoint's sampler")
    v.add_argument("--guide-during", choices=["always", "transport"], default="always",
                   help="guide from the first step (default), or only once the can is lifted (the window the formula is about)")
    v.add_argument("--sim-estimator", choices=["fd", "smooth"], default="fd", help="simulator gradient: central differences or smoothing")
    v.add_argument("--sim-step", type=float, default=1e-2, help="finite-difference step / smoothing sigma, action units")
    v.add_argument("--sim-samples", type=int, default=32, help="antithetic pairs of the smoothing estimator")
    v.add_argument("--sim-threads", type=int, default=2, help="threads stepping the simulator's worlds")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="diffsim-guide", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("demos", help="generate scripted multimodal Can demonstrations (robomimic HDF5)",
                       description="Record scripted pick-and-place demonstrations with behaviour modes "
                       "(upright carry, tilted carry); failed attempts are discarded and counted.")
    d.add_argument("--num", type=int, default=200, help="successful demonstrations to keep (default 200)")
    d.add_argument("--out", default=DEFAULT_DATA, help=f"output HDF5 (default {DEFAULT_DATA})")
    d.add_argument("--seed", type=int, default=0, help="seed of the attempt sequence (default 0)")
    d.add_argument("--mixture", type=_parse_mixture, default=None, help="mode weights, e.g. 'upright=0.25,tilt=0.75' (the default)")
    d.add_argument("--workers", type=int, default=1, help="parallel processes (the result does not depend on it)")
    d.add_argument("--noise-pos", type=float, default=0.0,
                   help="DART: std of Gaussian offsets on the executed translation actions (action units; 0.1 = 5 mm) "
                   "while the expert reaches for the can (a quarter of it, horizontal only, in the final descent); "
                   "the expert's own action is stored as expert_actions, which train-policy learns (default 0)")
    d.add_argument("--noise-rot", type=float, default=0.0,
                   help="the same on the rotation actions (0.02 = 0.6 deg; default 0)")
    d.add_argument("--noise-hold", type=int, default=8, help="steps each noise draw is held (default 8, one executed chunk)")
    d.add_argument("--noise-gap", type=int, default=24,
                   help="clean steps after each held draw, the expert's recovery (default 24; train-policy learns "
                   "from the windows whose 16 steps are all clean)")
    d.set_defaults(func=cmd_demos)

    x = sub.add_parser("arrays", help="export a dataset's training arrays as .npz (trains without h5py or robosuite)")
    x.add_argument("--data", default=DEFAULT_DATA)
    x.add_argument("--out", default="data/can_arrays.npz")
    x.set_defaults(func=cmd_arrays)

    t = sub.add_parser("train-policy", help="train the action-only diffusion policy",
                       description="Train the diffusion policy (obs horizon 2, prediction horizon 16, DDPM-100, EMA, AdamW, "
                       "cosine schedule). Writes OUT (EMA weights with config and normalizer), OUT.last.pt (resume), "
                       "OUT.loss.png and OUT.train.json.")
    t.add_argument("--data", nargs="+", default=[DEFAULT_DATA],
                   help="robomimic HDF5 or exported .npz, one or more (joined); windows whose executed steps "
                   "were perturbed (demos --noise-pos) are left out")
    t.add_argument("--out", default=DEFAULT_POLICY)
    t.add_argument("--steps", type=int, default=20000)
    t.add_argument("--batch-size", type=int, default=256)
    t.add_argument("--lr", type=float, default=1e-4)
    t.add_argument("--denoiser", choices=["unet", "mlp"], default="unet")
    t.add_argument("--down-dims", type=int, nargs="+", default=[48, 96, 192], help="U-Net channel widths")
    t.add_argument("--mlp-hidden", type=int, default=512)
    t.add_argument("--mlp-layers", type=int, default=4)
    t.add_argument("--sampler", choices=["ddpm", "ddim"], default="ddpm",
                   help="the sampler saved with the checkpoint (eval --sampler overrides it): DDPM-100 or DDIM")
    t.add_argument("--inference-steps", type=int, default=16, help="DDIM inference steps")
    t.add_argument("--device", default="auto", help="auto (cuda if available), cpu or cuda")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", action="store_true", help="continue from OUT.last.pt")
    t.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop after this much wall time and save what was trained (the cosine schedule still spans --steps)")
    t.set_defaults(func=cmd_train_policy)

    w = sub.add_parser("train-wm", help="train the MLP world model (multi-step rollout loss)",
                       description="Train s_{t+1} = f(s_t, a_t) with a 16-step rollout loss (or --loss one-step, the baseline).")
    w.add_argument("--data", nargs="+", default=[DEFAULT_DATA],
                   help="one or more datasets (HDF5 or .npz), joined: demonstrations and rollouts of the policy")
    w.add_argument("--out", default=DEFAULT_WM)
    w.add_argument("--loss", choices=["rollout", "one-step"], default="rollout")
    w.add_argument("--horizon", type=int, default=16)
    w.add_argument("--hidden", type=int, default=512)
    w.add_argument("--layers", type=int, default=4)
    w.add_argument("--steps", type=int, default=20000)
    w.add_argument("--batch-size", type=int, default=256)
    w.add_argument("--lr", type=float, default=1e-3)
    w.add_argument("--device", default="auto")
    w.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop after this much wall time and save what was trained (the cosine schedule still spans --steps)")
    w.add_argument("--seed", type=int, default=0)
    w.set_defaults(func=cmd_train_wm)

    e = sub.add_parser("eval-wm", help="open-loop prediction errors of world models on held-out demonstrations")
    e.add_argument("--data", nargs="+", default=[DEFAULT_DATA], help="one or more datasets, joined")
    e.add_argument("--wm", nargs="+", default=[DEFAULT_WM], help="one or more checkpoints, compared side by side")
    e.add_argument("--split", default="valid", choices=["train", "valid"])
    e.add_argument("--json", help="write the errors per step here")
    e.add_argument("--plot", help="write error-against-step plot here (PNG)")
    e.set_defaults(func=cmd_eval_wm)

    c = sub.add_parser("check-sim", help="fidelity of the simulator backend against robosuite's env.step",
                       description="From recorded demonstration states, apply random 16-step chunks with robosuite and "
                       "with the engine; report the largest position and rotation deviations per step.")
    c.add_argument("--engine", default="mujoco", choices=["mujoco", "warp"])
    c.add_argument("--states", type=int, default=100)
    c.add_argument("--data", default=DEFAULT_DATA, help="robomimic HDF5 of the demonstrations (for their seeds and actions)")
    c.add_argument("--json")
    c.add_argument("--threads", type=int, default=1, help="threads of the mujoco engine")
    c.add_argument("--device", help="Warp device of the warp engine (cuda:0, cpu; default Warp's)")
    c.add_argument("--save-cases", metavar="FILE", help="also pickle robosuite's side (states, chunks, its trajectories)")
    c.add_argument("--no-engine", action="store_true", help="with --save-cases: record only, roll no engine")
    c.add_argument("--cases", metavar="FILE", help="check against cases saved with --save-cases (robosuite not needed)")
    c.add_argument("--seed", type=int, default=0)
    c.set_defaults(func=cmd_check_sim)

    g = sub.add_parser("compare-gradients", help="learned against simulated guidance gradients, state by state",
                       description="For demonstration states and the policy's chunk at each: cosine, sign agreement and norm "
                       "ratio of the learned model's gradient against the simulator's (finite differences at several steps, "
                       "and the smoothed estimator), by phase; and the cheap directional check for every state.")
    g.add_argument("--states", type=int, default=100, help="states for the cheap directional check")
    g.add_argument("--full", type=int, default=20, help="of which this many get full simulator gradients")
    g.add_argument("--steps", type=float, nargs="+", default=[1e-3, 1e-2, 5e-2], help="finite-difference steps (action units)")
    g.add_argument("--spec", default=DEFAULT_SPEC)
    g.add_argument("--data", default=DEFAULT_DATA)
    g.add_argument("--policy", default=DEFAULT_POLICY)
    g.add_argument("--wm", default=DEFAULT_WM)
    g.add_argument("--threads", type=int, default=2)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--out", default="results/gradients")
    g.set_defaults(func=cmd_compare_gradients)

    v = sub.add_parser("eval", help="the main job: base, sample-and-rank and guidance over evaluation episodes",
                       description="Run the methods in the real robosuite environment on fixed evaluation seeds "
                       "(disjoint from the demonstrations') and print the paper's table. Example:\n"
                       "  diffsim-guide eval --episodes 50 --workers 2 --out runs/eval\n"
                       "  diffsim-guide eval --spec 'G(can_rzz > cos(5deg))' --methods base guided-learned",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    v.add_argument("--episodes", type=int, default=50)
    v.add_argument("--methods", nargs="+", help="base, rank-<dynamics>, guided-<dynamics> (default: base rank-learned guided-learned)")
    v.add_argument("--dynamics", nargs="+", help="add a guided row per simulator backend (mujoco, warp)")
    _add_run_options(v)
    v.add_argument("--workers", type=int, default=1,
                   help="parallel processes on this machine (with --ray: Ray actors; the result does not depend on it)")
    v.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray actors (pip install -e '.[ray]'): no ADDRESS starts Ray here, 'auto' "
                   "joins the running cluster, or ray://host:port; every node needs this checkout and its checkpoints")
    v.add_argument("--out", default="runs/eval")
    v.add_argument("--resume", action="store_true", help="continue OUT/episodes.jsonl")
    v.add_argument("--time-limit", type=_positive_float, metavar="SECONDS",
                   help="start no episode after SECONDS (those running finish); the table covers the finished "
                   "episodes, and --resume continues. Episodes start in seed order, method by method")
    v.set_defaults(func=cmd_eval)

    r = sub.add_parser("rollouts", help="record the policy's own episodes as world-model training data",
                       description="Run the policy (base and guided, with noise on the executed arm actions) on seeds "
                       "disjoint from the demonstrations' and the evaluation's, and write the state vectors and "
                       "executed actions as OUT/rollouts.npz (train/valid split by seed). A world model trained on "
                       "demonstrations and rollouts has seen the policy's own grasps. Example:\n"
                       "  diffsim-guide rollouts --methods base guided-learned --episodes 100 --action-noise 0.1 "
                       "--last-k 1 --final-steps 1 --workers 2 --out data/rollouts\n"
                       "  diffsim-guide train-wm --data data/can_arrays.npz data/rollouts/rollouts.npz --out checkpoints/wm.pt",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    r.add_argument("--methods", nargs="+", default=["base", "guided-learned"], help="methods whose episodes to record")
    r.add_argument("--episodes", type=int, default=100, help="seeds per method (the methods share them)")
    r.add_argument("--first-seed", type=int, default=0, help="index of the first rollout seed (a new round: new scenes)")
    r.add_argument("--action-noise", type=float, default=0.1, help="std of Gaussian noise on executed arm actions")
    r.add_argument("--successful-only", action="store_true",
                   help="keep only successful episodes (OUT/rollouts_successful.npz); with --resume, re-exports a finished run")
    _add_run_options(r)
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--out", default="data/rollouts")
    r.add_argument("--resume", action="store_true", help="continue OUT/episodes.jsonl")
    r.set_defaults(func=cmd_rollouts)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, FileExistsError, RuntimeError, KeyError) as e:
        print(f"diffsim-guide {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
