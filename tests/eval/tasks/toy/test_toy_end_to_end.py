"""A second task through the whole harness: the toy task's demonstrations, training, and an
evaluation with the real runner, the real sampler and the learned and mujoco backends."""

import json

import numpy as np
import pytest

from eval.cli import main
from eval.config import CONFIG_VERSION


def test_eval_runs_base_and_both_guided_methods(toy_run, tmp_path, capsys):
    out = tmp_path / "eval"
    rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
               "--methods", "base", "guided-learned", "guided-mujoco", "--episodes", "3", "--spec", "G(hand_y < 0)",
               "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    table = capsys.readouterr().out
    for row in ("| Base policy | 3 |", "| Guidance (learned) | 3 |", "| Guidance (mujoco) | 3 |"):
        assert row in table
    eps = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    by = {m: [e for e in eps if e["method"] == m] for m in ("base", "guided-learned", "guided-mujoco")}
    assert all(len(v) == 3 for v in by.values())
    assert all(e["success"] for e in by["base"])  # the tiny policy learned to reach the goal
    # the simulator is the scene itself: its guidance keeps the mass lower, at the default scale (robustness is
    # counted in the signals' scales, so metres need no scale of their own)
    assert np.mean([e["max_y_m"] for e in by["guided-mujoco"]]) < np.mean([e["max_y_m"] for e in by["base"]])
    # each backend's guidance raised the robustness it predicts, chunk by chunk
    for m in ("guided-learned", "guided-mujoco"):
        chunks = [c for e in by[m] for c in e["chunks"] if c["guided"]]
        assert chunks and np.mean([c["rho_final"] - c["rho_first"] for c in chunks]) > 0
    setup = json.loads((out / "setup.json").read_text())
    assert setup["config"]["task"] == "toy" and setup["config"]["guidance"]["scale"] == 0.5
    assert set(setup["sha256"]) == {str(toy_run / "policy.pt"), str(toy_run / "wm.pt")}
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == set(by) and summary["base"]["episodes"] == 3
    for f in ("table.md", "table.csv", "table.png", "robustness_per_chunk.png"):
        assert (out / f).stat().st_size > 0, f


def test_guidance_through_the_mjx_adjoint(toy_run, tmp_path, capsys):
    """``guided-mjx``: the sampler backpropagates through MJX's reverse mode (no estimate) and
    raises the robustness it predicts, as the mujoco backend's finite differences do."""
    pytest.importorskip("mujoco.mjx")
    out = tmp_path / "eval"
    rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
               "--methods", "guided-mjx", "--episodes", "1", "--spec", "G(hand_y < 0)", "--last-k", "2",
               "--final-steps", "1", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert "| Guidance (mjx) | 1 |" in capsys.readouterr().out
    (ep,) = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    chunks = [c for c in ep["chunks"] if c["guided"] and c["guided_steps"]]
    assert chunks and np.mean([c["rho_final"] - c["rho_first"] for c in chunks]) > 0


def test_fidelity_check_of_the_toy_scene_matches_to_rounding(toy_run):
    from eval.fidelity import compare_cases, demo_starts, record_cases
    from eval.tasks.robomimic import read_dataset
    from eval.tasks.toy import TASK

    eps, _ = read_dataset(toy_run / "toy.hdf5", TASK.state_layout)
    cases = record_cases(TASK, demo_starts(eps, 3, TASK.prediction_horizon), TASK.prediction_horizon)
    rep = compare_cases(TASK, cases, "mujoco")
    assert rep["states"] == 3 and rep["max"]["hand_pos_m"] < 1e-12  # the same MuJoCo, the same steps
    assert rep["floor_max"]["hand_pos_m"] > 0  # robosuite-free floors still measure something


