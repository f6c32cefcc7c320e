"""Bad input, as a new user gives it: one test per defect of the reliability pass (issue 19),
each a clear one-line error (exit 2) before any work and before anything is written, or the
right result. The shared shape: ``refused(argv, message)``. Elsewhere, beside the code they
test: resume with other settings, torn lines and strict JSON (``test_runner.py``), long
formulas, constants and non-ASCII digits (``tests/stl/test_parser.py``), random option vectors
(``test_cli.py``)."""

import sys

import h5py
import numpy as np
import pytest

from eval.cli import main


def refused(capsys, argv, message, out=None, lines=1):
    """``argv`` exits 2 with ``lines`` short lines (one; a formula's error adds the excerpt and
    its caret) naming ``message``, no traceback, and writes no ``out``."""
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, (argv, err)
    assert message in err and "Traceback" not in err, (argv, err)
    assert len(err.strip().splitlines()) == lines and all(len(line) < 100 for line in err.splitlines()[1:]), err
    assert out is None or not out.exists(), out


@pytest.fixture
def toy_eval(toy_run, tmp_path):
    """The toy task's eval command line with its checkpoints and one episode, and its --out."""
    out = tmp_path / "out"
    return ["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
            "--episodes", "1", "--out", str(out)], out


@pytest.fixture
def files(tmp_path):
    """Files that are not what they claim to be."""
    (tmp_path / "empty.pt").write_bytes(b"")
    (tmp_path / "random.pt").write_bytes(np.random.default_rng(0).bytes(200))
    (tmp_path / "folder.pt").mkdir()
    (tmp_path / "text.hdf5").write_text("not hdf5\n")
    (tmp_path / "afile").write_text("x")
    np.savez(tmp_path / "objects.npz", a=np.array([{"x": 1}], dtype=object))
    return tmp_path


# 1. a configuration error became a per-episode failure and exit 0
@pytest.mark.parametrize("extra, message", [
    (["--wm", "POLICY", "--methods", "base", "guided-learned"], "is not a world model checkpoint"),
    (["--wm", "MISSING", "--methods", "base", "guided-learned"], "no checkpoint at"),
    (["--methods", "guided-foo"], "unknown dynamics 'foo'"),
    (["--methods", "guided-warp"], "warp-lang and mujoco-warp"),
    (["--temperature", "0"], "temperature must be > 0"),
    (["--rank-samples", "0"], "--rank-samples must be at least 1"),
    (["--scale", "nan"], "scale must be a finite number"),
    (["--scale", "inf"], "scale must be a finite number"),
])
def test_a_configuration_error_stops_before_any_episode(toy_eval, toy_run, capsys, monkeypatch, extra, message):
    monkeypatch.setitem(sys.modules, "warp", None)  # warp absent, wherever this runs
    argv, out = toy_eval
    extra = [{"POLICY": str(toy_run / "policy.pt"), "MISSING": str(toy_run / "missing.pt")}.get(a, a) for a in extra]
    refused(capsys, argv + extra, message, out)


# 3. repeated methods counted a seed twice
def test_methods_are_unique(toy_eval, capsys, monkeypatch):
    argv, out = toy_eval
    refused(capsys, argv + ["--methods", "base", "base"], "methods repeat", out)
    ran = []
    monkeypatch.setattr("eval.runner.run_evaluation", lambda task, cfg, methods, *a, **k: ran.append(methods) or [])
    assert main(argv + ["--dynamics", "mujoco", "--methods", "base", "guided-mujoco"]) == 0
    assert ran == [["base", "guided-mujoco"]]  # --dynamics does not add guided-mujoco a second time


# 4. accepted and silently wrong
@pytest.mark.parametrize("extra, message", [
    (["--scale=-1"], "scale must be >= 0"),
    (["--sim-step", "0", "--methods", "guided-mujoco"], "sim step must be > 0"),
    (["--episodes", "0"], "--episodes must be at least 1"),
    (["--episodes=-3"], "--episodes must be at least 1"),
    (["--workers", "0"], "--workers must be at least 1"),
])
def test_values_that_would_run_wrong_are_refused(toy_eval, capsys, extra, message):
    argv, out = toy_eval
    refused(capsys, argv + extra, message, out)


