"""The mismatch crossover curve (agents/evaluation/crossover.py, ``parkour-compare --mismatch``):
the one-line refusals, one tiny run's bands for every policy group, the worlds flown at each level,
level 0 as the nominal flight."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agents.evaluation import crossover


@pytest.mark.parametrize("argv, message", [
    (["--backend", "jax", "--mismatch", "m0,0.1"], "not NAME:L0,L1"),
    (["--backend", "jax", "--mismatch", "m:0,x"], "'x' is not a number"),
    (["--backend", "jax", "--mismatch", "m:0,-0.1"], "finite level >= 0"),
    (["--backend", "jax", "--mismatch", "m:0,nan"], "finite level >= 0"),
    (["--backend", "jax", "--mismatch", "m:0.1"], "two distinct"),
    (["--backend", "jax", "--mismatch", "mass:0,0.1"], "'mass' is not a world parameter of bounce"),
    (["--backend", "jax", "--mismatch", "m:0,0.1", "--noise-levels", "0,0.1"], "not both"),
    (["--mismatch", "m:0,0.1"], "--mismatch needs --backend jax"),
])
def test_the_mismatch_options_are_refused_in_one_line(argv, message, capsys, tmp_path):
    from agents.evaluation.compare import main

    with pytest.raises(SystemExit) as err:
        main(argv + ["--tasks", "bounce", "--out", str(tmp_path / "never")])
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0]
    assert not (tmp_path / "never").exists()


def test_a_zero_model_parameter_is_flown_as_the_worlds_value():
    from parkour_gym.tasks import make_task

    system = make_task("bounce").system
    drag, mass = crossover.Mismatch.parse("drag:0,0.05"), crossover.Mismatch.parse("m:0,0.1,0.3")
    assert drag.absolute(system) and not mass.absolute(system)
    assert drag.env_kwargs(system, 0.05) == {"world": {"drag": 0.05}} and drag.env_kwargs(system, 0) == {}
    assert mass.env_kwargs(system, 0.3) == {"parameter_noise": {"m": 0.3}}
    assert drag.spreads(system, 0.05) == {}
    assert mass.spreads(system, 0) == {"robust-mpc": None, "adaptive-mpc": {"m": 0.1}}
    assert mass.spreads(system, 0.3) == {"robust-mpc": {"m": 0.3}, "adaptive-mpc": {"m": 0.3}}
    groups = crossover.learned_groups("bounce", mass)
    assert groups == {"ppo": {}, "ppo-dr": {"parameter_noise": {"m": 0.3}},
                      "ppo-dr-h4": {"parameter_noise": {"m": 0.3}, "history": 4}}


LEVELS = "0,0.3"
N_EPISODES = 6


@pytest.fixture(scope="module")
def curve(tmp_path_factory):
    pytest.importorskip("jax")
    from agents.evaluation.compare import main

    out = tmp_path_factory.mktemp("mismatch") / "curve"
    main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1", "--timesteps", "1024",
          "--mismatch", f"m:{LEVELS}", "--n-episodes", str(N_EPISODES), "--out", str(out)])
    return out


@pytest.mark.slow
def test_the_mismatch_curve_has_a_band_for_every_policy_group(curve):
    result = json.loads((curve / "evaluation.json").read_text())["tasks"]["bounce"]
    assert set(result["bands"]) == {"planner", "mpc", "robust-mpc", "adaptive-mpc",
                                    "ppo", "ppo-dr", "ppo-dr-h4"}
    for group in ("ppo", "ppo-dr", "ppo-dr-h4"):
        assert [r["n"] for r in result["bands"][group]] == [2, 2]
        assert result["crashes"][group]["seeds"] == 2
    assert [r["n"] for r in result["bands"]["mpc"]] == [N_EPISODES, N_EPISODES]
    assert (curve / "crossover-bounce.png").stat().st_size > 1000
    assert "seeds crash on the nominal episode" in (curve / "crossover.md").read_text()
    # ppo-dr-h4 trained with history 4 under the largest level's randomization
    config = (curve / "bounce" / "ppo-dr-h4-jax" / "seed-0" / "config.yaml").read_text()
    assert "history: 4" in config and "parameter_noise" in config


@pytest.mark.slow
def test_the_worlds_flown_have_the_levels_spread(curve):
    from parkour_gym.tasks import make_task

    result = json.loads((curve / "evaluation.json").read_text())["tasks"]["bounce"]
    nominal = make_task("bounce").system.world_values()["m"]
    at_zero, at_level = ([w.get("m", nominal) for w in level] for level in result["worlds"])
    assert at_zero == [nominal] * N_EPISODES
    relative = np.array(at_level) / nominal - 1
    assert len(set(at_level)) == N_EPISODES and 0.05 < relative.std() < 0.9  # std 0.3, 6 draws


@pytest.mark.slow
def test_level_zero_is_the_nominal_flight(curve):
    from agents.common import envs
    from agents.evaluation.episodes import load_policies, run_episode
    from parkour_gym.tasks import task_entry

    result = json.loads((curve / "evaluation.json").read_text())["tasks"]["bounce"]
    env = envs.make_env("bounce")
    options = {"start_noise": 0.0, task_entry("bounce").convention.noise_keyword: 0.0}
    (policy,) = load_policies([f"ppo={curve / 'bounce' / 'ppo-jax' / 'seed-0'}"])
    flown = [run_episode(env, policy.model, i, options)["cost"] for i in range(N_EPISODES)]
    assert result["costs"]["ppo-s0"][0] == flown
    (mpc_policy,) = load_policies(["mpc"])
    mpc = [run_episode(env, mpc_policy.actor(env), i, options)["cost"] for i in range(2)]
    assert result["costs"]["mpc"][0][:2] == mpc
    env.close()


@pytest.mark.slow
def test_a_folder_of_the_noise_curve_or_other_levels_is_refused(curve, capsys):
    from agents.evaluation.compare import main

    with pytest.raises(SystemExit):
        main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1", "--timesteps", "1024",
              "--mismatch", "m:0,0.2", "--n-episodes", str(N_EPISODES), "--out", str(curve)])
    assert "mismatch_levels" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--backend", "jax", "--tasks", "bounce", "--seeds", "0-1", "--timesteps", "1024",
              "--noise-levels", LEVELS, "--n-episodes", str(N_EPISODES), "--out", str(curve)])
    assert "mismatch" in capsys.readouterr().err


@pytest.mark.slow
def test_parkour_eval_flies_a_ppo_dr_run_in_the_nominal_world_but_not_another_history(curve):
    from agents.common import envs
    from agents.evaluation.episodes import check_compatible, load_policies

    dr, h4 = load_policies([f"{g}={curve / 'bounce' / f'{g}-jax' / 'seed-0'}"
                            for g in ("ppo-dr", "ppo-dr-h4")])
    entries = {"bounce": envs.entry_of("bounce")}
    check_compatible(dr, entries, {})  # parameter_noise is training-only
    check_compatible(h4, entries, {"history": 4})
    with pytest.raises(ValueError, match="history"):
        check_compatible(h4, entries, {})


@pytest.mark.parametrize("page, task, policies, level", [
    ("mismatch", "climb", ("mpc", "adaptive-mpc"), 0.1),
    ("mismatch-juggler", "juggle-walk", ("mpc", "adaptive-mpc"), 0.1),
    ("mismatch-drag", "climb", ("planner", "mpc", "adaptive-mpc"), 0.02),
    ("mismatch-drag", "climb", ("planner", "mpc", "adaptive-mpc"), 0.05),
])
def test_the_planner_points_of_docs_mismatch_are_what_the_code_flies(page, task, policies, level):
    """docs/mismatch*/crossover.md's planner means at one level, flown again (the learned rows
    need the trained folders and are not re-derived): every episode's cost equals the page's
    evaluation.json, and the means equal the table at the digits printed."""
    from pathlib import Path

    folder = Path(__file__).resolve().parents[1] / "docs" / page
    saved = json.loads((folder / "evaluation.json").read_text())
    settings = saved["settings"]
    mismatch = crossover.Mismatch(settings["mismatch"], tuple(settings["mismatch_levels"]))
    i = settings["mismatch_levels"].index(level)
    flown = crossover.evaluate_levels(task, list(policies), [], [level], settings["n_episodes"], 0,
                                      settings["start_noise"], mismatch=mismatch)
    text = (folder / "crossover.md").read_text().split(f"### {task}")[1]
    header = next(line for line in text.splitlines() if line.startswith("| level |"))
    row = next(line for line in text.splitlines() if line.startswith(f"| {level:g} |"))
    columns = [c.strip() for c in header.split("|")[1:-1]]
    cells = [c.strip() for c in row.split("|")[1:-1]]
    for policy in policies:
        costs = flown["costs"][policy][0]
        np.testing.assert_allclose(costs, saved["tasks"][task]["costs"][policy][i], rtol=1e-9, atol=1e-15)
        assert cells[columns.index(policy)].split(" ")[0] == f"{np.mean(costs):.3g}", (policy, cells)
