"""Imitation of the receding-horizon planner: behaviour cloning and DAgger.

Both train the actor of a stable-baselines3 ``PPO`` ``MlpPolicy`` by regression: the
deterministic action of a PPO policy is the mean of its Gaussian (clipped to the action box),
so fitting ``mean(obs)`` to ``a_expert(obs)`` over labelled observations (a Huber loss, see
:func:`fit_policy`) makes ``model.predict(obs, deterministic=True)`` imitate the expert.
The critic is fitted at the same time to the discounted returns-to-go of the collected
episodes (``gamma`` of the PPO model), so that ``model.learn`` can continue from a clone with
a critic that roughly knows the task (warm-starting PPO). The policy's ``log_std`` is not
trained; choose it with ``ppo_kwargs={"policy_kwargs": {"log_std_init": ...}}``.

Labels are actions in the convention of the environment passed (for
:func:`agents.common.envs.make_env`: ``a in [-1, 1]^A``, the rescaled action of the system's agent
action mode); the expert is a :class:`~agents.evaluation.planner_policy.PlannerPolicy` built on that same
environment, so its actions are in that convention. Nothing here depends on the system: any
registered task works.

* :func:`behaviour_cloning`: roll the expert out from perturbed starts (``start_noise``),
  label every observation with its action, regress.
* :func:`bc_from_dataset`: behaviour cloning from a Minari dataset (``parkour-dataset``'s,
  :mod:`agents.data.datasets`): its actions, recorded in its env's own action space, are converted
  to the learner's env's convention (:func:`demonstrations_from_dataset`), then regressed.
* :func:`dagger` (Ross, Gordon and Bagnell 2011): iteration ``i`` rolls out the mixture that
  takes the expert's action with probability ``beta**i`` (so iteration 0 is the expert alone)
  and the learner's otherwise, labels every visited observation with the expert's action,
  aggregates all data so far and retrains.

The imitation package (``imitation``) does not install beside current stable-baselines3;
this module is the project's own, small implementation.

CLI: ``parkour-imitate --task climb --algo dagger --episodes 40 --seed 0 --out runs/climb-dagger``
(or ``parkour-imitate --task climb --dataset parkourbot/climb/mpc-v0 --out runs/climb-bc-data``)
writes a run folder (:func:`agents.common.models.save_run`, algo ``"bc"`` / ``"dagger"``) that
``agents.common.models.load_run`` and ``parkour-eval`` load like any other run. Its PPO model is built
as ``parkour-train`` builds one (``agents/hyperparams/ppo.yml``, ``n_envs`` training envs) and
its critic's targets are scaled by that file's ``reward_scale``, so
``PPO.load(folder / "model.zip", env=...)`` followed by ``model.learn`` warm-starts PPO.
"""

from __future__ import annotations

import functools
import math
import shutil
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gymnasium as gym
import numpy as np

from agents.common import envs, models, run_folder
from agents.evaluation.episodes import condition_options, run_episode
from agents.evaluation.planner_policy import PlannerPolicy
from agents.training.hyperparameters import load_hyperparams, reward_scale, sb3_kwargs
from parkour_gym.cli import ArgumentParser, fail, task_id, tasks_help
from parkour_gym.files import check_output, folder_lock
from parkour_gym.threads import set_torch_threads

if TYPE_CHECKING:  # torch and SB3 are imported where used: --help answers without them
    from stable_baselines3 import PPO

#: Default start-state noise (std per state component) of the demonstrations.
DEFAULT_START_NOISE = 0.05
#: Default width of the Huber loss on the actions (action units of ``make_env``'s ``[-1, 1]``;
#: 0.01 ~ 0.008 rad of the ParkourBot's leg angle): quadratic below, absolute above.
DEFAULT_HUBER_DELTA = 0.01