@pytest.mark.parametrize("extra, message", [
    (["--steps=-5"], "steps and batch size must be at least 1"),
    (["--steps", "0"], "steps and batch size must be at least 1"),
    (["--batch-size", "0"], "steps and batch size must be at least 1"),
    (["--horizon", "0"], "--horizon must be at least 1"),
])
def test_world_model_training_refuses_an_empty_schedule(toy_run, tmp_path, capsys, extra, message):
    out = tmp_path / "wm.pt"
    refused(capsys, ["train-wm", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(out)] + extra, message, out)


# 5. tracebacks where a clear error belongs
@pytest.mark.parametrize("name, message", [
    ("empty.pt", "is not a torch checkpoint"),
    ("random.pt", "is not a torch checkpoint"),
    ("folder.pt", "is a directory, not a checkpoint"),
])
def test_a_policy_that_is_not_a_checkpoint(toy_eval, files, capsys, name, message):
    argv, out = toy_eval
    refused(capsys, argv + ["--policy", str(files / name)], message, out)


@pytest.mark.parametrize("command", [["eval-wm", "--wm", "WM"], ["train-policy", "--out", "OUT/p.pt"],
                                     ["arrays", "--out", "OUT/a.npz"], ["train-wm", "--out", "OUT/w.pt"]])
def test_data_that_is_not_hdf5(toy_run, files, capsys, command):
    argv = [{"WM": str(toy_run / "wm.pt")}.get(a, a).replace("OUT", str(files)) for a in command]
    refused(capsys, argv + ["--task", "toy", "--data", str(files / "text.hdf5")], "is not an HDF5 file")


def test_an_npz_of_objects_is_named_not_unpickled(files, capsys):
    refused(capsys, ["train-wm", "--task", "toy", "--data", str(files / "objects.npz"), "--out", str(files / "w.pt")],
            "is not a training-arrays file")


