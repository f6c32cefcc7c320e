"""The suite's conflict evidence: in the formula's own reading, the clause the violated episodes
break first, counted over those episodes only."""

from eval.suite import _evidence


def test_receding_evidence_names_the_clause_and_its_median_step():
    scores = [{"first_violation": {"step": s, "clause": c}} for s, c in [(8, "a"), (24, "a"), (16, "b"), (40, "a")]]
    scores.append({})  # a satisfied episode
    assert _evidence(scores) == {"clause": "a", "episodes": 3, "violated": 4, "median_step": 24}


def test_episode_reading_evidence_counts_only_the_episodes_that_miss_it():
    scores = [{"satisfied": True, "robustness": 1.0}] * 18 + [{"satisfied": False, "violation": {"clause": "d"}}] * 2
    assert _evidence(scores) == {"clause": "d", "episodes": 2, "violated": 2, "median_step": None}
    assert _evidence([{"satisfied": True}] * 3) is None
