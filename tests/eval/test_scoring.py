"""A run scored by its formula: the readings against hand-computed traces; the statistics
against known values."""

import math

import numpy as np
import pytest

import stl
from eval.scoring import mcnemar, rate, score_episode, task_span, wilson


def _trace():
    x = np.zeros(30)
    x[20] = 7.0  # inside the span
    x[27] = 9.0  # after the first success (action 24, state 25): not the task
    return {"x": x}


def test_receding_and_episode_readings_by_hand():
    s = score_episode(stl.parse("G(x < 5)"), _trace(), success_at=24, every=8, horizon=16)
    assert s["span"] == 26 == task_span(30, 24)
    # chunk starts 0, 8, 16, 24 see states 1-16, 9-24, 17-25 (cut at the span), 25: robustness 5, -2, -2, 5
    assert s["receding"] == {"satisfied": False, "chunks": 4, "chunks_satisfied": 2, "robustness": -2.0,
                             "first_violation": {"step": 8, "clause": "(G (x < 5.0))"}}
    assert s["episode"] == {"satisfied": False, "robustness": -2.0, "violation": {"clause": "(G (x < 5.0))"}}
    never = score_episode(stl.parse("G(x < 5)"), _trace(), success_at=None, every=8, horizon=16)
    assert never["span"] == 30 and never["receding"]["robustness"] == -4.0 and never["episode"]["robustness"] == -4.0


def test_the_first_violation_names_the_clause_that_breaks():
    """G(x < 5 & y > 0) & F[0,3](y > 10): the first violated chunk start and the clause lowest there
    (stl.clauses splits the conjunction, and the always over it)."""
    x = _trace()
    sig = {"x": x["x"], "y": np.where(np.arange(30) >= 20, -1.0, 20.0)}
    s = score_episode(stl.parse("G(x < 5 & y > 0) & F[0,3](y > 10)"), sig, success_at=None, every=8, horizon=16)
    assert s["receding"]["first_violation"] == {"step": 8, "clause": "(G (x < 5.0))"}
    late = score_episode(stl.parse("G(y > -5) & F[0,3](y > 10)"), sig, success_at=None, every=8, horizon=16)
    assert late["receding"]["first_violation"] == {"step": 24, "clause": "(F[0,3] (y > 10.0))"}  # 24 sees 25-28
    assert "first_violation" not in score_episode(stl.parse("G(x < 100)"), sig, None, 8, 16)["receding"]


def test_the_episode_reading_names_its_own_broken_clause():
    """A deadline read over the whole episode: broken only where the whole span misses it, and then
    by the deadline's clause, not by whatever the 16-step windows miss."""
    y = np.where(np.arange(30) >= 20, 20.0, 0.0)
    met = score_episode(stl.parse("F[0,25](y > 10) & G(y > -1)"), {"y": y}, success_at=None, every=8, horizon=16)
    assert met["episode"]["satisfied"] and "violation" not in met["episode"]
    assert "first_violation" in met["receding"]  # the early windows cannot see step 20
    missed = score_episode(stl.parse("F[0,10](y > 10) & G(y > -1)"), {"y": y}, success_at=None, every=8, horizon=16)
    assert missed["episode"]["violation"] == {"clause": "(F[0,10] (y > 10.0))"}


def test_a_wish_that_holds_and_a_deadline():
    x = _trace()
    ok = score_episode(stl.parse("G(x < 8)"), x, success_at=24, every=8, horizon=16)
    assert ok["receding"]["satisfied"] and ok["receding"]["chunks_satisfied"] == 4 and ok["episode"]["robustness"] == 1.0
    # F[0,40] over the 26-state span (weak bounds: the window is cut at its end) sees x[20] = 7
    d = score_episode(stl.parse("F[0,40](x > 6)"), x, success_at=24, every=8, horizon=16)
    assert d["episode"] == {"satisfied": True, "robustness": 1.0}
    # ... but not within its first 10 steps
    assert not score_episode(stl.parse("F[0,10](x > 6)"), x, success_at=24, every=8, horizon=16)["episode"]["satisfied"]


def test_robustness_is_counted_in_the_signals_scales():
    s = score_episode(stl.parse("G(x < 5)"), _trace(), success_at=24, every=8, horizon=16, scales={"x": 2.0})
    assert s["receding"]["robustness"] == -1.0 and s["episode"]["robustness"] == -1.0


def test_wilson_against_known_values():
    assert wilson(8, 10) == pytest.approx([0.4902, 0.9433], abs=1e-4)
    assert wilson(0, 10) == pytest.approx([0.0, 0.2775], abs=1e-4)
    assert wilson(50, 50) == pytest.approx([0.9287, 1.0], abs=1e-4)
    assert all(math.isnan(v) for v in wilson(0, 0))
    r = rate([True, True, False, True])
    assert r["rate"] == 0.75 and r["count"] == 3 and r["n"] == 4 and r["ci"] == wilson(3, 4)


