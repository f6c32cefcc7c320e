"""Evaluation bookkeeping: resume after an interrupted run, summary metrics."""

import json

import pytest

import eval.runner as runner
from eval import store
from eval.config import EvalConfig
from eval.report import markdown_table, summarize, write_report
from eval.tasks.toy import TASK as TOY

CONFIG = EvalConfig(task="toy", policy="p", wm="w", spec="G(hand_y < 0.1)")


class FakeRunner:
    calls = []

    def __init__(self, task, config):
        pass

    def run(self, method, seed):
        FakeRunner.calls.append((method, seed))
        if seed == 13 and method == "base" and FakeRunner.crash:
            raise KeyboardInterrupt  # the run is killed while this episode is in progress
        y = 0.2 if method == "base" else 0.05
        return {"method": method, "seed": seed, "success": True, "violation": y > 0.1, "max_y_m": y, "chunk_ms": 10.0,
                "guidance_ms": 4.0 if method != "base" else 0.0, "skipped_nonfinite": 0,
                "chunks": [{"rho_first": -1.0, "rho_final": 1.0}]}


def test_resume_after_a_killed_run_loses_at_most_the_episode_in_progress(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    seeds = [10, 11, 12, 13, 14]
    FakeRunner.crash = True
    with pytest.raises(KeyboardInterrupt):
        runner.run_evaluation(TOY, CONFIG, ["base", "guided-learned"], seeds, tmp_path)
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 3  # seeds 10-12 finished; 13 was in progress
    with open(tmp_path / "episodes.jsonl", "a") as f:
        f.write('{"method": "base", "se')  # a line torn by the kill
    with pytest.raises(FileExistsError, match="--resume"):
        runner.run_evaluation(TOY, CONFIG, ["base"], seeds, tmp_path)
    FakeRunner.crash = False
    FakeRunner.calls = []
    eps = runner.run_evaluation(TOY, CONFIG, ["base", "guided-learned"], seeds, tmp_path, resume=True)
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
    seeds = [10, 11, 12, 13, 14]
    eps = runner.run_evaluation(TOY, CONFIG, ["base", "guided-learned"], seeds, tmp_path, time_limit=25.0)
    # episodes start at 0, 10 and 20 s; the one that would start at 30 s does not
    assert [(e["method"], e["seed"]) for e in eps] == [("base", 10), ("base", 11), ("base", 12)]
    assert "7 episodes not started" in capsys.readouterr().out
    eps = runner.run_evaluation(TOY, CONFIG, ["base", "guided-learned"], seeds, tmp_path, resume=True)
    assert len(eps) == 10 and FakeRunner.calls[3:] == [("base", 13), ("base", 14)] + [("guided-learned", s) for s in seeds]


def test_summary_and_report(tmp_path):
    eps = [FakeRunner(None, None).run(m, s) for m in ("base", "guided-learned") for s in range(4)]
    eps[0]["success"] = False
    s = summarize(eps, TOY)
    assert s["base"]["success"] == 0.75 and s["base"]["violation"] == 1.0 and s["guided-learned"]["violation"] == 0.0
    assert s["guided-learned"]["max_y_m_mean"] == 0.05 and s["guided-learned"]["guidance_share"] == pytest.approx(0.4)
    assert s["base"]["success_ci"] == pytest.approx([0.3006, 0.9544], abs=1e-4)  # Wilson, 3 of 4
    assert s["base"]["violation_ci"] == pytest.approx([0.5101, 1.0], abs=1e-4)  # the task's rate: 4 of 4
    assert s["guided-learned"]["vs_base"]["success"] == {"paired": 4, "fixed": 1, "broke": 0, "p": 1.0,
                                                         "fixed_seeds": [0], "broke_seeds": []}
    table = markdown_table(s, TOY)
    assert ("| Method | Episodes | Max y (m) | Success (%) | Above the line (%) | Chunk (ms) | Declined chunks | vs base |"
            in table)
    assert "| Base policy | 4 | 0.200 | 75 [30, 95] | 100 [51, 100] | 10 | 0 of 0 | - |" in table
    assert "| Guidance (learned) | 4 | 0.050 | 100 [51, 100] | 0 [0, 49] | 10 | 0 of 0 | success: +1/-0 p=1 |" in table
    write_report(eps, TOY, tmp_path)
    for f in ("summary.json", "table.md", "table.csv", "robustness_per_chunk.png", "table.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    assert json.loads((tmp_path / "summary.json").read_text()) == s
    rows = (tmp_path / "table.csv").read_text().splitlines()
    assert rows[0] == "method,episodes,max_y_m_mean,success,violation,chunk_ms,guidance_share,declined_chunks,declined_progress,budgeted_chunks,conflict_episodes"
    assert rows[1].startswith("base,4,0.2,0.75,1.0")


def test_unknown_method_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown method 'guided'"):
        runner.run_evaluation(TOY, CONFIG, ["guided"], [1], tmp_path)


def test_the_ray_backend_without_ray_says_how_to_install_it(tmp_path, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray raises ImportError
    with pytest.raises(RuntimeError, match=r"pip install -e '\.\[ray\]'"):
        runner.run_evaluation(TOY, CONFIG, ["base"], [1], tmp_path / "out", ray_address="local")
    assert not (tmp_path / "out").exists()  # a failed start leaves nothing: the corrected command runs as it is


def test_the_real_runner_runs_a_toy_episode_deterministically(toy_run):
    config = EvalConfig(task="toy", policy=str(toy_run / "policy.pt"), wm=str(toy_run / "wm.pt"), spec="G(hand_y < 0)")
    r = runner.Runner(TOY, config)
    a, b = r.run("guided-learned", 5), r.run("guided-learned", 5)
    assert a["steps"] == b["steps"] and a["max_y_m"] == b["max_y_m"] and a["chunks"][0]["rho_final"] == b["chunks"][0]["rho_final"]
    assert a["steps"] <= TOY.horizon_steps and len(a["chunks"]) == -(-a["steps"] // 8)
    assert all(c["guided"] for c in a["chunks"]) and a["guidance_ms"] > 0
    base = r.run("base", 5)
    assert base["guidance_ms"] == 0 and not any(c["guided"] for c in base["chunks"])


@pytest.mark.parametrize("method", ["base", "rank-learned", "guided-learned", "guided-mujoco"])
def test_lockstep_gives_every_seed_its_own_episode(toy_run, method):
    """Four episodes in lockstep: each seed's first chunk equals the one it gets alone within
    1e-5, and so does the whole episode on this contact-free task."""
    import numpy as np

    config = EvalConfig(task="toy", policy=str(toy_run / "policy.pt"), wm=str(toy_run / "wm.pt"), spec="G(hand_y < 0)",
                        horizon_steps=24, record=True)
    r = runner.Runner(TOY, config)
    seeds = [3, 4, 5, 6]
    together = r.run_many(method, seeds)
    for seed, b in zip(seeds, together):
        a = r.run(method, seed)
        assert b["seed"] == seed and b["steps"] == a["steps"]
        np.testing.assert_allclose(b["actions"][:8], a["actions"][:8], atol=1e-5, rtol=0)
        np.testing.assert_allclose(b["states"], a["states"], atol=1e-4, rtol=0)
        assert [c["guided"] for c in b["chunks"]] == [c["guided"] for c in a["chunks"]]


def test_lockstep_groups_write_every_episode_once_and_resume(tmp_path, monkeypatch):
    class GroupRunner(FakeRunner):
        groups = []

        def run_many(self, method, seeds):
            GroupRunner.groups.append((method, tuple(seeds)))
            return [self.run(method, s) for s in seeds]

    monkeypatch.setattr(runner, "Runner", GroupRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base", "guided-learned"], [1, 2, 3, 4, 5], tmp_path, lockstep=3)
    assert GroupRunner.groups == [("base", (1, 2, 3)), ("base", (4, 5)), ("guided-learned", (1, 2, 3)),
                                  ("guided-learned", (4, 5))]
    eps = runner.run_evaluation(TOY, CONFIG, ["base", "guided-learned"], [1, 2, 3, 4, 5, 6, 7], tmp_path, resume=True,
                                lockstep=3)
    assert len(eps) == 14 and len({(e["method"], e["seed"]) for e in eps}) == 14
    assert GroupRunner.groups[4:] == [("base", (6, 7)), ("guided-learned", (6, 7))]
    with pytest.raises(ValueError, match="lockstep must be at least 1"):
        runner.run_evaluation(TOY, CONFIG, ["base"], [1], tmp_path / "other", lockstep=0)


@pytest.mark.slow  # Ray's start and two actors: minutes on 2 cores
def test_ray_actors_give_the_same_episodes_as_one_process(tmp_path, toy_run):
    pytest.importorskip("ray")
    config = EvalConfig(task="toy", policy=str(toy_run / "policy.pt"), wm=None, spec="G(hand_y < 0)", horizon_steps=24)
    seeds = [10, 11]
    local = runner.run_evaluation(TOY, config, ["base"], seeds, tmp_path / "local")
    ray_eps = runner.run_evaluation(TOY, config, ["base"], seeds, tmp_path / "ray", workers=2, ray_address="local")
    assert len(local) == len(ray_eps) == 2
    key = lambda e: e["seed"]  # noqa: E731
    for a, b in zip(sorted(local, key=key), sorted(ray_eps, key=key), strict=True):
        assert a["max_y_m"] == b["max_y_m"] and a["steps"] == b["steps"] == 24


def test_a_finished_run_resumed_keeps_its_setup(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, setup={"commit": "first"})
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, resume=True, setup={"commit": "second"})
    assert json.loads((tmp_path / "setup.json").read_text())["commit"] == "first"  # nothing ran again
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path, resume=True, setup={"commit": "third"})
    setup = json.loads((tmp_path / "setup.json").read_text())
    assert setup["commit"] == "first" and [r["commit"] for r in setup["resumes"]] == ["third"]  # this one ran seed 3
    lines = [json.loads(line) for line in (tmp_path / "episodes.jsonl").read_text().splitlines()]
    assert [(e["seed"], e["commit"]) for e in lines] == [(1, "first"), (2, "first"), (3, "third")]


def test_a_resume_elsewhere_is_said_and_recorded(tmp_path, monkeypatch, capsys):
    from eval import provenance

    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    here = provenance.environment()
    there = {**here, "cpu": {**here["cpu"], "model": "another CPU"}, "packages": {**here["packages"], "torch": "0.1"}}
    runner.run_evaluation(TOY, CONFIG, ["base"], [1], tmp_path, setup={"commit": "a", "environment": there})
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, resume=True, setup={"commit": "b", "environment": here})
    err = capsys.readouterr().err
    assert "resuming a run made elsewhere (CPU another CPU there" in err and "torch 0.1 there" in err
    setup = json.loads((tmp_path / "setup.json").read_text())
    assert setup["environment"]["cpu"]["model"] == "another CPU" and setup["resumes"][0]["differences"]


def test_resume_without_a_readable_setup_is_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base"], [1], tmp_path, setup={"commit": "a"})
    (tmp_path / "setup.json").unlink()
    with pytest.raises(ValueError, match="has episodes but no setup.json"):
        runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, resume=True)
    (tmp_path / "setup.json").write_text("{torn")
    with pytest.raises(ValueError, match="setup.json is not readable JSON"):
        runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, resume=True)


