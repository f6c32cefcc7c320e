"""The episode log's compact numbers (``eval.store.compact``): float32-exact, idempotent, the
timings rounded, the non-finite as null; a run writes its log in that form."""

import json
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

import eval.runner as runner
from eval import store
from eval.config import EvalConfig
from eval.tasks.toy import TASK as TOY

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)


@given(floats)
def test_a_compact_number_is_the_same_float32_and_compact_of_compact_is_itself(x):
    c = store.compact(x)
    if not math.isfinite(x) or abs(x) >= 3e38:
        assert c is None if not math.isfinite(x) else c == x
        return
    assert np.float32(c) == np.float32(x)
    assert store.compact(c) == c
    assert len(repr(c)) <= max(len(repr(x)), 16)


@given(st.floats(-1e6, 1e6))
def test_timings_are_kept_to_a_tenth_of_a_millisecond(x):
    out = store.compact({"chunk_ms": x, "wall_s": x, "rho": [x]})
    assert out["chunk_ms"] == round(x, 1) and out["wall_s"] == round(x, 3)
    assert np.float32(out["rho"][0]) == np.float32(x)


def test_compact_keeps_what_is_not_a_float():
    record = {"seed": 10000000000, "success": True, "method": "base", "error": None, "t": [0, 8]}
    assert store.compact(record) == record


class _Runner:
    def __init__(self, task, config):
        pass

    def run(self, method, seed):
        return {"method": method, "seed": seed, "success": True, "steps": 3, "max_y_m": 0.1 + seed / 3,
                "chunk_ms": 10.123456, "tilt_deg": [0.1, float("nan")], "chunks": [{"rho_first": -1 / 3}]}


def test_a_run_writes_its_log_compact_and_returns_what_it_wrote(tmp_path, monkeypatch):
    monkeypatch.setattr(runner, "Runner", _Runner)
    config = EvalConfig(task="toy", policy="p", wm="w", spec="G(hand_y < 0.1)")
    episodes = runner.run_evaluation(TOY, config, ["base"], [0, 1], tmp_path)
    lines = (tmp_path / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line) for line in lines] == episodes
    assert all(store.compact(e) == e for e in episodes)
    assert episodes[1]["max_y_m"] == float(str(np.float32(0.1 + 1 / 3))) and episodes[0]["chunk_ms"] == 10.1
    assert episodes[0]["tilt_deg"] == [0.1, None]

