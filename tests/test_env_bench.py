"""``parkour-bench-env`` runs and prints every figure the README quotes (a smoke test, untimed)."""

from __future__ import annotations

import re

import pytest

from parkour_gym.bench.env import VECTOR_IDS, main


def test_bench_prints_single_and_vector_tables(capsys):
    main(["--repeats", "1", "--single-steps", "20", "--env-steps", "30", "--n-envs", "1", "1024"])
    out = capsys.readouterr().out
    assert re.search(r"ParkourBot-Bounce-v0 +\d+\.\d+ us/step", out)
    assert re.search(r"CartPole-v1 +\d+\.\d+ us/step", out)
    assert re.search(r"time ratio ParkourBot/CartPole \d+\.\d+ \(aim <= 0.7: (MET|NOT MET)\)", out)
    rows = re.findall(r"^  (\S+) +(\d+) +\S+ +\S+ +(\d+\.\d+)  (.*)$", out, flags=re.M)
    expected = [(env_id, n, n == "1024") for env_id in VECTOR_IDS for n in ("1", "1024")]
    assert [(env_id, n, aim.startswith(">= 1.5")) for env_id, n, _, aim in rows] == expected
    assert all(re.fullmatch(r">= 1.5: (MET|NOT MET)", aim) for *_, n, _, aim in rows if n == "1024")
    # issue 36: -v2 beside -v1 and CartPole, single step and the vector env at N = 1024
    assert re.search(r"ParkourBot-Climb-v2 +ParkourBot-Climb-v1 +CartPole-v1 +-v2/-v1 time", out)
    number = r"\d+(?:\.\d+)?(?:e[+-]\d+)?"
    for label in ("single step, us", "vector N=1024, steps/s"):
        assert re.search(rf"^  {label} +{number} +{number} +{number} +{number}x  <= 2: (MET|NOT MET)$",
                         out, flags=re.M), label


def test_bench_rejects_non_positive_options():
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])


def test_bench_v2_prints_only_its_section(capsys):
    main(["--v2", "--repeats", "1", "--single-steps", "12", "--env-steps", "30"])
    out = capsys.readouterr().out
    assert "single step, us" in out and "vector N=1024, steps/s" in out
    assert "CartPole steps/s" not in out  # the issue-11 tables are left out
