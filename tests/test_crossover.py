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
    # the same command continues it: the seeds and the evaluation units are kept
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


# -- units, resume and --storage: several workers fill one curve ---------------------------------


@pytest.fixture(scope="module")
def alone(tmp_path_factory):
    """``(folder, table)`` of one worker's tiny curve (tests/shared_curve.py)."""
    pytest.importorskip("jax")
    from shared_curve import fly_alone

    out = tmp_path_factory.mktemp("alone") / "curve"
    return out, fly_alone(out)


@pytest.mark.slow  # (the module's curve trains its seeds once: about 20 s)
def test_a_resumed_curve_flies_only_its_missing_units(alone, tmp_path, capsys):
    import shutil

    from shared_curve import CURVE, FLOWN

    from agents.evaluation.compare import main

    ref, table = alone
    out = tmp_path / "resumed"
    shutil.copytree(ref, out)
    (out / "units" / "bounce__mpc__0.02.json").unlink()  # a unit an interrupted job left undone
    (out / "evaluation.json").unlink()
    main([*CURVE[3:], "--out", str(out)])
    captured = capsys.readouterr()
    flown = [line for line in captured.err.splitlines() if line.startswith(FLOWN)]
    assert len(flown) == 1 and flown[0].startswith(f"{FLOWN}0.02: mpc, 2 episodes")
    assert captured.out == table
    assert json.loads((out / "evaluation.json").read_text()) == json.loads(
        (ref / "evaluation.json").read_text())


@pytest.mark.slow  # (the module's curve trains its seeds once: about 20 s)
def test_two_workers_on_sqlite_fill_one_curve_and_a_third_resumes_it(alone, tmp_path):
    import optuna
    from shared_curve import flown_units, trained_copy, workers

    from agents.evaluation.crossover import curve_units

    ref, table = alone
    out = trained_copy(ref, tmp_path / "shared")  # (the training units are found done: fast)
    storage = f"sqlite:///{tmp_path / 'units.db'}"
    results = workers(out, storage, "curve")
    assert [stdout for stdout, _ in results] == [table, table]  # each draws the same curve
    assert flown_units(results) == 8  # 2 levels x (3 planners + ppo): each unit flown once
    assert json.loads((out / "evaluation.json").read_text()) == json.loads(
        (ref / "evaluation.json").read_text())
    trials = optuna.load_study(study_name="curve", storage=storage).get_trials()
    complete = [t.user_attrs["unit"] for t in trials if t.state.name == "COMPLETE"]
    units = curve_units(["bounce"], [0.0, 0.02], None)
    assert sorted(complete) == sorted(u.id for u in units)
    # a worker joining the finished study flies nothing and draws the same curve
    again = workers(out, storage, "curve", n=1)
    assert flown_units(again) == 0 and [s for s, _ in again] == [table]