def test_resume_with_other_settings_is_refused_naming_them(tmp_path, monkeypatch):
    from dataclasses import replace

    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, setup={"sha256": {"p.pt": "aa"}})
    before = (tmp_path / "episodes.jsonl").read_text()
    for other, field in ((replace(CONFIG, spec="G(hand_y < 0.5)"), "config.spec"),
                         (replace(CONFIG, sampler="ddim"), "config.sampler"),
                         (replace(CONFIG, guidance=replace(CONFIG.guidance, scale=1.0)), "config.guidance.scale")):
        with pytest.raises(ValueError, match=field.replace(".", r"\.")):
            runner.run_evaluation(TOY, other, ["base"], [1, 2, 3], tmp_path, resume=True, setup={"sha256": {"p.pt": "aa"}})
    with pytest.raises(ValueError, match="sha256"):  # the same path, another checkpoint
        runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path, resume=True, setup={"sha256": {"p.pt": "bb"}})
    assert (tmp_path / "episodes.jsonl").read_text() == before  # nothing ran, nothing was written
    # the same settings, more seeds and another commit: it continues
    eps = runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path, resume=True,
                                setup={"sha256": {"p.pt": "aa"}, "commit": "later"})
    assert sorted(e["seed"] for e in eps) == [1, 2, 3]


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_every_file_is_strict_json(tmp_path, monkeypatch):
    """Non-finite numbers (an empty window's maximum, an unmeasured robustness) are written as
    null, never as bare NaN or Infinity, in episodes.jsonl, summary.json and setup.json."""
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    real = FakeRunner.run

    def run(self, method, seed):
        e = real(self, method, seed)
        e["chunks"][0]["rho_first"] = float("nan")
        e["max_y_m"] = float("inf") if seed == 1 else 0.1
        return e

    monkeypatch.setattr(FakeRunner, "run", run)
    eps = runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path)
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert [_strict(line)["max_y_m"] for line in lines] == [None, 0.1]
    assert _strict(lines[0])["chunks"][0]["rho_first"] is None
    write_report(eps, TOY, tmp_path)
    _strict((tmp_path / "summary.json").read_text())
    _strict((tmp_path / "setup.json").read_text())