@dataclass
class Demonstrations:
    """Labelled observations.

    Attributes:
        observations: shape ``(M, 2 n + 1)`` float32, the observations visited (``n`` the
            system's state dimension).
        actions: shape ``(M, A)`` float32, the expert's action at each (env action convention).
        returns: shape ``(M,)``, discounted return-to-go from each observation of the episode
            actually flown (the behaviour policy's, with the rewards of the env).
        episode_costs: ``J`` (= ``-return``, undiscounted) of every episode flown.
    """

    observations: np.ndarray
    actions: np.ndarray
    returns: np.ndarray
    episode_costs: list[float]

    def __len__(self) -> int:
        return len(self.observations)

    def __add__(self, other: Demonstrations) -> Demonstrations:
        return Demonstrations(
            np.concatenate([self.observations, other.observations]),
            np.concatenate([self.actions, other.actions]),
            np.concatenate([self.returns, other.returns]),
            self.episode_costs + other.episode_costs,
        )


def collect_demonstrations(
    env: gym.Env,
    expert,
    n_episodes: int,
    seed: int,
    start_noise: float = DEFAULT_START_NOISE,
    learner=None,
    beta: float = 1.0,
    gamma: float = 0.99,
) -> Demonstrations:
    """Roll out the expert (or an expert/learner mixture) and label every observation.

    Args:
        env: the environment (actions in its convention).
        expert: the labeller, e.g. ``PlannerPolicy(env, "receding_horizon")``; queried on every
            observation of every episode, in order.
        n_episodes: episodes to fly.
        seed: seeds the first ``env.reset`` (start noise) and the mixture's coin flips.
        start_noise: std of the Gaussian noise on each start-state component.
        learner: the policy acting when the coin says so (``None``: the expert always acts).
        beta: probability that the expert's action is applied at a step (with a learner).
        gamma: discount of the returns-to-go.

    Returns:
        The labelled observations, ``n_episodes * N`` at most (fewer if episodes fail).
    """
    rng = np.random.default_rng(seed)
    observations, actions, returns, costs = [], [], [], []
    for episode in range(n_episodes):
        obs, _ = env.reset(seed=seed if episode == 0 else None, options={"start_noise": start_noise})
        rewards, done = [], False
        while not done:
            label, _ = expert.predict(obs, deterministic=True)
            action = label
            if learner is not None and rng.random() >= beta:
                action, _ = learner.predict(obs, deterministic=True)
            observations.append(np.asarray(obs, np.float32))
            actions.append(np.asarray(label, np.float32))
            obs, reward, terminated, truncated, _ = env.step(action)
            rewards.append(float(reward))
            done = terminated or truncated
        to_go = 0.0
        episode_returns = []
        for reward in reversed(rewards):
            to_go = reward + gamma * to_go
            episode_returns.append(to_go)
        returns.extend(reversed(episode_returns))
        costs.append(-sum(rewards))
    return Demonstrations(np.array(observations), np.array(actions), np.array(returns), costs)


def make_learner(env, seed: int, ppo_kwargs: dict | None = None) -> PPO:
    """A fresh ``PPO("MlpPolicy", env)`` on CPU, seeded; ``ppo_kwargs`` go to ``PPO``.

    ``env`` is the env (or VecEnv) PPO would train on; imitation only needs its spaces.
    """
    kwargs = {"verbose": 0, "device": "cpu", **(ppo_kwargs or {})}
    from stable_baselines3 import PPO

    return PPO("MlpPolicy", env, seed=seed, **kwargs)


