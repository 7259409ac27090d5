"""RL clients as they come (issue 37): an unknown keyword is a ``TypeError`` as Python's own,
and every client of :mod:`agents.clients` trains and is evaluated end to end on a tiny budget
(skipped, with its reason, where the client is not installed)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

import parkour_gym
from agents import clients
from agents.clients import compare
from parkour_gym.errors import UnknownParameter

#: What TorchRL's ``GymEnv`` looks for in a ``TypeError`` before it drops the ``frameskip`` it
#: passes (torchrl 0.14.1, ``torchrl/envs/libs/gym.py``: ``ACCEPTED_TYPE_ERRORS["frame_skip"]``).
TORCHRL_FRAMESKIP = "unexpected keyword argument 'frameskip'"


# -- an unknown keyword ---------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", sorted(parkour_gym.ENV_IDS))
def test_an_unknown_keyword_is_a_type_error_and_a_value_error_in_one_line(env_id):
    with pytest.raises(TypeError) as caught:
        gym.make(env_id, frameskip=4)
    err = caught.value
    assert isinstance(err, UnknownParameter) and isinstance(err, ValueError)
    message = str(err)
    assert "\n" not in message
    assert ": unknown parameter(s) ['frameskip']; known: " in message
    assert TORCHRL_FRAMESKIP in message


def test_the_unknown_keyword_message_names_every_unknown_name_and_python_s_first():
    with pytest.raises(ValueError, match=r"^parkourbot: unknown parameter\(s\) \['bogus', 'frameskip'\]; "
                                         r"known: d, .*; got an unexpected keyword argument 'bogus'"):
        gym.make("ParkourBot-Climb-v2", frameskip=4, bogus=1)


def test_the_vector_env_refuses_an_unknown_keyword_the_same_way():
    with pytest.raises(TypeError, match=TORCHRL_FRAMESKIP):
        gym.make_vec("ParkourBot-Climb-v2", num_envs=2, vectorization_mode="vector_entry_point",
                     frameskip=4)


def test_torchrl_gym_env_drops_frameskip_and_makes_the_env():
    pytest.importorskip("torchrl", reason="torchrl is not installed: pip install torchrl")
    from torchrl.envs import GymEnv

    env = GymEnv("ParkourBot-Climb-v2")
    rollout = env.rollout(3)
    assert rollout["next", "observation"].shape == (3, 11)
    env.close()


# -- the registry and the command ----------------------------------------------------------------


def test_the_registry_says_why_a_client_cannot_run():
    for name in ("cleanrl", "purejaxrl"):
        assert "single-file scripts" in clients.missing(name)
        assert clients.load(name) is None
    for name in ("sb3", "zoo", "sbx", "torchrl", "skrl", "rejax_ppo"):
        module = clients.load(name)
        assert module.NAME == name
        reason = module.missing()
        assert reason is None or (reason.startswith(f"{reason.split()[0]} is not installed: pip install")
                                  and "\n" not in reason)
    with pytest.raises(ValueError, match="unknown client 'nope'; choose from sb3, zoo"):
        clients.missing("nope")


@pytest.mark.parametrize("args, message", [
    (["--clients", "nope"], "unknown client 'nope'"),
    (["--steps", "0"], "--steps must be in 1..100000000, got 0"),
    (["--steps", "-5"], "--steps must be in 1..100000000, got -5"),
    (["--steps", "1e3"], "--steps: '1e3' is not an integer"),
    (["--seeds", "2-1"], "--seeds: the range '2-1' is empty"),
    (["--clients", "cleanrl"], "client cleanrl cannot run: CleanRL is single-file scripts"),
])
def test_bad_input_is_one_line_before_any_work(args, message, capsys):
    with pytest.raises(SystemExit) as caught:
        compare.main(args)
    assert caught.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_out_is_not_replaced_without_force(tmp_path, capsys):
    out = tmp_path / "clients.json"
    out.write_text("{}")
    with pytest.raises(SystemExit):
        compare.main(["--clients", "sb3", "--out", str(out)])
    assert "exists; pass --force" in capsys.readouterr().err
    assert out.read_text() == "{}"


# -- each client end to end ----------------------------------------------------------------------

#: Each client's tiny budget (env steps): what one of its updates needs, at most a few seconds.
TINY = {"sb3": 256, "zoo": 256, "sbx": 256, "torchrl": 256, "skrl": 256}


@pytest.fixture(scope="module")
def trained():
    """Client -> its policy trained on ParkourBot-Bounce-v2 with seed 0 (each trained once)."""
    return {}


@pytest.fixture
def x64_off():
    """JAX's default, float32, while a client trains and flies: ``python -m agents.clients``
    runs each in a fresh process, where it is off, but other tests of the same worker turn
    ``jax_enable_x64`` on for the process (test_jax_env.py at import), and SBX, like any
    float32 JAX agent, then fails on its own mixed dtypes. Restored after the test."""
    jax = sys.modules.get("jax")
    if jax is None or not jax.config.jax_enable_x64:
        yield
        return
    jax.config.update("jax_enable_x64", False)
    try:
        yield
    finally:
        jax.config.update("jax_enable_x64", True)


def _train(trained, name):
    reason = clients.missing(name)
    if reason is not None:
        pytest.skip(reason)
    if name not in trained:
        trained[name] = clients.load(name).run("ParkourBot-Bounce-v2", TINY[name], 0)
    return trained[name]


@pytest.mark.parametrize("name", sorted(TINY))
def test_each_client_trains_and_flies_the_nominal_episode(name, trained, x64_off):
    policy = _train(trained, name)
    env = gym.make("ParkourBot-Bounce-v2")
    obs, _ = env.reset(seed=0)
    action = np.asarray(policy(obs))
    assert action.shape == env.action_space.shape and np.isfinite(action).all()  # skrl's may leave the box
    assert np.array_equal(np.asarray(policy(obs)), action)  # deterministic
    result = compare.evaluate("ParkourBot-Bounce-v2", policy)
    assert math.isfinite(result["J"]) and result["J"] > 0


def test_a_run_is_seeded_and_evaluated_on_the_nominal_episode(trained):
    policy = _train(trained, "sb3")
    row = compare.train_and_evaluate("sb3", "ParkourBot-Bounce-v2", TINY["sb3"], 0)
    assert row["error"] is None and row["failure"] is None
    assert row["J"] == compare.evaluate("ParkourBot-Bounce-v2", policy)["J"]
    assert row["J"] != compare.train_and_evaluate("sb3", "ParkourBot-Bounce-v2", TINY["sb3"], 1)["J"]


def test_rl_zoo_with_no_entry_of_ours_is_sb3_s_defaults(trained):
    """RL Zoo's ``default`` entry is SB3's PPO defaults: the same seed gives the same policy."""
    zoo, sb3 = _train(trained, "zoo"), _train(trained, "sb3")
    env = gym.make("ParkourBot-Bounce-v2")
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        assert np.array_equal(zoo(obs), sb3(obs))
        obs, *_ = env.step(sb3(obs))


def test_a_client_that_raises_is_a_row_with_its_error(monkeypatch):
    def run(env_id, steps, seed):
        return lambda obs: np.array([np.nan], np.float32)

    monkeypatch.setattr(clients.load("sb3"), "run", run)
    row = compare.train_and_evaluate("sb3", "ParkourBot-Bounce-v2", 1, 0)
    assert row["J"] is None and row["error"].startswith("ValueError: ") and "nan" in row["error"].lower()


@pytest.mark.slow
def test_the_command_writes_its_table_and_json(tmp_path):
    out = tmp_path / "clients.json"
    done = subprocess.run([sys.executable, "-m", "agents.clients", "--clients", "sb3", "--steps", "64",
                           "--seeds", "0", "--out", str(out)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    result = json.loads(out.read_text())
    assert [r["env_id"] for r in result["runs"]] == list(compare.ENV_IDS)
    assert result["references"]["ParkourBot-Climb-v2"]["planner_J"] == pytest.approx(1.5552e-4, rel=1e-3)
    assert "| sb3 | ParkourBot-Bounce-v2 | 0 | 64 |" in done.stdout
