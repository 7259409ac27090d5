"""RL Baselines3 Zoo on this project's environments: the command, its entry check and its runs
evaluated on the project's terms.

``agents/hyperparams/<algo>.yml`` are RL Zoo files (:mod:`agents.training.train` describes the format),
so RL Zoo trains on any registered id with them::

    python -m rl_zoo3.train --algo ppo --env ParkourBot-Climb-v0 --gym-packages parkour_gym \\
        --conf-file agents/hyperparams/ppo.yml --log-folder logs --seed 0

It writes ``logs/ppo/ParkourBot-Climb-v0_1/`` (the model ``ParkourBot-Climb-v0.zip``, the
entry it used in ``ParkourBot-Climb-v0/config.yml``, its arguments in ``args.yml``, Monitor
logs, ``evaluations.npz`` whose returns went through SB3's ``Monitor``, rounded to 6 decimals).

* :func:`check_entry`: RL Zoo's own preprocessing of an entry (``ExperimentManager``:
  schedules, wrappers, action noise, the env and the SB3 model), without training;
* :func:`load_zoo_run` and :func:`evaluate_zoo_run`: a run folder of RL Zoo, its model loaded
  by SB3 and evaluated in the env RL Zoo evaluated in (unrounded costs ``J``);
* :func:`export_run_folder`: the same run as one of the project's run folders
  (:mod:`agents.common.run_folder`), which ``parkour-eval`` evaluates beside the planners::

    python -m agents.training.zoo logs/ppo/ParkourBot-Climb-v0_1 --run-folder runs/zoo-climb
    parkour-eval planner mpc runs/zoo-climb --out results/zoo-climb

Needs the ``zoo`` extra (``pip install -e ".[agents,zoo]"``) for :func:`check_entry` and RL Zoo
itself; the evaluation needs only the ``agents`` extra.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import sys
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import parkour_gym
from agents.common import envs, models, run_folder, safe_yaml
from agents.common.wrappers import AgentActions
from agents.training import hyperparameters
from parkour_gym.cli import ArgumentParser, fail
from parkour_gym.files import new_folder
from parkour_gym.tasks import task_entry

#: The wrappers of ``env_wrapper`` an evaluation rebuilds (the reward scale is left out).
EVALUATION_WRAPPERS = {hyperparameters.AGENT_ACTIONS: AgentActions}


class _ZooLoader(safe_yaml.BoundedLoader):
    """``safe_load`` (its aliases bounded: :class:`agents.common.safe_yaml.BoundedLoader`) plus the one
    tag RL Zoo writes: its ``config.yml`` and ``args.yml`` are ``yaml.dump`` of an
    ``OrderedDict`` (read here as a plain dict of its pairs)."""


def _ordered_dict(loader: yaml.SafeLoader, node: yaml.Node) -> dict:
    (pairs,) = loader.construct_sequence(node, deep=True)
    return {key: value for key, value in pairs}


_ZooLoader.add_constructor("tag:yaml.org,2002:python/object/apply:collections.OrderedDict",
                           _ordered_dict)


class ZooFileError(ValueError, yaml.YAMLError):
    """An RL Zoo file that cannot be read (a ``ValueError`` for the commands' one-line error path,
    and a ``yaml.YAMLError``)."""


def read_zoo_yaml(path: str | Path) -> dict[str, Any]:
    """An RL Zoo ``config.yml`` / ``args.yml`` as a dict, read without constructing objects.

    Raises:
        ZooFileError: naming the file, if it cannot be read, is not valid YAML, its aliases expand
            past :data:`agents.common.safe_yaml.MAX_YAML_ALIAS_NODES`, or it is not a mapping.
    """
    path = Path(path)
    try:
        value = safe_yaml.load_yaml(path.read_text(), _ZooLoader) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ZooFileError(f"{path}: not valid YAML ({reason})") from None
    if not isinstance(value, dict):
        raise ZooFileError(f"{path}: expected a mapping, got {type(value).__name__}")
    return value


def zoo_command(algo: str, env_id: str, *extra: str) -> list[str]:
    """``python -m rl_zoo3.train`` with this project's file for ``algo`` on ``env_id``."""
    return [sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id,
            "--gym-packages", "parkour_gym", "--conf-file", str(hyperparameters.hyperparams_path(algo)),
            *extra]


