"""The ``diffsim-guide`` command line: a thin layer over library functions.

    diffsim-guide demos --num 200 --out data/can_multimodal.hdf5 --seed 0
    diffsim-guide train-policy --data data/can_arrays.npz --out checkpoints/policy.pt
    diffsim-guide train-wm --data data/can_arrays.npz --out checkpoints/wm.pt
    diffsim-guide eval --episodes 50 --workers 2 --out runs/eval
    diffsim-guide eval --spec-file eval/tasks/can/specs.toml --methods base guided-learned --out runs/suite
    diffsim-guide signals                     # the task's signals, units and scales

Every command takes --task (default: can; see eval/tasks/). Run ``diffsim-guide COMMAND
--help`` for each command's options. Exit codes: 0 done, 1 some episode failed or is missing,
2 a bad input (nothing was run or written), 130 interrupted.
"""

from __future__ import annotations

from eval import threads

threads.environ()  # before numpy loads (eval/threads.py)

import argparse  # noqa: E402
import logging  # noqa: E402
import os  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from eval.commands.common import (  # noqa: E402
    FOLDER_OUTPUTS,
    TASK_FOLDER_OUTPUTS,
    add_run_options,
    add_video_options,
    check_out,
    check_video_options,
    config_from_args,
    positive_float,
    task_of,
)
from eval.commands.data import (  # noqa: E402
    cmd_arrays,
    cmd_convert_checkpoint,
    cmd_demos,
    cmd_eval_wm,
    cmd_train_policy,
    cmd_train_wm,
)
from eval.commands.evaluate import cmd_eval, cmd_rollouts  # noqa: E402
from eval.commands.info import cmd_report, cmd_signals  # noqa: E402
from eval.commands.simulator import cmd_check_sim, cmd_compare_gradients  # noqa: E402


def eval_config(argv: list[str] = ()):
    """(task, EvalConfig) of the command line ``diffsim-guide eval ARGV``: the configuration a
    script runs to get what the command runs (the task's frozen action dimensions included)."""
    args = build_parser().parse_args(["eval", *argv])
    task = task_of(args)
    return task, config_from_args(args, task)


