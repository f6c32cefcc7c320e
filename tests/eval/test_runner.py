"""Evaluation bookkeeping: resume after an interrupted run, summary metrics."""

import json

import pytest

import eval.runner as runner
from eval.report import markdown_table, summarize, write_report


class FakeRunner:
    calls = []

    def __init__(self, setup):
        pass

    def run(self, method, seed):
        FakeRunner.calls.append((method, seed))
        if seed == 13 and method == "base" and FakeRunner.crash:
            raise KeyboardInterrupt  # the run is killed while this episode is in progress
        tilt = 8.0 if method == "base" else 2.0
        return {"method": method, "seed": seed, "success": True, "violation": tilt > 5, "violation_episode": tilt > 5,
                "max_tilt_deg": tilt, "tilt_deg_mean": tilt / 2, "chunk_ms": 10.0, "guidance_ms": 4.0 if method != "base" else 0.0,
                "skipped_nonfinite": 0, "window": [0, 3], "tilt_deg": [0, tilt, 0], "chunks": [{"rho_first": -1.0, "rho_final": 1.0}]}


def test_resume_after_a_killed_run_loses_at_most_the_episode_in_progress(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    setup = runner.EvalSetup(policy_path="p", wm_path="w", spec="G(can_tilt_deg < 5)")
    seeds = [10, 11, 12, 13, 14]
    FakeRunner.crash = True
    with pytest.raises(KeyboardInterrupt):
        runner.run_evaluation(setup, ["base", "guided-learned"], seeds, tmp_path)
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3  # seeds 10-12 finished; 13 was in progress
    with open(tmp_path / "episodes.jsonl", "a") as f:
        f.write('{"method": "base", "se')  # a line torn by the kill
    with pytest.raises(FileExistsError, match="--resume"):
        runner.run_evaluation(setup, ["base"], seeds, tmp_path)
    FakeRunner.crash = False
    FakeRunner.calls = []
    eps = runner.run_evaluation(setup, ["base", "guided-learned"], seeds, tmp_path, resume=True)
    assert ("base", 10) not in FakeRunner.calls and ("base", 13) in FakeRunner.calls
    assert len(eps) == 10 and len({(e["method"], e["seed"]) for e in eps}) == 10


def test_time_limit_starts_no_episode_after_it_and_resume_continues(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    clock = [0.0]
    monkeypatch.setattr(runner, "_clock", lambda: clock[0])
    FakeRunner.crash = False
    FakeRunner.calls = []
    real_run = FakeRunner.run

    def run(self, method, seed):  # every episode takes 10 s of the clock
        clock[0] += 10.0
        return real_run(self, method, seed)

    monkeypatch.setattr(FakeRunner, "run", run)
    setup = runner.EvalSetup(policy_path="p", wm_path="w", spec="G(can_tilt_deg < 5)")
    seeds = [10, 11, 12, 13, 14]
    eps = runner.run_evaluation(setup, ["base", "guided-learned"], seeds, tmp_path, time_limit=25.0)
    # episodes start at 0, 10 and 20 s; the one that would start at 30 s does not
    assert [(e["method"], e["seed"]) for e in eps] == [("base", 10), ("base", 11), ("base", 12)]
    assert "7 episodes not started" in capsys.readouterr().out
    eps = runner.run_evaluation(setup, ["base", "guided-learned"], seeds, tmp_path, resume=True)
    assert len(eps) == 10 and FakeRunner.calls[3:] == [("base", 13), ("base", 14)] + [("guided-learned", s) for s in seeds]


def test_summary_and_report(tmp_path):
    eps = [FakeRunner(None).run(m, s) for m in ("base", "guided-learned") for s in range(4)]
    eps[0]["success"] = False
    s = summarize(eps)
    assert s["base"]["success"] == 0.75 and s["base"]["violation"] == 1.0 and s["guided-learned"]["violation"] == 0.0
    assert s["guided-learned"]["max_tilt_deg_mean"] == 2.0 and s["guided-learned"]["guidance_share"] == pytest.approx(0.4)
    table = markdown_table(s)
    assert "| Guidance (learned) | 4 | 2.00 | 100 | 0 |" in table
    write_report(eps, tmp_path)
    for f in ("summary.json", "table.md", "table.csv", "tilt_over_time.png", "robustness_per_chunk.png", "table.png"):
        assert (tmp_path / f).exists(), f
    assert set(json.loads((tmp_path / "summary.json").read_text())["base"]) >= {
        "episodes", "success", "violation", "violation_episode", "max_tilt_deg_mean", "tilt_deg_mean", "chunk_ms"}


def test_unknown_method_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown method 'guided'"):
        runner.run_evaluation(runner.EvalSetup("p", "w", "G(x>0)"), ["guided"], [1], tmp_path)


def test_the_ray_backend_without_ray_says_how_to_install_it(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(RuntimeError, match=r"pip install -e '\.\[ray\]'"):
        runner.run_evaluation(runner.EvalSetup("p", "w", "G(can_tilt_deg < 5)"), ["base"], [1], tmp_path, ray_address="local")


@pytest.mark.slow  # Ray's start and two actors importing robosuite: minutes on 2 cores
def test_ray_actors_give_the_same_episodes_as_one_process(tmp_path):
    pytest.importorskip("ray")
    from pathlib import Path

    policy = Path(__file__).resolve().parents[2] / "checkpoints" / "policy.pt"
    setup = runner.EvalSetup(policy_path=str(policy), wm_path=None, spec="G(can_tilt_deg < 5)", horizon_steps=24)
    seeds = [10_000_000_000, 10_000_000_001]
    local = runner.run_evaluation(setup, ["base"], seeds, tmp_path / "local")
    ray_eps = runner.run_evaluation(setup, ["base"], seeds, tmp_path / "ray", workers=2, ray_address="local")
    key = lambda e: e["seed"]  # noqa: E731
    for a, b in zip(sorted(local, key=key), sorted(ray_eps, key=key)):
        assert a["tilt_deg"] == b["tilt_deg"] and a["steps"] == b["steps"] == 24