@pytest.mark.parametrize("where, message", [
    ("afile/out", "afile is a file, not a folder"),
    ("afile", "is a file, not a folder"),
    ("/proc/diffsim-guide-out", "cannot write in /proc"),
])
def test_an_out_that_cannot_be_written_is_refused_before_any_work(toy_run, files, capsys, where, message):
    out = files / where if not where.startswith("/") else where
    refused(capsys, ["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--episodes", "1",
                     "--methods", "base", "--out", str(out)], message)
    refused(capsys, ["train-wm", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", f"{out}/wm.pt"],
            "is a file, not a folder" if "afile" in where else message)
    refused(capsys, ["train-wm", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(files)],
            "is a folder; give the file to write")


def _demos_with_validation(src, dst, keep: int):
    """A copy of the demonstrations ``src`` with only ``keep`` validation episodes."""
    dst.write_bytes(src.read_bytes())
    with h5py.File(dst, "a") as f:
        valid = f["mask/valid"][:keep]
        del f["mask/valid"]
        f.create_dataset("mask/valid", data=valid, dtype=h5py.string_dtype() if keep == 0 else valid.dtype)
    return dst


def test_check_sim_on_an_empty_validation_split_and_no_states(toy_run, tmp_path, capsys):
    data = _demos_with_validation(toy_run / "toy.hdf5", tmp_path / "none.hdf5", 0)
    refused(capsys, ["check-sim", "--task", "toy", "--data", str(data)], "has no validation demonstrations")
    refused(capsys, ["check-sim", "--task", "toy", "--data", str(toy_run / "toy.hdf5"), "--states", "0"],
            "--states must be at least 1")


# 6. a failed start left an empty episodes.jsonl, so the corrected command was refused
def test_a_failed_start_leaves_nothing_and_the_corrected_command_runs(toy_eval, capsys):
    argv, out = toy_eval
    refused(capsys, argv + ["--methods", "base", "--temperature", "0"], "temperature", out)
    assert main(argv + ["--methods", "base"]) == 0, capsys.readouterr().err
    assert len((out / "episodes.jsonl").read_text().splitlines()) == 1


# 7. unclear messages
def test_a_formula_of_2000_conjuncts_runs_from_the_command_line(toy_eval, capsys, monkeypatch):
    argv, out = toy_eval
    ran = []
    monkeypatch.setattr("eval.runner.run_evaluation", lambda task, cfg, *a, **k: ran.append(cfg) or [])
    flat = " & ".join(["G(hand_y < 0.5)"] * 2000)
    assert main(argv + ["--methods", "base", "--spec", flat]) == 0, capsys.readouterr().err
    import torch

    import stl

    (cfg,) = ran  # the run got the whole formula, and it scores a trace
    assert cfg.spec == flat
    rho = stl.parse(cfg.spec).robustness({"hand_y": torch.tensor([[0.0, 0.2, 0.4]])}, bounds="weak")
    assert float(rho[0]) == pytest.approx(0.1)
    nested = "(" * 2000 + "G(hand_y < 0.5)" + ")" * 2000
    refused(capsys, argv + ["--methods", "base", "--spec", nested], "nested deeper than 100 levels", lines=3)


def test_float16_signals_give_a_robustness_not_an_overflow():
    import torch

    import stl

    x = torch.linspace(0, 1, 16, dtype=torch.float16)
    for phi in (stl.parse("G(x < 2) U F(x > 0.5)"), stl.parse("F[0,3](x < 0.5) & G(x > -1)")):
        for semantics in ("exact", "smooth"):
            r = phi.robustness({"x": x}, semantics=semantics)
            assert torch.isfinite(r) and r.dtype == torch.float32
            assert torch.allclose(r, phi.robustness({"x": x.float()}, semantics=semantics))


# 8. minor
def test_one_validation_demonstration_is_said(toy_run, tmp_path, capsys):
    data = _demos_with_validation(toy_run / "toy.hdf5", tmp_path / "one.hdf5", 1)
    assert main(["check-sim", "--task", "toy", "--data", str(data), "--states", "2"]) == 0
    assert "has one validation demonstration: every state is drawn from it" in capsys.readouterr().err


def test_check_sim_with_warp_absent_stops_before_recording(toy_run, capsys, monkeypatch):
    import eval.fidelity

    monkeypatch.setitem(sys.modules, "warp", None)
    monkeypatch.setattr(eval.fidelity, "record_cases", lambda *a, **k: pytest.fail("recorded before checking warp"))
    refused(capsys, ["check-sim", "--task", "toy", "--data", str(toy_run / "toy.hdf5"), "--engine", "warp"],
            "warp-lang and mujoco-warp")


# the second reliability pass (issue 29): counts and seeds beyond what a command can do
@pytest.mark.parametrize("extra, message", [
    (["--episodes", "1000000000000"], "--episodes must be at most 100,000"),
    (["--first-seed", "-1"], "leaves the task's evaluation seeds"),
    (["--first-seed", str(2**70)], "leaves the task's evaluation seeds"),
    (["--first-seed", "5"], "leaves the task's evaluation seeds [1,000,000, 2,000,000)"),
    (["--workers", "100000"], "--workers must be at most 256"),
    (["--rank-samples", "1000000"], "--rank-samples must be at most 4,096"),
])
def test_counts_and_seeds_beyond_the_command_are_refused(toy_eval, capsys, extra, message):
    import resource

    argv, out = toy_eval
    refused(capsys, argv + extra, message, out)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss < 4 * 1024 * 1024  # kB: no allocation for the count


@pytest.mark.parametrize("command, message", [
    (["check-sim", "--states", "1000000000"], "--states must be at most 10,000"),
    (["compare-gradients", "--states", "1000000000"], "--states must be at most 10,000"),
    (["compare-gradients", "--states", "2", "--full", "5"], "must be below --states"),
    (["compare-gradients", "--full", "-1"], "--full must be at least 0"),
    (["compare-gradients", "--first-state", "-1"], "--first-state must be at least 0"),
    (["compare-gradients", "--steps", "0"], "--steps must be finite numbers > 0"),
    (["compare-gradients", "--steps", "nan"], "--steps must be finite numbers > 0"),
    (["rollouts", "--first-seed", "-10000000000"], "leaves the task's rollout seeds"),
    (["demos", "--workers", "0"], "--workers must be at least 1"),
])
def test_other_commands_refuse_counts_before_work(toy_run, tmp_path, capsys, command, message):
    extra = ["--out", str(tmp_path / "o")] if command[0] in ("compare-gradients", "rollouts", "demos") else []
    if command[0] == "demos":
        extra = ["--out", str(tmp_path / "d.hdf5")]
    refused(capsys, command + ["--task", "toy"] + extra, message)


@pytest.mark.parametrize("extra, message", [
    (["--lr", "inf"], "--lr must be a finite number > 0"),
    (["--lr", "nan"], "--lr must be a finite number > 0"),
    (["--lr", "0"], "--lr must be a finite number > 0"),
])
def test_training_refuses_a_learning_rate_that_cannot_train(toy_run, tmp_path, capsys, extra, message):
    for cmd in ("train-policy", "train-wm"):
        out = tmp_path / f"{cmd}.pt"
        refused(capsys, [cmd, "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(out)] + extra, message, out)
    refused(capsys, ["train-wm", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(tmp_path / "w.pt"),
                     "--hidden", "0"], "--hidden must be at least 1")
    refused(capsys, ["train-policy", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(tmp_path / "p.pt"),
                     "--down-dims", "0"], "--down-dims must be at least 1")


def test_results_cannot_be_silently_wrong(toy_eval, tmp_path, capsys, monkeypatch):
    """A repeated line counts once; a second run on a locked folder is refused naming the
    holder; a time limit that leaves episodes unrun exits 1 and says how many."""
    from eval import runner, store

    argv, out = toy_eval
    assert main(argv + ["--methods", "base", "--episodes", "2"]) == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    (out / "episodes.jsonl").write_text("\n".join(lines + lines[:1]) + "\n")
    eps = store.read_episodes(out / "episodes.jsonl")
    assert len(eps) == 2 and "1 repeated episode line(s) dropped" in capsys.readouterr().err
    with store.OutLock(out):
        refused(capsys, argv + ["--methods", "base", "--episodes", "3", "--resume"], "is in use by another run (pid")
    monkeypatch.setattr(runner, "_clock", iter([0.0] + [1e9] * 100).__next__)
    rc = main(argv + ["--methods", "base", "--episodes", "4", "--resume", "--time-limit", "1"])
    assert rc == 1 and "2 of 4 episodes did not run (the time limit)" in capsys.readouterr().err


@pytest.mark.parametrize("toml, message", [
    ('[[spec]]\nname = ".."\nformula = "G(hand_y < 0.5)"\n', "must start with a letter or digit"),
    ('[[spec]]\nname = "."\nformula = "G(hand_y < 0.5)"\n', "must start with a letter or digit"),
    ('[[spec]]\nname = "a"\nformula = "G(hand_y < 0.5)"\nconflict = "false"\n', "conflict must be a boolean"),
    ('[[spec]]\nname = 3\nformula = "G(hand_y < 0.5)"\n', "name must be a string"),
])
def test_a_suite_names_safe_folders_and_typed_fields(toy_eval, tmp_path, capsys, toml, message):
    argv, out = toy_eval
    (tmp_path / "s.toml").write_text(toml)
    refused(capsys, argv + ["--methods", "base", "guided-learned", "--spec-file", str(tmp_path / "s.toml")], message, out)
    refused(capsys, argv + ["--methods", "base", "--spec-file", str(tmp_path)], "is a directory")


def test_an_empty_out_or_spec_is_refused(toy_eval, capsys):
    argv, _ = toy_eval
    at = argv.index("--out")
    refused(capsys, argv[:at] + ["--out", ""], "give a path")
    refused(capsys, argv + ["--spec", ""], "--spec is empty")


@pytest.mark.parametrize("damage, message", [
    ("nan", "not finite numbers: nothing is trained on it"),
    ("inf", "not finite numbers: nothing is trained on it"),
    ("lengths", "(the sum of train_lengths, rows by features)"),
    ("shape", "rows by features"),
])
def test_arrays_that_would_train_garbage_are_refused_before_training(toy_run, tmp_path, capsys, damage, message):
    import numpy as np

    z = np.load(toy_run / "toy.npz")
    arrays = {k: z[k] for k in z.files}
    if damage in ("nan", "inf"):
        x = arrays["train_obs"].astype(float).copy()
        x[3, 0] = np.nan if damage == "nan" else np.inf
        arrays["train_obs"] = x
    elif damage == "lengths":
        arrays["train_lengths"] = arrays["train_lengths"][:-1]
    else:
        arrays["train_states"] = arrays["train_states"].reshape(-1)
    np.savez(tmp_path / "bad.npz", **arrays)
    for cmd in ("train-wm",) if damage == "shape" else ("train-wm", "train-policy"):  # the policy reads no states
        out = tmp_path / f"{cmd}.pt"
        refused(capsys, [cmd, "--task", "toy", "--data", str(tmp_path / "bad.npz"), "--out", str(out), "--steps", "1"],
                message, out)


def test_a_checkpoint_of_another_task_is_refused_before_any_episode(toy_run, tmp_path, capsys):
    import torch

    from diffsim_guide.checkpoint import load_plain

    assert load_plain(toy_run / "policy.pt")["task"] == "toy"  # train-policy records its task
    assert load_plain(toy_run / "wm.pt")["task"] == "toy"
    other = load_plain(toy_run / "policy.pt")
    other["task"] = "lift"
    torch.save(other, tmp_path / "lift_policy.pt")
    out = tmp_path / "run"
    refused(capsys, ["eval", "--task", "toy", "--policy", str(tmp_path / "lift_policy.pt"), "--wm", str(toy_run / "wm.pt"),
                     "--methods", "base", "--episodes", "1", "--out", str(out)],
            "was trained for the lift task, not toy", out)


def test_a_non_finite_loss_stops_training_with_exit_1_and_no_checkpoint(toy_run, tmp_path, capsys, monkeypatch):
    import torch

    import learned_wm.train
    from diffsim_guide.policy.diffusion import DiffusionPolicy

    def nan_loss(*args, **kwargs):
        return torch.tensor(float("nan"), requires_grad=True)

    monkeypatch.setattr(learned_wm.train, "rollout_loss", nan_loss)
    monkeypatch.setattr(DiffusionPolicy, "loss", lambda self, *a, **k: nan_loss())
    for cmd in ("train-wm", "train-policy"):
        out = tmp_path / f"{cmd}.pt"
        rc = main([cmd, "--task", "toy", "--data", str(toy_run / "toy.npz"), "--out", str(out), "--steps", "3"])
        err = capsys.readouterr().err
        assert rc == 1 and "the training loss is nan at step" in err, err
        assert not out.exists()


@pytest.mark.parametrize("extra, message", [
    (["--final-steps", str(10**9)], "--final-steps must be at most 1,000"),
    (["--sim-samples", str(10**9)], "--sim-samples must be at most 4,096"),
    (["--no-progress", "--progress-tol", "0.05"], "--no-progress turns off the progress rule"),
    (["--progress-budget", "0.5", "--no-progress"], "--progress-budget relaxes the progress rule"),
    (["--progress-budget", "1.5"], "progress_budget is a share of the steps left"),
    (["--rank-keeps-task", "--methods", "base", "guided-learned"], "--rank-keeps-task acts only on a rank-"),
])
def test_guidance_options_out_of_their_range_are_refused_before_any_work(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    rc = main(["eval", "--task", "toy", "--episodes", "1", "--out", str(out), *extra])
    assert rc == 2 and message in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("argv, message", [
    (["check-sim", "--task", "toy", "--threads", "-1"], "--threads must be at least 1"),
    (["check-sim", "--task", "toy", "--threads", "100000"], "--threads must be at most 256"),
    (["compare-gradients", "--task", "toy", "--threads", "0", "--out", "{out}"], "--threads must be at least 1"),
    (["demos", "--num", "1", "--noise-pos", "nan", "--out", "{out}/d.hdf5"], "--noise-pos must be a finite number"),
])
def test_counts_and_noise_out_of_range_are_refused(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main([a.format(out=out) for a in argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_output_file_under_a_file_or_at_a_folder_is_refused_before_any_work(tmp_path, capsys):
    a_file = tmp_path / "f.txt"
    a_file.write_text("x")
    for option, path, message in (("--json", a_file / "r.json", "is a file, not a folder"),
                                  ("--save-cases", tmp_path, "is a folder")):
        assert main(["check-sim", "--task", "toy", option, str(path)]) == 2
        assert message in capsys.readouterr().err


def test_a_suite_file_with_a_byte_order_mark_loads(tmp_path):
    from eval.suite import load_suite

    f = tmp_path / "s.toml"
    f.write_text('[[spec]]\nname = "a"\nformula = "G(hand_y < 0.1)"\n', encoding="utf-8-sig")
    assert [s.name for s in load_suite(f, {"hand_y"})] == ["a"]


# the third pass (issue 44): another task's files, weights that do not fit, argparse in one line
def test_another_tasks_policy_data_and_demonstrations_are_refused_before_work(tmp_path, capsys):
    from eval.tasks.can import TASK as CAN
    from eval.tasks.robomimic import export_arrays

    out = tmp_path / "out"
    refused(capsys, ["eval", "--task", "lift", "--policy", "checkpoints/policy.pt", "--episodes", "1", "--out", str(out)],
            "a checkpoint of another task?", out)
    export_arrays("data/can_valid.hdf5", tmp_path / "v.npz", CAN.obs_keys, CAN.state_layout)
    z = dict(np.load(tmp_path / "v.npz"))
    np.savez(tmp_path / "a.npz", **{**z, **{k.replace("valid_", "train_"): v for k, v in z.items() if k.startswith("valid_")}})
    for command in ("train-policy", "train-wm"):
        refused(capsys, [command, "--task", "lift", "--data", str(tmp_path / "a.npz"), "--steps", "2",
                         "--out", str(tmp_path / "m.pt")], "data of another task?", tmp_path / "m.pt")
    refused(capsys, ["check-sim", "--task", "lift", "--data", "data/can_valid.hdf5"], "demonstrations of another task?")


def test_a_checkpoint_whose_weights_do_not_fit_its_configuration_is_refused(tmp_path, capsys):
    import torch

    ck = torch.load("checkpoints/policy.pt", weights_only=True)
    torch.save({**ck, "config": {**ck["config"], "mlp_hidden": 2 * ck["config"]["mlp_hidden"]}}, tmp_path / "p.pt")
    out = tmp_path / "out"
    refused(capsys, ["eval", "--policy", str(tmp_path / "p.pt"), "--episodes", "1", "--out", str(out)],
            "its weights do not fit the model its configuration describes", out)


def test_an_option_argparse_refuses_is_one_line(capsys):
    with pytest.raises(SystemExit) as e:
        main(["eval", "--anchor", "bogus"])
    err = capsys.readouterr().err
    assert e.value.code == 2 and len(err.strip().splitlines()) == 1 and "invalid choice: 'bogus'" in err, err


def test_check_sim_refuses_a_backend_without_an_engine_before_the_progress_bar(capsys):
    refused(capsys, ["check-sim", "--task", "toy", "--engine", "learned"], "the learned dynamics has no simulator engine")