def test_gradient_comparison_over_the_toy_task(toy_run, tmp_path):
    from diffsim_guide.checkpoint import load_policy
    from eval.compare_gradients import compare, write_report
    from eval.config import EvalConfig
    from eval.tasks.robomimic import read_dataset
    from eval.tasks.toy import TASK

    eps, _ = read_dataset(toy_run / "toy.hdf5", TASK.state_layout)
    config = EvalConfig(task="toy", policy=str(toy_run / "policy.pt"), wm=str(toy_run / "wm.pt"), spec="G(hand_y < 0)")
    report = compare(TASK, load_policy(config.policy), config, eps, n_states=3, full=2, steps=(1e-2,))
    assert len(report["rows"]) == 3 and all("fd_0.01" in r for r in report["rows"][:2]) and "fd_0.01" not in report["rows"][2]
    assert all(set(r["errors"]) == {"hand_y"} and len(r["errors"]["hand_y"]) == 16 for r in report["rows"])
    summary = write_report(report, tmp_path)
    assert summary["all"]["states"] == 3 and -1 <= summary["all"]["fd_0.01"]["cos"] <= 1
    assert "| free | 3 |" in (tmp_path / "gradients.md").read_text()


def test_gradient_comparison_with_the_autodiff_column_resumes(toy_run, tmp_path):
    """The mjx backend's reverse-mode gradient as the third column: on the toy's smooth dynamics
    it is the gradient that small-step central differences estimate; a second run keeps the rows."""
    pytest.importorskip("mujoco.mjx")
    from diffsim_guide.checkpoint import load_policy
    from eval.compare_gradients import compare, write_report
    from eval.config import EvalConfig
    from eval.tasks.robomimic import read_dataset
    from eval.tasks.toy import TASK

    eps, _ = read_dataset(toy_run / "toy.hdf5", TASK.state_layout)
    config = EvalConfig(task="toy", policy=str(toy_run / "policy.pt"), wm=str(toy_run / "wm.pt"), spec="G(hand_y < 0)")
    policy, rows = load_policy(config.policy), tmp_path / "rows.jsonl"
    report = compare(TASK, policy, config, eps, n_states=2, full=2, steps=(1e-4,), autodiff="mjx", rows_file=rows)
    for r in report["rows"]:
        assert r["autodiff"]["vs"]["fd_0.0001"]["cos"] > 0.999
        assert abs(r["autodiff"]["vs"]["fd_0.0001"]["norm_ratio"] - 1) < 1e-3
        assert isinstance(r["autodiff"]["step_raises_sim"], bool) and r["autodiff"]["s"] > 0
    again = compare(TASK, policy, config, eps, n_states=3, full=2, steps=(1e-4,), autodiff="mjx", rows_file=rows)
    assert again["rows"][:2] == report["rows"] and "autodiff" not in again["rows"][2]
    assert len(rows.read_text().splitlines()) == 3
    part = compare(TASK, policy, config, eps, n_states=3, full=2, steps=(1e-4,), rows_file=tmp_path / "part.jsonl",
                   first_state=2)  # another process's range: the same state 2
    assert [r["state"] for r in part["rows"]] == [2] and part["rows"][0]["t"] == again["rows"][2]["t"]
    write_report(again, tmp_path)
    md = (tmp_path / "gradients.md").read_text()
    assert "The autodiff gradient (mjx) against each estimator" in md and "| free |" in md


def test_gradient_comparison_command_resumes_and_reports_its_rows(toy_run, tmp_path, capsys):
    out = tmp_path / "grads"
    args = ["compare-gradients", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
            "--data", str(toy_run / "toy.hdf5"), "--spec", "G(hand_y < 0)", "--states", "2", "--full", "1",
            "--steps", "1e-2", "--out", str(out)]
    assert main(args) == 0
    assert main(args) == 2 and "pass --resume" in capsys.readouterr().err  # nothing overwritten
    assert main(args[:-4] + ["--steps", "1e-3", "--out", str(out), "--resume"]) == 2  # other settings: refused
    assert "steps" in capsys.readouterr().err
    rows = (out / "rows.jsonl").read_text().splitlines()
    assert len(rows) == 2 and (out / "request.json").exists()
    (out / "rows.jsonl").write_text(rows[1] + "\n")  # a range of another process, say
    assert main(["compare-gradients", "--task", "toy", "--report-only", "--out", str(out)]) == 0
    assert "1 states (0 with full simulator gradients;" in (out / "gradients.md").read_text()