def check_entry(algo: str, env_id: str, conf_file: str | Path | None = None,
                log_folder: str | Path = "logs", seed: int = 0):
    """Let RL Zoo's ``ExperimentManager`` preprocess the entry of ``env_id`` and build its model
    (what ``rl_zoo3.train`` does before ``learn``); returns ``(model, saved_hyperparams)``.

    Args:
        algo: ``ppo``, ``sac`` or ``td3``.
        env_id: a registered environment id.
        conf_file: the hyperparameter file (default: the project's for ``algo``).
        log_folder: where RL Zoo writes its (empty) run folder.
        seed: the run's seed.

    Raises:
        whatever RL Zoo raises for an entry it rejects (e.g. ``TypeError`` for an unknown SB3
        keyword, ``ValueError`` for a missing entry).
    """
    from rl_zoo3.exp_manager import ExperimentManager

    conf = str(hyperparameters.hyperparams_path(algo) if conf_file is None else conf_file)
    args = argparse.Namespace(algo=algo, env=env_id, conf_file=conf, seed=seed,
                              gym_packages=["parkour_gym"])
    manager = ExperimentManager(args, algo, env_id, str(log_folder), seed=seed, config=conf,
                                eval_freq=-1, verbose=0, device="cpu")
    with contextlib.redirect_stdout(io.StringIO()):
        model, saved = manager.setup_experiment()
    model.get_env().close()
    return model, saved


def load_zoo_run(folder: str | Path, device: str = "cpu"):
    """A run folder of ``rl_zoo3.train`` (``<log>/<algo>/<env_id>_<n>``).

    Returns:
        ``(model, env_id, hyperparams, args)``: the SB3 model (the final one,
        ``<env_id>.zip``), the env id, the entry RL Zoo used and its command-line arguments.

    Raises:
        FileNotFoundError: if ``folder`` is not such a folder.
    """
    import stable_baselines3

    folder = Path(folder)
    configs = sorted(folder.glob("*/config.yml"))
    if not configs:
        raise FileNotFoundError(f"{folder} is not an RL Zoo run folder (no <env_id>/config.yml)")
    env_id = envs.registered_env_id(configs[0].parent.name, str(configs[0].parent))
    model_path = folder / f"{env_id}.zip"
    if not model_path.is_file():
        raise FileNotFoundError(f"{folder} has no {model_path.name}")
    hyperparams = read_zoo_yaml(configs[0])
    args = read_zoo_yaml(configs[0].parent / "args.yml")
    algo = args.get("algo", folder.parent.name)
    if algo not in hyperparameters.ALGOS:
        raise ValueError(f"{folder}: algo {algo!r} is not one of {', '.join(hyperparameters.ALGOS)}")
    # Rebuilt from the entry (policy_kwargs parsed, never evaluated) and model.zip's tensors;
    # the zip's pickled data is never read (agents.common.models.read_parameters).
    env = zoo_eval_env(env_id, hyperparams)
    kwargs = hyperparameters.sb3_kwargs(algo, hyperparams, env.action_space.shape)
    cls = getattr(stable_baselines3, run_folder.ALGO_CLASSES[algo])
    model = cls(hyperparams.get("policy", "MlpPolicy"), env, device=device,
                policy_kwargs=kwargs.get("policy_kwargs"),
                **({"buffer_size": 1} if algo in ("sac", "td3") else {}))
    params, variables = models.read_parameters(folder, device, model_file=model_path.name,
                                             names=("policy", models.VARIABLES_ENTRY),
                                             max_bytes=models.entry_limit(model))
    models.set_weights(model, params, variables, folder)
    model.num_timesteps = _num_timesteps(model_path)
    return model, env_id, hyperparams, args


#: The largest ``data`` entry (SB3's JSON of the model's settings, a few kB) read from an RL Zoo
#: model, checked from the zip's directory before reading.
MAX_DATA_BYTES = 16 * 2**20


