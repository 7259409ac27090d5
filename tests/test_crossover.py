"""The crossover curve's pieces (agents/evaluation/crossover.py): levels, bands, verdicts, and one small
run."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agents.evaluation import crossover


def test_levels_are_parsed_and_refused_in_one_line():
    assert crossover.parse_levels("0.02,0,0.01") == [0.0, 0.01, 0.02]
    for bad, match in (("0,x", "not a number"), ("0,-1", ">= 0"), ("0.1", "two distinct"),
                       ("0,nan", "finite")):
        with pytest.raises(ValueError, match=match):
            crossover.parse_levels(bad)


@given(st.lists(st.floats(0, 10), min_size=2, max_size=40))
def test_the_bootstrap_band_holds_the_mean_and_lies_within_the_values(values):
    mean, low, high = crossover.bootstrap_band(np.array(values), np.random.default_rng(0))
    assert min(values) - 1e-12 <= low <= mean + 1e-9 and mean - 1e-9 <= high <= max(values) + 1e-12
    assert mean == pytest.approx(np.mean(values))


def test_the_band_shrinks_with_more_seeds():
    rng = np.random.default_rng(1)
    few = crossover.bootstrap_band(rng.normal(1, 0.1, 8), np.random.default_rng(0))
    many = crossover.bootstrap_band(rng.normal(1, 0.1, 512), np.random.default_rng(0))
    assert many[2] - many[1] < 0.5 * (few[2] - few[1])


def test_verdicts_follow_the_bands():
    def rows(*triples):
        return [{"level": i * 0.01, "mean": m, "low": lo, "high": hi, "n": 3}
                for i, (m, lo, hi) in enumerate(triples)]

    band = {"planner": rows((1, 0.9, 1.1), (2, 1.8, 2.2), (3, 2.9, 3.1)),
            "ppo": rows((5, 4, 6), (2, 1.5, 2.5), (1, 0.5, 1.5))}
    (c,) = crossover.crossings(band, {"planner": "planner", "ppo": "learned"})
    assert c["verdicts"] == ["loses", "not told apart", "beats"]
    assert c["first"] == {"beats": 0.02, "loses": 0.0, "not told apart": 0.01}


@pytest.mark.slow
def test_parkour_compare_backend_jax_writes_the_curve(tmp_path, capsys):
    pytest.importorskip("jax")
    from agents.evaluation.compare import main

    out = tmp_path / "xover"
    main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1", "--timesteps", "1024",
          "--noise-levels", "0,0.02", "--n-episodes", "3", "--out", str(out)])
    assert "first beats" in capsys.readouterr().out
    result = json.loads((out / "evaluation.json").read_text())["tasks"]["bounce"]
    assert set(result["bands"]) == {"planner", "mpc", "robust-mpc", "ppo"}
    assert result["bands"]["ppo"][0]["n"] == 2 and len(result["costs"]["ppo-s0"]) == 2
    assert (out / "crossover-bounce.png").stat().st_size > 1000
    # the same command continues it: the seeds are reused, the evaluation flown anew
    main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1", "--timesteps", "1024",
          "--noise-levels", "0,0.02", "--n-episodes", "3", "--out", str(out)])
    assert "parkour-train" not in capsys.readouterr().err
    result = json.loads((out / "evaluation.json").read_text())["tasks"]["bounce"]
    assert len(result["costs"]["ppo-s0"][0]) == 3
    # other settings are refused, naming them: the results of these are not replaced
    with pytest.raises(SystemExit):
        main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1", "--timesteps", "1024",
              "--noise-levels", "0,0.02", "--n-episodes", "4", "--out", str(out)])
    assert "n_episodes: 3 there, 4 now" in capsys.readouterr().err


def test_the_crossover_options_are_refused_in_one_line(capsys):
    from agents.evaluation.compare import main

    for argv, message in ((["--backend", "jax"], "needs --noise-levels"),
                          (["--noise-levels", "0,0.1"], "needs --backend jax"),
                          (["--backend", "jax", "--noise-levels", "0,x"], "not a number"),
                          (["--backend", "jax", "--noise-levels", "0,0.1", "--seeds", "3-1"], "empty")):
        with pytest.raises(SystemExit) as err:
            main(argv + ["--out", "/nonexistent/never"])
        assert err.value.code == 2
        assert message in capsys.readouterr().err