def test_mcnemar_exact_against_known_values():
    # 10 seeds fixed, 2 broken, 8 unchanged: p = 2 * P(X <= 2), X ~ Bin(12, 1/2) = 158/4096
    base = {i: i >= 10 for i in range(20)}
    other = {i: (i < 10) or (i >= 12) for i in range(20)}
    m = mcnemar(base, other)
    assert (m["paired"], m["fixed"], m["broke"]) == (20, 10, 2)
    assert m["p"] == pytest.approx(158 / 4096)
    assert m["fixed_seeds"] == list(range(10)) and m["broke_seeds"] == [10, 11]
    assert mcnemar({1: True}, {1: True})["p"] == 1.0
    assert mcnemar({1: True, 2: False}, {2: True, 3: True})["paired"] == 1  # only the seeds both hold


def test_vacuity_of_implications_and_untils():
    from eval.scoring import conditions

    phi = stl.parse("G(can_height > 0.06 -> can_tilt_deg < 5) & ((can_z < 1.05) U (can_bin_dist < 0))")
    assert [type(c).__name__ for c in conditions(phi)] == ["Implies", "Until"]
    assert "vacuity" not in score_episode(stl.parse("G(can_tilt_deg < 5)"), {"can_tilt_deg": np.ones(20)}, None, 8, 16)
    never = {"can_height": np.full(30, 0.02), "can_tilt_deg": np.full(30, 10.0)}
    imp = stl.parse("G(can_height > 0.06 -> can_tilt_deg < 5)")
    s = score_episode(imp, never, None, 8, 16)
    assert s["receding"]["satisfied"] and s["vacuity"]["vacuous"]  # true only because the can was never lifted
    lifted = {**never, "can_height": np.r_[np.full(10, 0.02), np.full(20, 0.1)]}
    s = score_episode(imp, lifted, None, 8, 16)
    assert not s["vacuity"]["vacuous"] and not s["receding"]["satisfied"]
    lifted_late = {**never, "can_height": np.r_[np.full(25, 0.02), np.full(5, 0.1)]}
    s = score_episode(imp, lifted_late, 20, 8, 16)  # lifted after the task's span: still vacuous
    assert s["vacuity"]["vacuous"]
    until = stl.parse("(can_z < 1.05) U (can_bin_dist < 0)")
    at_once = score_episode(until, {"can_z": np.ones(20), "can_bin_dist": -np.ones(20)}, None, 8, 16)
    later = score_episode(until, {"can_z": np.ones(20), "can_bin_dist": np.r_[np.ones(5), -np.ones(15)]}, None, 8, 16)
    assert at_once["vacuity"]["vacuous"] and not later["vacuity"]["vacuous"]


def _episode(method, seed, score):
    return {"method": method, "seed": seed, "success": True, "steps": 10, "chunk_ms": 1.0, "guidance_ms": 0.0,
            "skipped_nonfinite": 0, "chunks": [], "max_y_m": 0.0, "violation": False, "scores": {SPEC: score}}


SPEC = "G(a > 0 -> b > 0)"


def _score(satisfied, vacuous):
    return {"receding": {"satisfied": satisfied, "chunks": 1, "chunks_satisfied": int(satisfied), "robustness": 1.0},
            "episode": {"satisfied": satisfied, "robustness": 1.0},
            "vacuity": {"conditions": [], "vacuous": vacuous}}


def test_a_row_whose_vacuity_rose_is_flagged_in_both_tables():
    from eval.report import markdown_table, summarize
    from eval.suite import SuiteSpec, suite_table, summarize_suite
    from eval.tasks.toy import TASK

    base = [_episode("base", s, _score(s < 4, False)) for s in range(10)]  # satisfied on 4 seeds, never vacuously
    guided = [_episode("guided-learned", s, _score(True, s >= 2)) for s in range(10)]  # 8 seeds satisfied vacuously
    summary = summarize(base + guided, TASK, spec=SPEC)
    assert summary["guided-learned"]["formula"]["vacuous"]["count"] == 8
    assert summary["guided-learned"]["vs_base"]["vacuity"]["broke"] == 8
    table = markdown_table(summary, TASK)
    row = next(line for line in table.splitlines() if line.startswith("| Guidance"))
    assert "Formula, vacuous (%)" in table and "VACUITY ROSE" in row and "| 80 [49, 94] |" in row
    honest = [_episode("guided-learned", s, _score(True, False)) for s in range(10)]
    table = markdown_table(summarize(base + honest, TASK, spec=SPEC), TASK)
    assert "VACUITY ROSE" not in next(line for line in table.splitlines() if line.startswith("| Guidance"))
    suite = [SuiteSpec(name="imp", formula=SPEC)]
    rows = summarize_suite(suite, {"base": base, "imp": guided}, TASK, range(10), 16)
    assert "vacuity rose" in rows["rows"][0]["flags"]["guided-learned"]
    assert "| 80 [49, 94] |" in suite_table(rows)


def test_the_span_can_run_past_success():
    """A task's span_after_success extends the scored span: a violation after success counts then."""
    x = {"x": np.r_[np.zeros(20), 9 * np.ones(10)]}  # fine until step 20, violated after
    early = score_episode(stl.parse("G(x < 5)"), x, success_at=10, every=8, horizon=16)
    late = score_episode(stl.parse("G(x < 5)"), x, success_at=10, every=8, horizon=16, after_success=15)
    assert early["span"] == 12 and early["receding"]["satisfied"] and early["episode"]["satisfied"]
    assert late["span"] == 27 and not late["receding"]["satisfied"] and not late["episode"]["satisfied"]
    assert task_span(30, 10, 100) == 30 == task_span(30, None, 0)