def _num_timesteps(model_path: Path) -> int:
    """``num_timesteps`` of an SB3 zip's ``data`` entry (its plain JSON fields only, never its
    pickled ones); ``ValueError`` for a missing, oversized or corrupt entry."""
    try:
        with zipfile.ZipFile(model_path) as archive:
            info = archive.getinfo("data")
            if info.file_size > MAX_DATA_BYTES:
                raise ValueError(f"{model_path}: its data entry holds {info.file_size} bytes, more "
                                 f"than {MAX_DATA_BYTES}; refused")
            data = json.loads(archive.read(info))
        value = data.get("num_timesteps", 0) if isinstance(data, dict) else 0
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise ValueError(f"{model_path}: data.num_timesteps must be an integer >= 0, got {value!r}")
        return value
    except (KeyError, OSError, UnicodeDecodeError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise ValueError(f"{model_path}: not a readable SB3 model ({type(exc).__name__})") from None


def zoo_eval_env(env_id: str, hyperparams: dict[str, Any], env_kwargs: dict | None = None) -> gym.Env:
    """The env RL Zoo evaluated an entry in: ``gym.make(env_id, **env_kwargs)`` (RL Zoo gives its
    evaluation env the command line's keywords, not the entry's ``env_kwargs``), then the
    entry's ``env_wrapper`` without the reward scale, and no ``Monitor`` (unrounded returns);
    the id's own reward scale (``-v2``) set to 1 unless ``env_kwargs`` name one, so that the
    return is ``-J``.

    Raises:
        ValueError: for a wrapper other than the project's (a run's files are data: nothing
            else is imported from them).
    """
    env = envs.make_raw_env(env_id, **{"reward_scale": 1.0, **(env_kwargs or {})})
    for item in hyperparameters._wrapper_list(hyperparams.get("env_wrapper")):
        name = hyperparameters._wrapper_name(item)
        kwargs = dict(item[name] or {}) if isinstance(item, dict) else {}
        if name == hyperparameters.SCALE_REWARD:
            continue
        if name not in EVALUATION_WRAPPERS:
            raise ValueError(f"env_wrapper {name}: only {', '.join(EVALUATION_WRAPPERS)} and "
                             f"{hyperparameters.SCALE_REWARD} are rebuilt")
        env = EVALUATION_WRAPPERS[name](env, **kwargs)
    return env


def evaluate_zoo_run(folder: str | Path, n_episodes: int = 1, seed: int = 0) -> dict[str, Any]:
    """The deterministic policy of an RL Zoo run on its task: episode costs ``J = -return``.

    Returns:
        ``{"env_id", "costs" (list), "mean_cost", "failures"}`` (a failure: the episode ended
        before its last impact).
    """
    model, env_id, hyperparams, args = load_zoo_run(folder)
    env_kwargs = args.get("eval_env_kwargs") or args.get("env_kwargs") or {}
    env = zoo_eval_env(env_id, hyperparams, env_kwargs)
    costs, failures = [], 0
    for episode in range(n_episodes):
        obs, info = env.reset(seed=seed + episode)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, info = env.step(action)
            total += float(reward)
            done = terminated or truncated
        failures += int(bool(info.get("failure")))
        costs.append(-total)
    env.close()
    return {"env_id": env_id, "costs": costs, "mean_cost": float(np.mean(costs)), "failures": failures}


def _wall_time(folder: Path) -> float | None:
    """The training's wall time: the last ``t`` (seconds since start) of its Monitor logs."""
    times = []
    for path in folder.glob("*.monitor.csv"):
        with path.open() as f:
            next(f, None)  # the Monitor's JSON header line
            times += [float(row["t"]) for row in csv.DictReader(f)]
    return max(times) if times else None


def export_run_folder(folder: str | Path, out: str | Path, force: bool = False) -> Path:
    """Write an RL Zoo run as a run folder of this project (``model.zip``, ``config.yaml``,
    ``summary.json``; :mod:`agents.common.run_folder`), so that ``parkour-eval`` evaluates it.

    The entry must act through ``agents.runs.AgentActions`` (the project's action convention,
    which ``parkour-eval``'s env applies); ``config.yaml``'s ``env_kwargs`` are the training
    envs' (the id's version defaults, the entry's ``env_kwargs``, the wrapper's action mode).
    ``final_eval_cost`` is the nominal episode's ``J`` in the id's evaluation env, unrounded.

    Raises:
        ValueError: for an entry without ``AgentActions``, or with a wrapper not the project's.
        parkour_gym.files.RunExistsError: if ``out`` holds something and not ``force``.
    """
    folder = Path(folder)
    model, env_id, hyperparams, args = load_zoo_run(folder)
    task = parkour_gym.ENV_IDS.get(env_id)
    if task is None:
        raise ValueError(f"{env_id} is not one of this project's ids")
    actions = [item for item in hyperparameters._wrapper_list(hyperparams.get("env_wrapper"))
               if hyperparameters._wrapper_name(item) == hyperparameters.AGENT_ACTIONS]
    if not actions:
        raise ValueError(f"{folder}: the model acts on {env_id}'s own actions, not through "
                         f"{hyperparameters.AGENT_ACTIONS} (the action convention parkour-eval applies)")
    settings = hyperparameters.zoo_settings(hyperparams)
    mode = settings["action_mode"] or task_entry(task).convention.agents_mode
    defaults = {k: v for k, v in gym.spec(env_id).kwargs.items() if k != "task"}
    evaluation = evaluate_zoo_run(folder, n_episodes=1)
    config = {
        "task": task, "algo": args.get("algo", folder.parent.name), "seed": args.get("seed"),
        "env_id": env_id,
        "env_kwargs": envs.resolve_env_kwargs(task, {**defaults, **settings["env_kwargs"],
                                                     "action_mode": mode}),
        "eval_env_kwargs": envs.resolve_env_kwargs(task, {**defaults, "action_mode": mode}),
        "reward_scale": settings["reward_scale"],
        "hyperparameters": hyperparams,
        "timesteps": int(model.num_timesteps),
        "n_envs": int(hyperparams.get("n_envs", 1)),
        "rl_zoo_folder": str(folder),
    }
    summary = {
        "task": task, "algo": config["algo"], "seed": config["seed"],
        "env_steps": int(model.num_timesteps), "wall_time": _wall_time(folder),
        "final_eval_cost": evaluation["mean_cost"], "source": "rl_zoo3",
    }
    out = new_folder(out, force=force, kind="zoo-run")
    evaluations = run_folder.load_evaluations(folder)  # RL Zoo's EvalCallback history (Monitor returns)
    models.save_run(out, model, config, summary, evaluations)
    return out


def main(argv: list[str] | None = None) -> None:
    parser = ArgumentParser(
        prog="python -m agents.training.zoo",
        description="Evaluate an RL Zoo run folder (<log>/<algo>/<env_id>_<n>) in its env: the "
                    "deterministic policy's episode costs J, unrounded.")
    parser.add_import_option()
    parser.add_argument("folder")
    parser.add_argument("--episodes", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0, help="RL Zoo's --seed")
    parser.add_argument("--run-folder", default=None, metavar="OUT",
                        help="also write the run as a project run folder (for parkour-eval)")
    parser.add_force_option("--run-folder", dest="run_folder")
    args = parser.parse_args(argv)
    try:
        result = evaluate_zoo_run(args.folder, args.episodes, args.seed)
        if args.run_folder is not None:
            export_run_folder(args.folder, args.run_folder, force=args.force)
    except (FileNotFoundError, FileExistsError, ValueError) as exc:
        fail("agents.training.zoo", str(exc))
    print(f"{args.folder}: {result['env_id']}: mean J = {result['mean_cost']:.6g} over "
          f"{len(result['costs'])} episodes ({result['failures']} failed)")
    if args.run_folder is not None:
        print(f"wrote run folder {args.run_folder} (parkour-eval {args.run_folder} ...)")


if __name__ == "__main__":
    main()
