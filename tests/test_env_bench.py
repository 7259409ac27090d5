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


def test_bench_rejects_non_positive_options():
    with pytest.raises(SystemExit):
        main(["--repeats", "0"])