@pytest.mark.slow  # three real 2-worker runs: about a minute each on 2 cores
@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_a_killed_run_resumes_to_the_uninterrupted_result(toy_run, tmp_path, sig):
    """Interrupt a 2-worker evaluation (Ctrl-C, or kill -9 of its process group) once episodes
    are written, then --resume: every episode is there once, and each equals the one an
    uninterrupted run gives on the same seed."""
    import os
    import signal
    import subprocess
    import sys
    import time

    def argv(out, *extra):
        return [sys.executable, "-m", "eval.cli", "eval", "--task", "toy", "--policy", str(toy_run / "policy.pt"),
                "--wm", str(toy_run / "wm.pt"), "--methods", "base", "guided-learned", "--episodes", "4", "--workers", "2",
                "--out", str(out), *extra]

    whole = tmp_path / "whole"
    assert subprocess.run(argv(whole), capture_output=True).returncode == 0
    cut = tmp_path / "cut"
    p = subprocess.Popen(argv(cut), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    jsonl = cut / "episodes.jsonl"
    t0 = time.time()
    while not (jsonl.exists() and len(jsonl.read_text().splitlines()) >= 2) and time.time() - t0 < 120:
        time.sleep(0.2)
    os.killpg(p.pid, getattr(signal, sig))
    rc = p.wait(timeout=60)
    assert rc != 0
    written = len(jsonl.read_text().splitlines())
    assert 2 <= written < 8  # the run was cut short
    done = subprocess.run(argv(cut, "--resume"), capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    key = lambda e: (e["method"], e["seed"])  # noqa: E731
    a = {key(e): e for e in store.read_episodes(whole / "episodes.jsonl")}
    b = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert sorted(map(key, b)) == sorted(a) and len(b) == 8  # each episode once
    timing = {"chunk_ms", "guidance_ms", "wall_s", "chunks"}
    for e in b:
        assert {k: v for k, v in e.items() if k not in timing} == {k: v for k, v in a[key(e)].items() if k not in timing}


def test_a_packed_run_is_read_as_it_is_and_resumed_unpacked(tmp_path):
    from eval.store import exists, pack, packed, read_episodes

    path = tmp_path / "episodes.jsonl"
    lines = [{"method": "base", "seed": s, "success": True} for s in range(3)] + [{"method": "base", "seed": 9, "error": "x"}]
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    plain = read_episodes(path)
    gz = pack(path)
    assert not path.exists() and gz == packed(path) and exists(path)
    assert read_episodes(path) == plain == read_episodes(gz)  # by the plain name or its own
    again = tmp_path / "again.jsonl"
    again.write_bytes(b"".join(json.dumps(r).encode() + b"\n" for r in lines))
    assert pack(again).read_bytes()[4:8] == b"\0\0\0\0"  # no time stamp: the same bytes every time


def test_a_packed_run_is_refused_without_resume_and_continued_with_it(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, setup={"commit": "a"})
    store.pack(tmp_path / "episodes.jsonl")
    with pytest.raises(FileExistsError, match="--resume"):
        runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path)
    eps = runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path, resume=True, setup={"commit": "b"})
    assert sorted(e["seed"] for e in eps) == [1, 2, 3]  # seeds 1 and 2 kept, only 3 ran
    assert (tmp_path / "episodes.jsonl").exists()  # every line, the new one too
    assert store.packed(tmp_path / "episodes.jsonl").exists()  # the packed log is never removed by a resume
    assert [json.loads(x)["commit"] for x in (tmp_path / "episodes.jsonl").read_text().splitlines()] == ["a", "a", "b"]
    assert len(store.read_episodes(tmp_path / "episodes.jsonl")) == 3  # the plain file is read, not the stale packed one
    store.pack(tmp_path / "episodes.jsonl")
    assert len(store.read_episodes(tmp_path / "episodes.jsonl")) == 3 and not (tmp_path / "episodes.jsonl").exists()