def fit_policy(
    model: PPO,
    demonstrations: Demonstrations,
    gradient_steps: int = 2000,
    batch_size: int = 256,
    learning_rate: float = 3e-3,
    value_coef: float = 0.5,
    return_scale: float = 1.0,
    huber_delta: float | None = DEFAULT_HUBER_DELTA,
    seed: int = 0,
) -> float:
    """Regress the actor's mean on the expert actions (and the critic on the returns).

    The actor's loss is the Huber loss of width ``huber_delta`` (``None``: squared error).
    Where the expert's labels have several modes (climb: nearby starts with different local
    optima, some angles at the action bound) a squared error averages them and the clone lands
    between the modes; the Huber loss follows the majority (the median, at large residuals).

    Args:
        model: the PPO model, trained in place.
        demonstrations: the data.
        gradient_steps: Adam steps on minibatches drawn with replacement.
        batch_size: minibatch size.
        learning_rate: Adam step size.
        value_coef: weight of the critic's squared error (0: leave the critic alone).
        huber_delta: width of the actor's Huber loss, action units (``None``: squared error).
        return_scale: the critic's target is ``return_scale`` times the returns-to-go: the
            ``reward_scale`` PPO will train with, so the warm-started critic speaks its units.
        seed: seeds the minibatch draws.

    Returns:
        The actor's mean squared error on all of ``demonstrations`` after training
        (action units squared).
    """
    policy = model.policy
    policy.set_training_mode(True)
    import torch

    obs = torch.as_tensor(demonstrations.observations, device=policy.device)
    target = torch.as_tensor(demonstrations.actions, device=policy.device)
    returns = torch.as_tensor(return_scale * demonstrations.returns, dtype=torch.float32,
                              device=policy.device)
    parameters = [p for name, p in policy.named_parameters() if name != "log_std"]
    optimizer = torch.optim.Adam(parameters, lr=learning_rate)
    rng = np.random.default_rng(seed)
    for _ in range(gradient_steps):
        idx = torch.as_tensor(rng.integers(0, len(obs), size=min(batch_size, len(obs))))
        mean = policy.get_distribution(obs[idx]).distribution.mean
        if huber_delta is None:
            loss = torch.nn.functional.mse_loss(mean, target[idx])
        else:
            loss = torch.nn.functional.huber_loss(mean, target[idx], delta=huber_delta) / huber_delta
        if value_coef > 0:
            values = policy.predict_values(obs[idx]).squeeze(-1)
            loss = loss + value_coef * torch.nn.functional.mse_loss(values, returns[idx])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    policy.set_training_mode(False)
    with torch.no_grad():
        mean = policy.get_distribution(obs).distribution.mean
        return float(torch.nn.functional.mse_loss(mean, target))


def _nominal_episode(env: gym.Env, policy) -> dict:
    """The deterministic episode from the task's nominal start (no noise): ``cost``, ``impacts``."""
    return run_episode(env, policy, seed=0, options=condition_options(env.unwrapped.task.name, "nominal"))


def behaviour_cloning(env: gym.Env, expert, n_episodes: int, seed: int = 0, **kwargs) -> PPO:
    """Behaviour cloning: regress a PPO actor on expert demonstrations from perturbed starts.

    :func:`dagger` with one round (``n_iterations=1``): the expert flies all ``n_episodes``
    from starts perturbed by ``start_noise``, every observation is labelled with its action, and
    the learner is fitted once.

    Args:
        env, expert, n_episodes, seed: as :func:`dagger`.
        **kwargs: the other keywords of :func:`dagger` (``start_noise``, ``model``,
            ``ppo_kwargs``, ``history``, ``verbose``) and of :func:`fit_policy`.

    Returns:
        The trained PPO model (``model.save`` / ``PPO.load`` / ``model.learn`` as usual).
    """
    return dagger(env, expert, n_episodes, seed=seed, n_iterations=1, **kwargs)


def _fit_round(model, env, data, iteration: int, rollout_cost: float, start: float,
               history: list | None, fit_kwargs: dict) -> dict:
    """Fit the policy to ``data``, run the nominal episode, and record the round (appended to
    ``history`` when given): the one bookkeeping of DAgger's rounds and of BC from a dataset."""
    mse = fit_policy(model, data, **fit_kwargs)
    nominal = _nominal_episode(env, model)
    record = {
        "iteration": iteration, "samples": len(data), "mse": mse, "rollout_cost": rollout_cost,
        "nominal_cost": nominal["cost"], "nominal_impacts": nominal["impacts"],
        "seconds": time.perf_counter() - start,
    }
    if history is not None:
        history.append(record)
    return record