def test_per_phase_fills_each_phase_and_stops(toy_run, tmp_path):
    """--per-phase N: rows only while their phase has fewer than N, every row in full, and the
    draws stop once every phase has its N (the toy task has one phase)."""
    out = tmp_path / "pp"
    assert main(["compare-gradients", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm",
                 str(toy_run / "wm.pt"), "--data", str(toy_run / "toy.hdf5"), "--spec", "G(hand_y < 0)", "--states", "50",
                 "--full", "0", "--per-phase", "2", "--steps", "1e-2", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in (out / "rows.jsonl").read_text().splitlines()]
    assert [r["state"] for r in rows] == [0, 1] and all("fd_0.01" in r for r in rows)


def test_sim_from_lends_the_simulator_gradients_to_another_world_models_comparison(toy_run, tmp_path, capsys):
    """A second world model compared on the same states with --sim-from: its rows carry the
    first comparison's simulator gradients (no new estimate: the same numbers and seconds) and
    its own learned ones; a comparison of other states refuses to borrow them."""
    common = ["compare-gradients", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--data",
              str(toy_run / "toy.hdf5"), "--spec", "G(hand_y < 0)", "--states", "2", "--full", "2", "--steps", "1e-2"]
    a, b = tmp_path / "a", tmp_path / "b"
    tuned = tmp_path / "wm_tuned.pt"  # the other model: the toy one fine-tuned (train-wm --init)
    assert main(["train-wm", "--task", "toy", "--data", str(toy_run / "toy.npz"), "--init", str(toy_run / "wm.pt"),
                 "--steps", "30", "--batch-size", "64", "--lr", "1e-3", "--out", str(tuned)]) == 0
    assert json.loads(tuned.with_suffix(".train.json").read_text())["fine_tuned"]
    assert main([*common, "--wm", str(toy_run / "wm.pt"), "--out", str(a)]) == 0
    assert main([*common, "--wm", str(tuned), "--sim-from", str(a), "--out", str(b)]) == 0
    ra, rb = ([json.loads(line) for line in (d / "rows.jsonl").read_text().splitlines()] for d in (a, b))
    for x, y in zip(ra, rb):
        for k in ("fd_0.01", "smooth"):
            assert y[k]["g"] == x[k]["g"] and y[k]["s"] == x[k]["s"]
        assert y["learned_grad_norm"] != x["learned_grad_norm"]  # the other model's own gradient
    capsys.readouterr()
    assert main([*common[:-2], "--steps", "5e-2", "--wm", str(toy_run / "wm.pt"), "--sim-from", str(a), "--out",
                 str(tmp_path / "c")]) != 0
    assert "compared other states or estimators: steps differ" in capsys.readouterr().err


def test_a_formula_suite_shares_the_base_episodes(toy_run, tmp_path, capsys):
    suite = tmp_path / "suite.toml"
    suite.write_text('[[spec]]\nname = "low"\nformula = "G(hand_y < 0.02)"\n\n'
                     '[[spec]]\nname = "deadline"\nformula = "F[0,30](goal_dist < 0.05)"\nanchor = "episode"\n')
    out = tmp_path / "suite"
    rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
               "--methods", "base", "guided-learned", "--episodes", "2", "--spec-file", str(suite), "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["base", "deadline", "low"]
    base = [json.loads(line) for line in (out / "base" / "episodes.jsonl").read_text().splitlines()]
    assert len(base) == 2 and all(set(e["scores"]) == {"G(hand_y < 0.02)", "F[0,30](goal_dist < 0.05)"} for e in base)
    assert not (out / "low" / "episodes.jsonl").read_text().count('"method": "base"')  # base ran once, in base/
    s = json.loads((out / "suite.json").read_text())  # named after suite.toml
    rows = {r["name"]: r for r in s["rows"]}
    assert rows["deadline"]["reading"] == "episode" and rows["low"]["reading"] == "receding"
    for r in rows.values():
        assert set(r["methods"]) == {"base", "guided-learned"} and r["methods"]["base"]["reading"]["n"] == 2
        assert "formula" in r["methods"]["guided-learned"]["vs_base"]
    setup = json.loads((out / "deadline" / "setup.json").read_text())
    assert setup["config"]["guidance"]["anchor"] == "episode" and setup["config"]["spec"] == "F[0,30](goal_dist < 0.05)"
    table = (out / "suite.md").read_text()
    assert table.count("| Base policy |") == 2 and "`F[0,30](goal_dist < 0.05)` | episode |" in table
    # a second suite file over one of the formulas adds the simulator's row beside base's and the learned one's
    more = tmp_path / "more.toml"
    more.write_text('[[spec]]\nname = "low"\nformula = "G(hand_y < 0.02)"\n')
    rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
               "--methods", "guided-mujoco", "--episodes", "2", "--spec-file", str(more), "--out", str(out), "--resume"])
    assert rc == 0, capsys.readouterr().err
    rows = json.loads((out / "more.json").read_text())["rows"]
    assert len(rows) == 1 and set(rows[0]["methods"]) == {"base", "guided-learned", "guided-mujoco"}
    assert "vs_base" in rows[0]["methods"]["guided-mujoco"]
    assert len((out / "base" / "episodes.jsonl").read_text().splitlines()) == 2  # base did not run again