def test_a_resume_with_nothing_to_run_changes_no_file(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, setup={"commit": "a"})
    store.pack(tmp_path / "episodes.jsonl")
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name != ".lock"}
    assert store.pending(tmp_path, ["base"], [1, 2]) == 0
    eps = runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, resume=True, setup={"commit": "b"})
    assert len(eps) == 2
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.name != ".lock"} == before


def test_a_torn_packed_log_is_refused_in_one_line(tmp_path):
    (tmp_path / "episodes.jsonl").write_text('{"method": "base", "seed": 1}\n')
    gz = store.pack(tmp_path / "episodes.jsonl")
    gz.write_bytes(gz.read_bytes()[:-9])
    with pytest.raises(ValueError, match="is not a whole gzip log"):
        store.read_episodes(tmp_path / "episodes.jsonl")


def test_a_run_from_before_a_field_existed_resumes_at_its_default_only():
    from dataclasses import asdict, replace

    old = {"config": asdict(CONFIG)}
    del old["config"]["guidance"]["antecedents"]  # recorded before the option existed
    runner.check_resume(old, {"config": asdict(CONFIG)}, "setup.json")  # its default: what the run did
    with pytest.raises(ValueError, match=r"config\.guidance\.antecedents"):
        runner.check_resume(old, {"config": asdict(replace(CONFIG, guidance=replace(CONFIG.guidance, antecedents="held")))},
                            "setup.json")


