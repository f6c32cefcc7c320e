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


def test_train_policy_refuses_zero_steps(capsys, tmp_path):
    from pathlib import Path

    data = Path(__file__).resolve().parents[1] / "data" / "can_arrays.npz"
    rc = main(["train-policy", "--data", str(data), "--out", str(tmp_path / "p.pt"), "--steps", "0"])
    assert rc == 2 and "steps and batch size must be at least 1" in capsys.readouterr().err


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
    monkeypatch.setattr(eval.suite, "summarize_suite", lambda *a, **k: {"rows": [], "seeds": [], "task_rates": []})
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
