"""The twin benchmarks (``parkour-bench-plan --twins``, ``parkour-bench-env --twins``) run and
time every pair through the public calls; the ratios themselves are not asserted (timings)."""

import math

import pytest

from planners.bench.twins import PAIRS, twin_rows, twins_table


@pytest.mark.slow
def test_twin_rows_time_every_pair():
    rows = twin_rows(n_impacts=3, rounds=1, budget_s=0.001)
    assert [row["label"] for row in rows] == [pair[0] for pair in PAIRS]
    for row in rows:
        assert all(math.isfinite(row[key]) and row[key] > 0
                   for key in ("gradient_ratio", "rollout_ratio"))
    assert twins_table(rows).count("\n") == len(rows) + 1


@pytest.mark.slow
def test_twin_vector_envs_step():
    from parkour_gym.bench.env import TWIN_PAIRS, bench_twins

    rows = bench_twins(8, 8 * 21, 1)
    assert len(rows) == len(TWIN_PAIRS) and all(r[2] > 0 and r[3] > 0 for r in rows)