def test_report_rebuilds_a_runs_tables_and_plots_from_its_episodes(tmp_path, monkeypatch, capsys):
    from dataclasses import replace

    from eval.cli import main

    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    run = tmp_path / "run"
    config = replace(CONFIG, spec="G(hand_y < 0.1)")
    eps = runner.run_evaluation(TOY, config, ["base", "guided-learned"], [1, 2], run)
    write_report(eps, TOY, run, spec=config.spec)
    store.pack(run / "episodes.jsonl")
    for f in ("table.png", "robustness_per_chunk.png"):
        (run / f).unlink()
    kept = {p.name: p.read_bytes() for p in run.iterdir()}
    assert main(["report", str(run), "--out", str(tmp_path / "again")]) == 0
    again = tmp_path / "again"
    assert (again / "table.md").read_text() == (run / "table.md").read_text()
    assert (again / "table.png").stat().st_size > 0 and (again / "robustness_per_chunk.png").stat().st_size > 0
    assert {p.name: p.read_bytes() for p in run.iterdir()} == kept  # the run itself is not touched
    capsys.readouterr()
    assert main(["report", str(tmp_path / "again"), "--out", str(tmp_path / "x")]) == 2
    assert "holds no episodes.jsonl" in capsys.readouterr().err


def test_the_progress_counts_the_steps_of_every_episode(tmp_path):
    """In a lockstep group episodes report only when the group ends: the bar shows the steps every
    episode has taken (``_count_step``) and the time left from their rate."""
    import multiprocessing as mp
    import time

    from tqdm import tqdm

    steps = mp.get_context("spawn").Value("q", 0)
    bar = tqdm(total=4, disable=True)
    runner._steps = steps
    try:
        with runner._StepProgress(bar, steps, episodes=4, lengths=[100], horizon=500) as progress:
            for _ in range(50):
                runner._count_step()
            time.sleep(1.3)
            assert "50 steps" in bar.postfix and "left" in bar.postfix
            progress.finished({"method": "base", "seed": 1, "steps": 120})
        assert steps.value == 50 and progress.lengths == [100, 120]
    finally:
        runner._steps = None


def test_the_time_left_follows_the_steps_of_the_last_minute():
    """A run's fast first method (base) does not set the pace of the slow one after it: the rate
    is over the last minute of samples, over all of them before a minute has passed."""
    import collections

    samples = collections.deque([(0.0, 0), (30.0, 3000)])
    assert runner.step_rate(samples) == 100.0  # 30 s in: every sample
    samples.extend([(90.0, 3600), (120.0, 3900)])  # the slow method: 10 steps a second
    assert runner.step_rate(samples) == 10.0
    assert samples[0] == (30.0, 3000)  # the samples older than the window's start dropped


def test_the_time_left_is_a_range_from_the_mean_length_to_the_horizon():
    """Short episodes finish first in a lockstep group, so the finished ones' mean length is a low
    estimate: the bar gives the range up to the task's horizon, and never less than nothing."""
    assert runner.steps_left(10, 2000, 250.0, 500) == (500.0, 3000.0)
    assert runner.steps_left(2, 900, 250.0, 500) == (0.0, 100.0)  # both past the mean: only the horizon bounds them
    assert runner.steps_left(0, 0, 250.0, 500) == (0.0, 0.0)
    assert runner._duration(40, 150) == "40 s-2 min" and runner._duration(300, 720) == "5-12 min"
