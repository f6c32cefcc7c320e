"""The seam between the harness (``eval/*.py``) and the tasks (``eval/tasks/``): a task imports
nothing of the harness, and the harness imports no task by name (the registry finds them)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from eval.tasks import get_task, names

ROOT = Path(__file__).resolve().parents[3]


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out |= {f"{node.module}.{a.name}" for a in node.names}
    return out


def test_no_task_imports_the_harness():
    offenders = [(str(p.relative_to(ROOT)), m) for p in sorted((ROOT / "eval" / "tasks").rglob("*.py"))
                 for m in _imports(p) if m.startswith("eval.") and not m.startswith("eval.tasks")]
    assert not offenders, offenders


def test_the_harness_imports_no_task():
    tasks = tuple(f"eval.tasks.{n}" for n in names())
    offenders = [(str(p.relative_to(ROOT)), m) for p in sorted((ROOT / "eval").glob("*.py"))
                 for m in _imports(p) if m.startswith(tasks)]
    assert not offenders, offenders


def test_no_literal_prediction_horizon_in_the_harness():
    """The horizon comes from the policy or the task: no ``16`` in the code (docstrings and
    comments aside) of the modules that once wrote it."""
    for name in ("eval/rollouts", "eval/fidelity", "eval/compare_gradients", "eval/suite",
                 "diffsim_guide/sim/rollout", "diffsim_guide/dynamics/mujoco", "diffsim_guide/dynamics/warp",
                 "diffsim_guide/dynamics/mjx", "diffsim_guide/dynamics/learned"):
        tree = ast.parse((ROOT / f"{name}.py").read_text())
        strings = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)}
        literals = [n.lineno for n in ast.walk(tree)
                    if isinstance(n, ast.Constant) and n.value == 16 and id(n) not in strings]
        assert not literals, (name, literals)


@pytest.mark.parametrize("name", names())
def test_every_task_declares_its_demo_options(name):
    import argparse

    task = get_task(name)
    parser = argparse.ArgumentParser()
    task.add_demo_arguments(parser.add_argument_group(name))
    assert task.demo_options(parser.parse_args([])) == {}  # the defaults: the demonstrator's own
    assert isinstance(task.prediction_horizon, int) and task.prediction_horizon >= 1
    rates = task.episode_rates()
    assert rates and all(isinstance(h, str) and isinstance(k, str) for h, k in rates)


def test_demos_takes_the_named_tasks_options(capsys):
    from eval.cli import build_parser, main

    help_can = build_parser("can")._subparsers._group_actions[0].choices["demos"].format_help()
    assert "--mixture" in help_can and "the can task's demonstrator" in help_can
    with pytest.raises(SystemExit):  # the toy demonstrator has no --mixture: argparse refuses it
        main(["demos", "--task", "toy", "--mixture", "a=1", "--num", "1"])
    assert "unrecognized arguments: --mixture" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["mujoco", "mjx", "warp"])
def test_a_simulator_predicts_the_tasks_horizon(name):
    """A simulator backend predicts as far as the task's policy does (``prediction_horizon``), not a literal."""
    import copy

    from diffsim_guide.dynamics import make_dynamics
    from diffsim_guide.types import SimConfig

    task = copy.copy(get_task("toy"))
    task.prediction_horizon = 12
    try:
        dyn = make_dynamics(name, task, sim=SimConfig())
    except RuntimeError as e:  # its packages are not installed here
        pytest.skip(str(e))
    assert dyn.horizon == 12