@pytest.mark.parametrize("during", ["always", "contact"])
def test_the_simulator_judges_the_chunks_it_is_asked_to(toy_run, tmp_path, capsys, during):
    """guided-learned+mujoco --judge-samples 2: the simulator's exact rollout judges each guided
    chunk (always), or only those at the task's contact (the toy's point mass touches nothing:
    none), and a judged chunk never predicts worse than the policy's own reference."""
    out = tmp_path / during
    rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
               "--methods", "guided-learned+mujoco", "--final-steps", "0", "--judge-samples", "2",
               "--judge-during", during, "--episodes", "2", "--spec", "G(hand_y < 0)", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    eps = [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]
    chunks = [c for e in eps for c in e["chunks"] if c["guided"]]
    assert chunks and all(c["judged"] is (during == "always") for c in chunks)
    if during == "always":
        assert all(c["rho_final"] >= c["rho_first"] - 1e-9 for c in chunks)
    setup = json.loads((out / "setup.json").read_text())
    assert setup["config_version"] == CONFIG_VERSION and setup["config"]["guidance"]["judge_samples"] == 2


def test_judge_options_without_a_judge_are_refused(toy_run, tmp_path, capsys):
    rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
               "--methods", "guided-learned", "--judge-samples", "4", "--episodes", "1", "--out", str(tmp_path / "x")])
    assert rc == 2 and "act only on a guided-A+B method" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_a_conflict_stops_guidance_and_keeps_the_task(toy_run, tmp_path, capsys):
    """A wish against the task (the hand held back from the goal, every lag declined: --progress-tol 0
    --progress-keep 1): after --conflict-after declines in a row the episode stops guiding, records
    the step, and the table says so; with the latch off (0) guidance goes on."""
    def run(out, after):
        rc = main(["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
                   "--methods", "guided-learned", "--episodes", "3", "--spec", "G(hand_x < 0.02)", "--final-steps",
                   "0", "--progress-tol", "0", "--progress-keep", "1", "--conflict-after", str(after), "--out", str(out)])
        assert rc == 0, capsys.readouterr().err
        return [json.loads(line) for line in (out / "episodes.jsonl").read_text().splitlines()]

    stopped = [e for e in run(tmp_path / "latch", 2) if e["conflict_step"] is not None]
    assert stopped, "the wish conflicts with the task: some episode's guidance stops"
    for e in stopped:
        after = [c for c in e["chunks"] if c["t"] > e["conflict_step"]]
        assert after and not any(c["guided"] for c in after)  # the policy's own from then on
        before = [c for c in e["chunks"] if c["t"] <= e["conflict_step"]]
        assert [c["declined_progress"] for c in before[-2:]] == [True, True]
    assert "a conflict stopped guidance in" in (tmp_path / "latch" / "table.md").read_text()
    assert all(e["conflict_step"] is None for e in run(tmp_path / "never", 0))
