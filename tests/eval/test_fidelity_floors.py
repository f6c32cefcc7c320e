"""The fidelity check's verdict on states over the tolerance: within robosuite's own floors or not."""

from eval.fidelity import beyond_floors, reproducible

KEYS = ("pos_m", "rot_rad")


def _row(dev, floor, ulp=None, seed=0):
    r = {"seed": seed, "t": 0, **{k: dev for k in KEYS}, **{f"floor_{k}": floor for k in KEYS}}
    if ulp is not None:
        r.update({f"floor_ulp_{k}": ulp for k in KEYS})
    return r


def test_states_under_the_tolerance_or_near_a_floor_are_not_listed():
    rows = [_row(5e-5, 0.0), _row(3e-4, 1e-4), _row(3e-4, 1e-9, ulp=1e-4)]
    assert beyond_floors(rows, KEYS) == []


def test_a_deviation_far_over_both_floors_is_listed_with_the_larger_floor():
    out = beyond_floors([_row(2e-3, 1e-9, ulp=1e-6, seed=7)], KEYS)
    assert [(r["seed"], r["floor"]) for r in out] == [(7, 1e-6)]
    assert beyond_floors([_row(2e-3, 1e-9)], KEYS)[0]["floor"] == 1e-9  # cases recorded without the ulp floor


def test_reproducible_counts_only_states_whose_floors_are_under_the_tolerance():
    rows = [_row(5e-5, 1e-9, ulp=1e-9), _row(2e-4, 1e-9, ulp=1e-9), _row(3e-4, 2e-4, ulp=1e-9), _row(1e-5, 1e-9, ulp=2e-4)]
    assert reproducible(rows, KEYS) == {"states": 2, "within": 1, "tolerance": 1e-4}