def dagger(
    env: gym.Env,
    expert,
    n_episodes: int,
    seed: int = 0,
    n_iterations: int = 4,
    beta: float = 0.5,
    start_noise: float = DEFAULT_START_NOISE,
    model: PPO | None = None,
    ppo_kwargs: dict | None = None,
    history: list | None = None,
    verbose: int = 1,
    **fit_kwargs,
) -> PPO:
    """DAgger with the receding-horizon planner as the expert.

    Iteration ``i = 0 .. n_iterations - 1`` flies ``n_episodes // n_iterations`` episodes
    (the remainder in the first) with the mixture that applies the expert's action with
    probability ``beta**i`` (iteration 0: the expert alone, i.e. behaviour-cloning data), labels
    every visited observation with the expert, aggregates and retrains the learner on all data.
    The expert-label budget is the same as behaviour cloning's with the same ``n_episodes``.

    Args:
        env: the environment (actions in its convention; unscaled rewards for the costs).
        expert: the labeller, e.g. ``PlannerPolicy(env, "receding_horizon")``.
        n_episodes: expert-labelled episodes in all rounds together (``N`` labels each).
        seed: seeds the PPO model (network initialization), the starts, the mixture and the
            minibatches.
        n_iterations: rounds of collect-and-retrain (1 = behaviour cloning).
        beta: the mixture's decay.
        start_noise: std of the start-state noise of the rollouts.
        model: a PPO model to train further (default: :func:`make_learner`).
        ppo_kwargs: keywords of a new PPO model.
        history: if given, one record per round is appended (``iteration``, ``samples``,
            ``mse``, ``rollout_cost`` (mean J of the episodes flown), ``nominal_cost``,
            ``nominal_impacts``, ``seconds``).
        verbose: 1 prints one line per round.
        **fit_kwargs: keywords of :func:`fit_policy`.

    Raises:
        ValueError: if ``n_episodes < n_iterations``.

    Returns:
        The trained PPO model.
    """
    if n_episodes < n_iterations:
        raise ValueError(f"n_episodes ({n_episodes}) must be at least n_iterations ({n_iterations})")
    model = make_learner(env, seed, ppo_kwargs) if model is None else model
    fit_kwargs.setdefault("seed", seed)
    per_iteration = [n_episodes // n_iterations] * n_iterations
    per_iteration[0] += n_episodes % n_iterations
    data = None
    for i, episodes in enumerate(per_iteration):
        start = time.perf_counter()
        batch = collect_demonstrations(
            env, expert, episodes, seed=seed + 1000 * i, start_noise=start_noise,
            learner=None if i == 0 else model, beta=beta**i, gamma=model.gamma,
        )
        data = batch if data is None else data + batch
        record = _fit_round(model, env, data, i, float(np.mean(batch.episode_costs)), start,
                            history, fit_kwargs)
        mse = record["mse"]
        if verbose:
            print(f"[imitation] round {i + 1}/{n_iterations}: {record['samples']} samples, "
                  f"beta {beta**i:.3g}, mse {mse:.3g}, rollout J {record['rollout_cost']:.3g}, "
                  f"nominal J {record['nominal_cost']:.3g} ({record['seconds']:.1f} s)", flush=True)
    return model


# -- behaviour cloning from a Minari dataset -------------------------------------------------------


def load_dataset(dataset):
    """``dataset`` if it is a ``MinariDataset``, else ``minari.load_dataset(dataset)``.

    Raises:
        ValueError: without minari (naming the ``datasets`` extra) or for an unknown id.
    """
    if not isinstance(dataset, str):
        return dataset
    from agents.data.datasets import import_minari

    minari = import_minari()
    try:
        return minari.load_dataset(dataset)
    except (FileNotFoundError, ValueError) as exc:
        raise ValueError(f"cannot load dataset {dataset!r}: {exc}") from exc


def dataset_task(dataset) -> str:
    """The task of a dataset's env spec (``kwargs["task"]``), its id and entry point checked
    (:func:`agents.data.datasets.dataset_env_id`), else ``ValueError``."""
    from agents.data.datasets import dataset_env_id

    spec = dataset.env_spec
    if spec is not None:
        dataset_env_id(dataset)
    task = None if spec is None else (spec.kwargs or {}).get("task")
    if task not in envs.TASK_ENV_IDS:
        raise ValueError(f"dataset {dataset.id}: its env spec names no registered task "
                         f"({None if spec is None else spec.id})")
    return task


def demonstrations_from_dataset(dataset, env: gym.Env, gamma: float = 0.99) -> Demonstrations:
    """A Minari dataset (``parkour-dataset``'s) as :class:`Demonstrations` for ``env``.

    The dataset's actions are in its raw env's action space (``dataset.recover_environment()``);
    each is turned into the input values it applied at the state before its impact (the
    recorded ``info["state"]``, else the observation's float32 state) by that env's layout,
    and those into ``env``'s action (:func:`agents.common.envs.action_from_inputs`): the labels are in
    ``env``'s convention whatever the dataset env's action mode.

    Args:
        dataset: a ``MinariDataset`` or its id.
        env: the env the clone acts in, e.g. ``envs.make_env(task)``: the dataset's task, the
            same observations and the same action inputs.
        gamma: discount of the returns-to-go (of the dataset's rewards).

    Raises:
        ValueError: if the dataset does not fit ``env``.
    """
    dataset = load_dataset(dataset)
    task = dataset_task(dataset)
    base = env.unwrapped
    if task != base.task.name:
        raise ValueError(f"dataset {dataset.id} is of task {task}, the env's is {base.task.name}")
    if dataset.observation_space.shape != env.observation_space.shape:
        raise ValueError(f"dataset {dataset.id} has observations of shape "
                         f"{dataset.observation_space.shape}, the env {env.observation_space.shape}")
    from agents.data.datasets import recovered_env

    source_env = recovered_env(dataset)
    source = source_env.unwrapped
    if tuple(source.layout.inputs) != tuple(base.layout.inputs):
        raise ValueError(f"dataset {dataset.id}'s actions set the inputs {source.layout.inputs}, the "
                         f"env's set {base.layout.inputs}")
    n = base.task.system.state_dim
    observations, actions, returns, costs = [], [], [], []
    for episode in dataset.iterate_episodes():
        states = episode.infos.get("state") if episode.infos else None
        states = np.asarray(episode.observations[:, :n] if states is None else states, dtype=float)
        for t, raw_action in enumerate(episode.actions):
            x = states[t].tolist()
            values = source.inputs_from_action(raw_action, x)
            actions.append(envs.action_from_inputs(env, values, x))
        observations.append(np.asarray(episode.observations[:-1], np.float32))
        to_go, episode_returns = 0.0, []
        for reward in reversed(episode.rewards.tolist()):
            to_go = reward + gamma * to_go
            episode_returns.append(to_go)
        returns.extend(reversed(episode_returns))
        costs.append(-float(np.sum(episode.rewards)))
    source_env.close()
    return Demonstrations(np.concatenate(observations), np.array(actions, np.float32),
                          np.array(returns), costs)


def bc_from_dataset(
    dataset,
    env: gym.Env | None = None,
    seed: int = 0,
    model: PPO | None = None,
    ppo_kwargs: dict | None = None,
    history: list | None = None,
    verbose: int = 1,
    **fit_kwargs,
) -> PPO:
    """Behaviour cloning from a Minari dataset: regress a PPO actor on its actions.

    The data of :func:`demonstrations_from_dataset` replace the expert's rollouts of
    :func:`behaviour_cloning`; the fit is :func:`fit_policy` (the critic on the dataset's
    discounted returns-to-go).

    Args:
        dataset: a ``MinariDataset`` or its id (e.g. ``parkour-dataset``'s
            ``parkourbot/climb/mpc-v0``).
        env: the env the clone acts in (default ``envs.make_env(task)`` of the dataset's task).
        seed: seeds a new PPO model and the minibatches.
        model: a PPO model to train further (default: :func:`make_learner`).
        ppo_kwargs: keywords of a new PPO model.
        history: if given, one record is appended as :func:`dagger`'s (``rollout_cost`` the
            dataset's mean J).
        verbose: 1 prints one line.
        **fit_kwargs: keywords of :func:`fit_policy`.

    Returns:
        The trained PPO model.
    """
    dataset = load_dataset(dataset)
    env = envs.make_env(dataset_task(dataset)) if env is None else env
    model = make_learner(env, seed, ppo_kwargs) if model is None else model
    fit_kwargs.setdefault("seed", seed)
    start = time.perf_counter()
    data = demonstrations_from_dataset(dataset, env, gamma=model.gamma)
    record = _fit_round(model, env, data, 0, float(np.mean(data.episode_costs)), start, history,
                        fit_kwargs)
    mse = record["mse"]
    if verbose:
        print(f"[imitation] dataset {dataset.id}: {record['samples']} samples, mse {mse:.3g}, "
              f"dataset J {record['rollout_cost']:.3g}, nominal J {record['nominal_cost']:.3g} "
              f"({record['seconds']:.1f} s)", flush=True)
    return model


# -- CLI -----------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    """``parkour-imitate``: clone the receding-horizon planner into a PPO policy; one run folder.

    With ``--dataset ID`` (``--algo bc``), the clone learns the actions of that Minari dataset
    (``parkour-dataset``'s; :func:`bc_from_dataset`) instead of flying the expert; ``--task``
    defaults to the dataset's, and ``--episodes`` and ``--start-noise`` are not used.

    The PPO model is built with the project's PPO hyperparameters
    (``agents/hyperparams/ppo.yml`` for the task), so ``parkour-train``-style PPO can continue
    from it.
    """
    parser = ArgumentParser(prog="parkour-imitate", description=main.__doc__)
    parser.add_import_option()
    parser.add_argument("--task", type=task_id, default=None, metavar="TASK",
                        help=f"{tasks_help()}; default: the --dataset's, else bounce")
    parser.add_argument("--algo", choices=("bc", "dagger"), default="bc",
                        help="behaviour cloning of the expert's episodes, or DAgger")
    parser.add_argument("--episodes", type=int, default=40, help="expert-labelled episodes in all")
    parser.add_argument("--iterations", type=int, default=4, help="DAgger rounds")
    parser.add_argument("--beta", type=float, default=0.5, help="DAgger mixture decay")
    parser.add_argument("--start-noise", type=float, default=DEFAULT_START_NOISE,
                        help="standard deviation of the start states' noise of the expert's episodes")
    parser.add_argument("--gradient-steps", type=int, default=2000, help="per training round")
    parser.add_argument("--huber-delta", type=float, default=DEFAULT_HUBER_DELTA,
                        help="width of the actor's Huber loss, action units (0: squared error)")
    parser.add_argument("--log-std", type=float, default=None,
                        help="log std of the saved policy's Gaussian, for PPO to start exploring "
                             "from (default: the PPO file's log_std_init)")
    parser.add_argument("--dataset", default=None,
                        help="Minari dataset id to clone (bc only), e.g. parkourbot/climb/mpc-v0")
    parser.add_argument("--seed", type=int, default=0, help="seed of the episodes and the policy")
    parser.add_argument("--out", required=True, help="run folder to create")
    parser.add_force_option()
    args = parser.parse_args(argv)
    n_iterations = 1 if args.algo == "bc" else args.iterations
    finite = math.isfinite
    for name, ok in (("--episodes must be >= 1", args.episodes >= 1),
                     ("--iterations must be >= 1", n_iterations >= 1),
                     (f"--episodes ({args.episodes}) must be at least --iterations "
                      f"({n_iterations})", args.episodes >= n_iterations),
                     ("--beta must be in [0, 1]", 0.0 <= args.beta <= 1.0),
                     (f"--start-noise must be finite and >= 0, got {args.start_noise}",
                      finite(args.start_noise) and args.start_noise >= 0.0),
                     ("--gradient-steps must be >= 1", args.gradient_steps >= 1),
                     (f"--huber-delta must be finite and >= 0, got {args.huber_delta}",
                      finite(args.huber_delta) and args.huber_delta >= 0.0),
                     (f"--log-std must be finite, got {args.log_std}",
                      args.log_std is None or finite(args.log_std)),
                     (f"--seed must be >= 0, got {args.seed}", args.seed >= 0)):
        if not ok:
            parser.error(name)
    try:
        if args.dataset is not None:  # (the dataset is an input: --force never deletes it)
            from agents.data.datasets import dataset_path

            check_output(args.out, args.force, inputs=[dataset_path(args.dataset)])
        else:
            check_output(args.out, args.force)
    except FileExistsError as exc:
        fail("parkour-imitate", str(exc))
    dataset = None
    if args.dataset is not None:
        if args.algo != "bc":
            parser.error("--dataset trains --algo bc only (DAgger needs the expert online)")
        try:
            dataset = load_dataset(args.dataset)
            task = dataset_task(dataset)
        except ValueError as exc:
            parser.error(str(exc))
        if args.task not in (None, task):
            parser.error(f"--task {args.task} but dataset {args.dataset} is of task {task}")
        args.task = task
    args.task = args.task or "bounce"
    set_torch_threads()
    with folder_lock(args.out, "parkour-imitate"):
        try:
            folder = run_folder.new_run_folder(args.out, force=args.force)
        except (ValueError, FileExistsError) as exc:
            fail("parkour-imitate", str(exc))
        try:
            return _imitate(args, folder, dataset, n_iterations)
        except BaseException:  # nothing was saved (an error, a signal): leave no half-made run
            shutil.rmtree(folder, ignore_errors=True)
            raise


def _imitate(args, folder, dataset, n_iterations: int) -> int:
    """:func:`main`'s work, into the run folder ``folder`` (made and locked)."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv

    env = envs.make_env(args.task, seed=args.seed)
    expert = PlannerPolicy(env, "receding_horizon")
    ppo_hyperparams = load_hyperparams("ppo", args.task)
    # the PPO model as parkour-train builds it (n_envs training envs), ready for model.learn
    n_envs = int(ppo_hyperparams.get("n_envs", 1))
    learner_env = DummyVecEnv([functools.partial(envs.make_env, args.task) for _ in range(n_envs)])
    model = make_learner(learner_env, args.seed,
                         sb3_kwargs("ppo", ppo_hyperparams, env.action_space.shape))
    history: list[dict] = []
    start = time.perf_counter()
    fit_kwargs = {"gradient_steps": args.gradient_steps, "huber_delta": args.huber_delta or None,
                  "return_scale": reward_scale(ppo_hyperparams)}
    if dataset is None:
        model = dagger(env, expert, args.episodes, seed=args.seed, n_iterations=n_iterations,
                       beta=args.beta, start_noise=args.start_noise, model=model, history=history,
                       **fit_kwargs)
    else:
        model = bc_from_dataset(dataset, env, seed=args.seed, model=model, history=history,
                                **fit_kwargs)
    wall_time = time.perf_counter() - start
    if args.log_std is not None:
        with torch.no_grad():
            model.policy.log_std.fill_(args.log_std)
    expert_cost = _nominal_episode(env, PlannerPolicy(env, "receding_horizon"))["cost"]
    samples = history[-1]["samples"]
    config = {
        "task": args.task, "algo": args.algo, "seed": args.seed,
        "env_kwargs": envs.resolve_env_kwargs(args.task), "hyperparameters": ppo_hyperparams,
        "imitation": {
            "expert": "mpc" if dataset is None else f"dataset {dataset.id}",
            "dataset": None if dataset is None else dataset.id,
            "episodes": args.episodes if dataset is None else dataset.total_episodes,
            "iterations": n_iterations,
            "beta": args.beta, "start_noise": args.start_noise,
            "gradient_steps": args.gradient_steps, "huber_delta": args.huber_delta,
            "log_std": float(model.policy.log_std.detach().mean()),
        },
        "timesteps": 0, "n_envs": n_envs,
    }
    summary = {
        "task": args.task, "algo": args.algo, "seed": args.seed, "env_steps": samples,
        "wall_time": wall_time, "final_eval_cost": history[-1]["nominal_cost"],
        "expert_nominal_cost": expert_cost, "rounds": history,
    }
    evaluations = {
        "timesteps": np.array([r["samples"] for r in history]),
        "results": np.array([[-r["nominal_cost"]] for r in history]),
        "ep_lengths": np.array([[r["nominal_impacts"]] for r in history]),
    }
    models.save_run(folder, model, config, summary, evaluations)
    print(f"{args.algo} on {args.task}: nominal J {history[-1]['nominal_cost']:.4g} "
          f"({'expert' if dataset is None else 'mpc'} {expert_cost:.4g}) from {samples} labelled "
          f"impacts in {wall_time:.1f} s; "
          f"saved {folder}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
