"""The command line: help that teaches, clear errors without tracebacks."""

import pytest

from eval.cli import main


def test_help_lists_the_commands(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    import re

    for cmd in ("demos", "arrays", "train-policy", "train-wm", "eval-wm", "eval", "rollouts", "check-sim", "compare-gradients",
                "signals"):
        assert re.search(rf"^    {cmd} +\w", out, re.MULTILINE), cmd  # listed with its one-line help


def test_malformed_formula_names_the_column(capsys, tmp_path):
    assert main(["eval", "--spec", "G(can_tilt_deg < )", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "column 18" in err and "^" in err and "Traceback" not in err


def test_unknown_signal_lists_the_known_ones(capsys, tmp_path):
    rc = main(["eval", "--spec", "G(tilt < 5)", "--episodes", "1", "--methods", "guided-learned", "--out", str(tmp_path)])
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown signal(s) ['tilt']" in err and "can_tilt_deg" in err


def test_missing_dataset_is_a_clear_error(capsys, tmp_path):
    assert main(["train-wm", "--data", str(tmp_path / "nope.hdf5"), "--out", str(tmp_path / "w.pt")]) == 2
    assert "no dataset at" in capsys.readouterr().err


def test_eval_with_ray_missing_says_how_to_install_it(capsys, tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    rc = main(["eval", "--ray", "--methods", "base", "--episodes", "1", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "pip install -e '.[ray]'" in err and "Traceback" not in err


def test_train_policy_refuses_zero_steps(capsys, tmp_path, toy_run):
    data = toy_run / "toy.npz"  # a real file
    assert data.is_file()
    rc = main(["train-policy", "--task", "toy", "--data", str(data), "--out", str(tmp_path / "p.pt"), "--steps", "0"])
    assert rc == 2 and "--steps must be at least 1" in capsys.readouterr().err


def test_a_bad_suite_is_refused_before_any_episode(tmp_path, capsys):
    from eval.cli import main

    cases = {
        "nothing.toml": ("", "no [[spec]] entries"),
        "broken.toml": ("[[spec]\n", "not valid TOML"),
        "unknown.toml": ('[[spec]]\nname = "a"\nformula = "G(nope < 1)"\n', "unknown signal(s) ['nope']"),
        "syntax.toml": ('[[spec]]\nname = "a"\nformula = "G(hand_y < )"\n', "spec 1 (a)"),
        "anchor.toml": ('[[spec]]\nname = "a"\nformula = "G(hand_y < 1)"\nanchor = "later"\n', "anchor must be"),
        "names.toml": ('[[spec]]\nname = "a"\nformula = "G(hand_y < 1)"\n[[spec]]\nname = "a"\nformula = "G(hand_y < 2)"\n',
                       "names repeat"),
        "base.toml": ('[[spec]]\nname = "base"\nformula = "G(hand_y < 1)"\n', "not 'base'"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        out = tmp_path / ("out_" + name)
        assert main(["eval", "--task", "toy", "--spec-file", str(path), "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err, (name, err)
        assert not out.exists()
    assert main(["eval", "--task", "toy", "--spec-file", str(tmp_path / "missing.toml")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_a_suite_of_whole_episode_formulas_alone_is_accepted(toy_run, tmp_path, capsys, monkeypatch):
    """A suite whose formula needs the episode anchor, without base, passes the checks and runs
    with its anchor (the runs themselves are replaced: the validation is under test)."""
    import eval.suite
    from eval.cli import main

    ran = []
    monkeypatch.setattr(eval.suite, "summarize_suite", lambda *a, **k: {"rows": [], "seeds": [], "task_rates": [], "horizon": 16})
    monkeypatch.setattr("eval.runner.run_evaluation",
                        lambda task, cfg, ms, seeds, out, **kw: ran.append((cfg.spec, cfg.guidance.anchor, ms)) or [])
    path = tmp_path / "s.toml"
    path.write_text('[[spec]]\nname = "late"\nformula = "F[0,300](hand_y < 0)"\nanchor = "episode"\n')
    args = ["eval", "--task", "toy", "--spec-file", str(path), "--methods", "guided-learned", "--wm", str(toy_run / "wm.pt"),
            "--out", str(tmp_path / "o")]
    assert main(args + ["--policy", str(tmp_path / "x.pt")]) == 2  # a missing checkpoint is refused
    assert "x.pt" in capsys.readouterr().err and not ran
    assert main(args + ["--policy", str(toy_run / "policy.pt")]) == 0, capsys.readouterr().err
    assert ran == [("F[0,300](hand_y < 0)", "episode", ["guided-learned"])]


def test_random_options_give_a_clear_error_or_a_run(toy_run, tmp_path_factory, monkeypatch):
    """Random option vectors through the CLI's validation: either exit 2 with one line and no
    traceback, before anything is written, or a run that starts (the run itself is replaced)."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from eval.cli import main

    started = []
    monkeypatch.setattr("eval.runner.run_evaluation", lambda *a, **k: started.append(1) or [])
    number = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-3, 50), st.sampled_from([0, 1, 1e-9]))
    options = st.fixed_dictionaries({}, optional={
        "--scale": number, "--temperature": number, "--margin": number, "--final-lr": number, "--sim-step": number,
        "--episodes": st.integers(-2, 3), "--workers": st.integers(-1, 2), "--rank-samples": st.integers(-1, 3),
        "--last-k": st.integers(-2, 12), "--final-steps": st.integers(-2, 3), "--sim-samples": st.integers(-1, 3),
        "--spec": st.sampled_from(["G(hand_y < 0.1)", "G(hand_y <", "F[0,5](goal_dist < 0.05)", "G(nope < 1)",
                                   "F[0,40](hand_y < 0)"]),
        "--anchor": st.sampled_from(["chunk", "episode"]),
        "--methods": st.lists(st.sampled_from(["base", "guided-learned", "rank-learned", "guided-mujoco", "guided-foo"]),
                              min_size=1, max_size=3),
    })

    @settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(opts=options)
    def check(opts):
        out = tmp_path_factory.mktemp("run") / "out"
        argv = ["eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"), "--wm", str(toy_run / "wm.pt"),
                "--out", str(out)]
        for k, v in opts.items():
            argv += [k, *map(str, v)] if isinstance(v, list) else [f"{k}={v}"]  # '=': negative numbers too
        n = len(started)
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as e:  # argparse: a value of the wrong type
                rc = e.code
        text = err.getvalue()
        assert "Traceback" not in text
        if rc == 0:
            assert len(started) == n + 1
        else:
            assert rc == 2 and len(started) == n and not out.exists(), (argv, text)
            lines = text.strip().splitlines()
            if lines and lines[0].startswith("usage:"):  # argparse's own errors show the usage
                lines = lines[-1:]
            assert lines and lines[0].startswith("diffsim-guide eval: error: "), text
            formula = "at column" in lines[0] and len(lines) == 3 and lines[2].strip() == "^"  # excerpt and caret
            assert len(lines) == 1 or formula, text

    check()


def test_every_shipped_suite_loads_against_its_tasks_signals():
    from pathlib import Path

    from eval.suite import load_suite
    from eval.tasks import get_task

    root = Path(__file__).resolve().parents[2] / "eval" / "tasks"
    files = sorted(root.glob("*/specs*.toml"))
    assert {f.name for f in files} >= {"specs.toml", "specs_sim.toml", "specs_heldout.toml", "specs_path.toml",
                                        "specs_contact.toml"}
    for f in files:
        task = get_task(f.parent.name)
        suite = load_suite(f, {s.name for s in task.signal_table}, task.phases)
        assert len({s.name for s in suite}) == len(suite) >= 2, f


def test_no_default_output_is_a_shipped_path():
    """Every command's default output lies under runs/ (ignored by git): a command run with its
    defaults never writes over a tracked file."""
    import subprocess
    from pathlib import Path

    from eval.cli import build_parser
    from eval.tasks import get_task, names

    root = Path(__file__).resolve().parents[2]
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    defaults = {f"{name} --out": next((a.default for a in p._actions if a.dest == "out"), None)
                for name, p in sub.choices.items()}
    defaults.update({f"{t} default_data": get_task(t).default_data for t in names()})
    from eval.commands.common import TASK_FOLDER_OUTPUTS

    defaults.update({f"{c} --out, {t}": f"runs/{t}/{folder}" for c, folder in TASK_FOLDER_OUTPUTS.items() for t in names()})
    given = {k: v for k, v in defaults.items() if v}
    assert "eval --out, can" in given and "can default_data" in given
    for what, path in given.items():
        assert Path(path).parts[0] == "runs", f"{what} defaults to {path}, outside runs/"
    ignored = subprocess.run(["git", "check-ignore", "-q", "runs/x"], cwd=root).returncode
    assert ignored in (0, 128), "runs/ must be ignored by git"  # 128: not a git checkout (an unpacked copy)


def test_a_failure_during_the_work_exits_1_with_its_traceback_kept(tmp_path, monkeypatch, capsys):
    """Bad input is exit 2 (nothing done); an internal error is exit 1, not reported as bad input,
    its traceback kept in the run's folder."""
    from pathlib import Path

    import eval.cli as cli

    def broken(args):
        Path(args.out).mkdir(parents=True, exist_ok=True)
        raise KeyError("a bug")

    monkeypatch.setattr(cli, "cmd_eval", broken)
    out = tmp_path / "run"
    rc = cli.main(["eval", "--methods", "base", "--episodes", "1", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1 and "failed: KeyError" in err and "error:" not in err
    assert "KeyError: 'a bug'" in (out / "error.txt").read_text()


def test_eval_and_compare_gradients_default_to_their_task_folder(monkeypatch):
    """Without --out, a task's eval and compare-gradients write under runs/TASK/, so that a run of
    one task never meets another's (the second would be refused as a resume of the first)."""
    from eval import cli

    seen = {}

    def record(args):
        seen[(args.command, args.task)] = args.out
        return 0

    monkeypatch.setattr(cli, "build_parser", _parser_recording(cli.build_parser, record))
    for task in ("can", "lift"):
        for command in ("eval", "compare-gradients"):
            assert cli.main([command, "--task", task]) == 0
    assert seen == {("eval", "can"): "runs/can/eval", ("compare-gradients", "can"): "runs/can/gradients",
                    ("eval", "lift"): "runs/lift/eval", ("compare-gradients", "lift"): "runs/lift/gradients"}


def _parser_recording(build, record):
    """``build_parser`` whose every command runs ``record(args)`` instead of its work."""
    def built(*a, **k):
        parser = build(*a, **k)
        for action in parser._actions:
            if action.dest == "command":
                for sub in action.choices.values():
                    sub.set_defaults(func=record)
        return parser
    return built
