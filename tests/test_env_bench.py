"""``parkour-bench-env`` runs and prints every figure the README quotes (a smoke test, untimed)."""

from __future__ import annotations

import re

import pytest

from parkour_gym.bench import main


def test_bench_prints_single_and_vector_tables(capsys):
    main(["--repeats", "1", "--single-steps", "20", "--env-steps", "30", "--n-envs", "1", "1024"])
    out = capsys.readouterr().out
    assert re.search(r"ParkourBot-Bounce-v0 +\d+\.\d+ us/step", out)
    assert re.search(r"CartPole-v1 +\d+\.\d+ us/step", out)
    assert re.search(r"ratio CartPole/ParkourBot \d+\.\d+ \(aim >= 1: (met|not met)\)", out)
    rows = re.findall(r"^ +(\d+) +\S+ +\S+ +(\d+\.\d+)  (.*)$", out, flags=re.M)
    assert [(n, aim.startswith(">= 1.5")) for n, _, aim in rows] == [("1", False), ("1024", True)]


def test_bench_rejects_non_positive_options():
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])