class _Parser(argparse.ArgumentParser):
    """argparse's parser with its errors in one line (the usage is one ``--help`` away); the
    subcommands' parsers are of this class too (``add_subparsers`` makes its own kind)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser(demo_task: str | None = None) -> argparse.ArgumentParser:
    """The command line; ``demo_task`` names the task whose demonstrator's options ``demos`` takes
    (None: none, and no task is imported: only a ``demos`` command line needs them)."""
    from eval.tasks import DEFAULT, names
    from eval.tasks import get_task as _get_task

    p = _Parser(prog="diffsim-guide", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-v", "--verbose", action="store_true", help="log at INFO level")
    sub = p.add_subparsers(dest="command", required=True)

    demo_task = _get_task(demo_task) if demo_task else None
    demo_name = demo_task.name if demo_task else "a"
    d = sub.add_parser("demos", help="generate a task's scripted multimodal demonstrations (robomimic HDF5)",
                       description="Record a task's scripted demonstrations with behaviour modes; failed attempts are "
                       f"discarded and counted. The options below the general ones are the {demo_name} task's "
                       "demonstrator's (demos --task NAME --help shows another task's).")
    d.add_argument("--num", type=int, default=200, help="successful demonstrations to keep (default 200)")
    d.add_argument("--out", help="output HDF5 (default: the task's" + (f", {demo_task.default_data})" if demo_task else ")"))
    d.add_argument("--seed", type=int, default=0, help="seed of the attempt sequence (default 0)")
    d.add_argument("--workers", type=int, default=1, help="parallel processes (the result does not depend on it)")
    if demo_task:
        demo_task.add_demo_arguments(d.add_argument_group(f"the {demo_task.name} task's demonstrator"))
    d.set_defaults(func=cmd_demos)

    x = sub.add_parser("arrays", help="export a dataset's training arrays as .npz (trains without h5py or robosuite)")
    x.add_argument("--data", help="robomimic HDF5 (default: the task's)")
    x.add_argument("--out", help="the .npz to write (default: runs/TASK/arrays.npz)")
    x.set_defaults(func=cmd_arrays)

    t = sub.add_parser("train-policy", help="train the action-only diffusion policy",
                       description="Train the diffusion policy (obs horizon 2, the task's prediction horizon (16 for Can), DDPM-100, EMA, AdamW, "
                       "cosine schedule). Writes OUT (EMA weights with config and normalizer), OUT.last.pt (resume), "
                       "OUT.loss.png and OUT.train.json.")
    t.add_argument("--data", nargs="+",
                   help="robomimic HDF5 or exported .npz, one or more (joined); windows whose executed steps "
                   "were perturbed (demos --noise-pos) are left out")
    t.add_argument("--out", required=True, help="the checkpoint to write (beside it: .last.pt, .loss.png, .train.json)")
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
                       description="Train s_{t+1} = f(s_t, a_t) with a rollout loss over the task's prediction horizon (16 steps; or --loss one-step, the baseline).")
    w.add_argument("--data", nargs="+",
                   help="one or more datasets (HDF5 or .npz), joined: demonstrations and rollouts of the policy")
    w.add_argument("--out", required=True, help="the checkpoint to write (beside it: .loss.png, .train.json)")
    w.add_argument("--loss", choices=["rollout", "one-step"], default="rollout")
    w.add_argument("--horizon", type=int, default=None, help="steps of the rollout loss (default: the task's prediction horizon, 16 for Can)")
    w.add_argument("--hidden", type=int, default=512)
    w.add_argument("--layers", type=int, default=4)
    w.add_argument("--steps", type=int, default=20000)
    w.add_argument("--batch-size", type=int, default=256)
    w.add_argument("--lr", type=float, default=1e-3)
    w.add_argument("--device", default="auto")
    w.add_argument("--time-limit", type=float, metavar="SECONDS",
                   help="stop after this much wall time and save what was trained (the cosine schedule still spans --steps)")
    w.add_argument("--init", metavar="CHECKPOINT",
                   help="fine-tune this world model (its size and normalizer; --hidden and --layers are ignored) instead "
                   "of training a new one")
    w.add_argument("--contact-weight", type=float, default=1.0, metavar="K",
                   help="draw the windows in which the hand touches the object (the task's contact: can, within 5 cm of "
                   "the can) K times as often as the others (default 1: uniformly)")
    w.add_argument("--seed", type=int, default=0)
    w.set_defaults(func=cmd_train_wm)

    e = sub.add_parser("eval-wm", help="open-loop prediction errors of world models on held-out demonstrations")
    e.add_argument("--data", nargs="+", help="one or more datasets, joined (default: the task's)")
    e.add_argument("--wm", nargs="+", help="one or more checkpoints, compared side by side (default: the task's shipped one)")
    e.add_argument("--signals", nargs="+", help="signals whose errors to report (default: all of the task's)")
    e.add_argument("--windows", choices=["all", "contact", "no-contact"], default="all",
                   help="every window, or only those with (without) a state of contact: the task's grasp and release "
                   "(train-wm --contact-weight)")
    e.add_argument("--split", default="valid", choices=["train", "valid"])
    e.add_argument("--json", help="write the errors per step here")
    e.add_argument("--plot", help="write error-against-step plot here (PNG)")
    e.set_defaults(func=cmd_eval_wm)

    v = sub.add_parser("convert-checkpoint", help="rewrite a trusted checkpoint that holds Python objects as plain data",
                       description="Checkpoints are read as plain data only (torch.load(weights_only=True)), so that "
                       "loading a file never runs code from it. A checkpoint written by an older version, or by other code, "
                       "may hold Python objects (numpy arrays, classes) and is then refused. This command unpickles it in "
                       "full, which can run code it holds, so it asks for --trust, and writes a plain copy to --out.")
    v.add_argument("checkpoint", help="the checkpoint to convert (kept as it is)")
    v.add_argument("--out", required=True, help="the plain checkpoint to write")
    v.add_argument("--trust", action="store_true", help="you trust the file: it is unpickled, which may run its code")
    v.set_defaults(func=cmd_convert_checkpoint)

    c = sub.add_parser("check-sim", help="fidelity of the simulator backend against robosuite's env.step",
                       description="From recorded demonstration states, apply random chunks of the task's prediction horizon (16 steps) with robosuite and "
                       "with the engine; report the largest position and rotation deviations per step.")
    c.add_argument("--engine", default="mujoco", help="a simulator backend: mujoco (default), warp or mjx")
    c.add_argument("--states", type=int, default=100)
    c.add_argument("--data", help="robomimic HDF5 of the demonstrations, for their seeds and actions (default: the task's; "
                   "on a clean clone the shipped validation demonstrations, e.g. data/can_valid.hdf5, which give the same starts)")
    c.add_argument("--json")
    c.add_argument("--threads", type=int, default=1, help="threads of the mujoco engine")
    c.add_argument("--device", help="Warp device of the warp engine (cuda:0, cpu; default Warp's)")
    c.add_argument("--save-cases", metavar="FILE", help="also save robosuite's side (states, chunks, its trajectories) as plain data (.npz)")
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
    g.add_argument("--spec", help="the formula (default: the task's)")
    g.add_argument("--data", help="robomimic HDF5 of the demonstrations (default: the task's; on a clean clone the shipped "
                   "validation demonstrations, e.g. data/can_valid.hdf5)")
    g.add_argument("--policy", help="default: the task's shipped policy")
    g.add_argument("--wm", help="default: the task's shipped world model")
    g.add_argument("--threads", type=int, default=2)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--autodiff", metavar="BACKEND",
                   help="a third column: the gradient by reverse mode through a backend with an adjoint (mjx, the "
                   "[mjx] extra; minutes a gradient on a CPU), against the learned one and each finite-difference step, "
                   "with the directional check for every estimator")
    g.add_argument("--resume", action="store_true", help="keep the rows of OUT/rows.jsonl and compute only the others")
    g.add_argument("--report-only", action="store_true",
                   help="write the report of the rows in OUT/rows.jsonl as they are (a run in progress, or the ranges "
                   "of --first-state processes concatenated), computing nothing")
    g.add_argument("--per-phase", type=int, metavar="N",
                   help="compare in full only while the state's phase (the task's phase_of: can's free, approach, grasp, "
                   "transport, release) has fewer than N rows, of --states draws: the grasp's and the release's are rare")
    g.add_argument("--sim-from", metavar="DIR",
                   help="take the simulator's gradients from the rows of a comparison of the same states with another "
                   "--wm (the same --seed, --spec, --steps, --per-phase), estimating only the states it lacks: world "
                   "models side by side at the learned model's cost")
    g.add_argument("--first-state", type=int, default=0,
                   help="skip the states before this one (the same states as a whole run): split a long comparison "
                   "over processes, each with its own --out; concatenate their rows.jsonl into one OUT and --resume")
    g.add_argument("--out", default=None, help="the comparison's folder (default runs/TASK/gradients)")
    g.set_defaults(func=cmd_compare_gradients)

    v = sub.add_parser("eval", help="the main job: base, sample-and-rank and guidance over evaluation episodes",
                       description="Run the methods in the real robosuite environment on fixed evaluation seeds "
                       "(disjoint from the demonstrations') and print the paper's table, each run scored by its own "
                       "formula (the receding and episode readings, README 'Scoring'). Example:\n"
                       "  diffsim-guide eval --episodes 50 --workers 2 --out runs/eval\n"
                       "  diffsim-guide eval --spec 'G(can_rzz > cos(5deg))' --methods base guided-learned\n"
                       "  diffsim-guide eval --spec 'F[0,280](can_bin_dist < 0)' --anchor episode\n"
                       "  diffsim-guide eval --spec-file eval/tasks/can/specs.toml --methods base guided-learned",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    v.add_argument("--episodes", type=int, default=50)
    v.add_argument("--first-seed", type=int, metavar="S",
                   help="episodes use seeds S, S+1, ... (default: the task's fixed evaluation seeds; tune on one set, "
                   "report on another)")
    v.add_argument("--methods", nargs="+", help="base, rank-<dynamics>, guided-<dynamics> (default: base rank-learned guided-learned)")
    v.add_argument("--dynamics", nargs="+", help="add a guided row per simulator backend (mujoco, warp)")
    v.add_argument("--spec-file", metavar="TOML",
                   help="a formula suite (eval/tasks/can/specs.toml): base runs once, every other method once per "
                   "formula, every episode is scored against every formula; writes OUT/<file's stem>.md")
    add_run_options(v)
    v.add_argument("--workers", type=int, default=1,
                   help="parallel processes on this machine (with --ray: Ray actors; the result does not depend on it)")
    v.add_argument("--lockstep", type=int, default=1, metavar="B",
                   help="B episodes of a method advance together in each process: their chunks are sampled in one "
                   "batch (one denoiser call per reverse step, one dynamics call per gradient). A seed gives the same "
                   "episode whatever B is, up to the batch's rounding (contact can amplify it). Default 1")
    v.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the episodes as Ray actors (pip install -e '.[ray]'): no ADDRESS starts Ray here, 'auto' "
                   "joins the running cluster, or ray://host:port; every node needs this checkout and its checkpoints")
    v.add_argument("--out", default=None, help="the run's folder (default runs/TASK/eval: tasks apart, so that a "
                   "run of one never meets another's)")
    v.add_argument("--resume", action="store_true", help="continue OUT/episodes.jsonl")
    add_video_options(v)
    v.add_argument("--time-limit", type=positive_float, metavar="SECONDS",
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
    add_run_options(r)
    r.add_argument("--workers", type=int, default=1)
    r.add_argument("--out", help="the folder to write (default: runs/TASK/rollouts)")
    r.add_argument("--resume", action="store_true", help="continue OUT/episodes.jsonl")
    add_video_options(r)
    r.set_defaults(func=cmd_rollouts)
    n = sub.add_parser("signals", help="the task's signals: unit, typical scale, definition")
    n.set_defaults(func=cmd_signals)
    o = sub.add_parser("report", help="a finished run's tables and plots, rebuilt from its episodes",
                       description="Rebuild the tables (table.md, table.csv, summary.json) and the plots of finished "
                                   "runs from what each keeps, setup.json and episodes.jsonl(.gz), with the run's own "
                                   "task and formula. Committed runs keep their episodes, not their figures: "
                                   "diffsim-guide report results/eval draws them in runs/report/eval.")
    o.add_argument("runs", nargs="+", help="run folders (an eval --out, or a suite's formula folder)")
    o.add_argument("--out", help="where to write (default: runs/report/RUN for each run's folder name; "
                                 "with one run, the folder itself)")
    o.set_defaults(func=cmd_report)

    for name, q in sub.choices.items():  # every command runs on one task (a report: the run's own)
        if name == "report":
            continue
        q.add_argument("--task", default=DEFAULT, choices=names(), help=f"the task (default {DEFAULT}; see eval/tasks/)")
    return p


def threading_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _interrupt(signum, frame):
    raise KeyboardInterrupt  # SIGTERM as SIGINT: the worker pools close, the episodes written stay


def _demo_task(argv) -> str | None:
    """The task a ``demos`` command line names (its demonstrator's options are parsed with it;
    the default task's when it names none or one argparse will refuse); None for another command."""
    from eval.tasks import DEFAULT, names

    argv = list(argv)
    if not argv or argv[0] != "demos":
        return None
    for i, a in enumerate(argv):
        name = argv[i + 1] if a == "--task" and i + 1 < len(argv) else a.split("=", 1)[1] if a.startswith("--task=") else None
        if name is not None:
            return name if name in names() else DEFAULT
    return DEFAULT


def main(argv=None) -> int:
    import signal

    from diffsim_guide.types import SetupError

    if threading_main():
        signal.signal(signal.SIGTERM, _interrupt)
    parser = build_parser(_demo_task(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    if args.command in TASK_FOLDER_OUTPUTS and args.out is None:
        args.out = f"runs/{args.task}/{TASK_FOLDER_OUTPUTS[args.command]}"
    try:
        if getattr(args, "video", 0):
            check_video_options(args)
        if getattr(args, "out", None) == "" or (getattr(args, "out", None) or "").strip() != (getattr(args, "out", None) or ""):
            raise ValueError(f"--out {args.out!r}: give a path (an empty one would write into the current folder)")
        if getattr(args, "spec", None) is not None and not args.spec.strip():
            raise ValueError("--spec is empty: give a formula, or leave the option out for the task's default")
        if getattr(args, "out", None):
            check_out(Path(args.out), folder=args.command in FOLDER_OUTPUTS)
        return args.func(args)
    except (ValueError, OSError, SetupError) as e:  # OSError: a missing, unreadable or misplaced file
        print(f"diffsim-guide {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a failure during the work, or a bug: not the user's input
        where = _keep_traceback(args)
        print(f"diffsim-guide {args.command}: failed: {type(e).__name__}: {e} (the traceback: {where}; what was "
              "written is kept, and a resumable command continues with --resume)", file=sys.stderr)
        return 1


def _keep_traceback(args) -> Path:
    """The current exception's traceback in the run's folder (``OUT/error.txt``) where the command
    writes one, else in ``runs/errors/``; returns the file."""
    import traceback

    out = getattr(args, "out", None)
    if out and args.command in FOLDER_OUTPUTS and Path(out).is_dir():
        where = Path(out) / "error.txt"
    else:
        where = Path("runs/errors") / f"{args.command}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}.txt"
    try:
        where.parent.mkdir(parents=True, exist_ok=True)
        where.write_text(f"diffsim-guide {' '.join(sys.argv[1:])}\n\n{traceback.format_exc()}")
    except OSError:
        traceback.print_exc()
        return Path("(stderr: it could not be written)")
    return where


if __name__ == "__main__":
    sys.exit(main())
