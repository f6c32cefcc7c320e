"""The run configuration's version: what a stored run lacks is read as what it did, never as today's default."""

import json
from dataclasses import asdict, replace

import pytest

import eval.runner as runner
from diffsim_guide import jsonio
from eval.config import ADDED_FIELDS, CONFIG_VERSION, EvalConfig, _current_fields, flat_fields, stored_config

# Every field of the configuration at CONFIG_VERSION. A field added to EvalConfig, GuidanceConfig or
# SimConfig fails this test until it is entered here, CONFIG_VERSION is bumped and ADDED_FIELDS says
# what a run made before it did.
FIELDS_AT_VERSION = {4: {"config.guidance.progress_budget", "config.guidance.rank_keeps_task",
                         "config.guidance.progress_stall", "config.conflict_after"},
                     3: {"config.guidance.judge_samples", "config.guidance.judge_during"}, 2: {
    "config.task", "config.policy", "config.wm", "config.spec", "config.guidance.scale", "config.guidance.last_k",
    "config.guidance.target", "config.guidance.final_steps", "config.guidance.final_lr",
    "config.guidance.final_keep_best", "config.guidance.semantics", "config.guidance.temperature",
    "config.guidance.normalize", "config.guidance.unit_step", "config.guidance.clip", "config.guidance.horizon",
    "config.guidance.truncate", "config.guidance.rank_samples", "config.guidance.frozen_dims",
    "config.guidance.margin", "config.guidance.decline", "config.guidance.progress_tol",
    "config.guidance.progress_keep", "config.guidance.anchor", "config.guidance.future", "config.guidance.antecedents",
    "config.sim.estimator", "config.sim.step", "config.sim.samples", "config.sim.threads", "config.sim.device",
    "config.sim.prune_parked", "config.sampler", "config.guide_during", "config.horizon_steps", "config.record",
    "config.action_noise", "config.score"}}

CONFIG = EvalConfig(task="toy", policy="p", wm="w", spec="G(hand_y < 0.1)")


def test_every_field_belongs_to_the_current_version():
    fields = set().union(*(f for v, f in FIELDS_AT_VERSION.items() if v <= CONFIG_VERSION))
    assert set(_current_fields()) == fields, (
        "the configuration's fields changed: bump CONFIG_VERSION, list the fields here and enter each new one in "
        "eval.config.ADDED_FIELDS with the value that does what a run made before it did")
    for key, (version, _) in ADDED_FIELDS.items():
        assert key in fields and 1 <= version <= CONFIG_VERSION, key
        assert version == 2 or key in FIELDS_AT_VERSION[version], f"{key} is listed for version {version}"


def _stored(config=CONFIG, drop=(), **extra) -> dict:
    d = jsonio.finite({"config": asdict(config), **extra})
    for key in drop:
        *parents, last = key.split(".")
        node = d
        for p in parents:
            node = node[p]
        del node[last]
    return d


def test_a_run_made_before_the_progress_rule_resumes_only_without_it():
    old = _stored(drop=["config.guidance.progress_tol", "config.guidance.progress_keep"])
    with pytest.raises(ValueError, match=r"config\.guidance\.progress_tol: None there, 0\.02 now"):
        runner.check_resume(old, {"config": asdict(CONFIG)}, "setup.json")
    without = replace(CONFIG, guidance=replace(CONFIG.guidance, progress_tol=None))  # --no-progress
    runner.check_resume(old, {"config": asdict(without)}, "setup.json")  # progress_keep acts only with the rule


def test_a_run_of_the_first_progress_rule_kept_all_the_progress():
    old = _stored(drop=["config.guidance.progress_keep"])
    with pytest.raises(ValueError, match=r"progress_keep: 1\.0 there, 0\.5 now"):
        runner.check_resume(old, {"config": asdict(CONFIG)}, "setup.json")
    keep_all = replace(CONFIG, guidance=replace(CONFIG.guidance, progress_keep=1.0))
    runner.check_resume(old, {"config": asdict(keep_all)}, "setup.json")


V4 = sorted(FIELDS_AT_VERSION[4])  # what a version-3 run lacks


def _legacy(config: EvalConfig) -> EvalConfig:
    """``config`` with version 4's fields at the values a version-3 run had (ADDED_FIELDS)."""
    g = replace(config.guidance, progress_stall=None, progress_budget=None, rank_keeps_task=False)
    return replace(config, guidance=g, conflict_after=None)


def test_a_run_that_read_another_progress_measure_is_not_resumed():
    now = {"config": asdict(_legacy(CONFIG)), "progress": "-(metres left)"}
    old = _stored(drop=V4, config_version=3)
    with pytest.raises(ValueError, match="progress: \"the task's progress before configuration version 4\" there"):
        runner.check_resume(old, now, "setup.json")
    runner.check_resume({**old, "progress": "-(metres left)"}, now, "setup.json")  # the same measure: resumed
    with pytest.raises(ValueError, match=r"progress_stall: None there, 0\.005 now"):  # today's stall test: refused
        runner.check_resume({**old, "progress": "-(metres left)"}, {**now, "config": asdict(CONFIG)}, "setup.json")
    without = _legacy(replace(CONFIG, guidance=replace(CONFIG.guidance, progress_tol=None)))  # no rule: never read
    runner.check_resume(_stored(without, drop=V4, config_version=3), {**now, "config": asdict(without)}, "setup.json")
    with pytest.raises(ValueError, match="progress: '-goal_dist' there"):
        runner.check_resume({**_stored(), "progress": "-goal_dist"}, {**now, "config": asdict(CONFIG)}, "setup.json")


def test_a_missing_configuration_or_an_unknown_gap_is_refused():
    with pytest.raises(ValueError, match="records no configuration"):
        runner.check_resume({"methods": ["base"], "seeds": [1]}, {"config": asdict(CONFIG)}, "setup.json")
    with pytest.raises(ValueError, match=r"lacks config\.guidance\.scale, whose value for it is unknown"):
        runner.check_resume(_stored(drop=["config.guidance.scale"]), {"config": asdict(CONFIG)}, "setup.json")
    with pytest.raises(ValueError, match="lacks config.guidance.future, which its version"):
        stored_config(flat_fields(_stored(drop=["config.guidance.future"], config_version=2)), "setup.json")
    # a version-2 run lacks the judge's fields legitimately: read as the one-chunk judge it had
    old = stored_config(flat_fields(_stored(drop=["config.guidance.judge_samples", "config.guidance.judge_during"],
                                            config_version=2)), "setup.json")
    assert old["config.guidance.judge_samples"] == 1 and old["config.guidance.judge_during"] == "always"
    with pytest.raises(ValueError, match="newer diffsim-guide"):
        stored_config(flat_fields(_stored(config_version=CONFIG_VERSION + 1)), "setup.json")


def test_a_changed_lockstep_group_is_refused(tmp_path, monkeypatch):
    from eval.tasks.toy import TASK as TOY
    from tests.eval.test_runner import FakeRunner

    monkeypatch.setattr(runner, "Runner", FakeRunner)
    FakeRunner.crash = False
    runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2], tmp_path, lockstep=1)
    assert json.loads((tmp_path / "setup.json").read_text())["config_version"] == CONFIG_VERSION
    with pytest.raises(ValueError, match="lockstep: 1 there, 2 now"):
        runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path, resume=True, lockstep=2)
    eps = runner.run_evaluation(TOY, CONFIG, ["base"], [1, 2, 3], tmp_path, resume=True)
    assert sorted(e["seed"] for e in eps) == [1, 2, 3]
