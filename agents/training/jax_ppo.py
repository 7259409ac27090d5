"""PPO in JAX, the environment and the agent in one ``jit``, vectorized over seeds with ``vmap``.

``parkour-train --backend jax --seeds 0-31`` trains one PPO agent per seed at once on the
functional twin of the task's environment (:mod:`parkour_gym.jax`), in PureJaxRL's single-file
design: the rollout of ``n_envs`` environments for ``n_steps`` impacts, the generalized
advantage estimate and ``n_epochs`` of minibatch updates are one function of a seed's state,
``jax.lax.scan`` runs the updates and ``jax.vmap`` runs the seeds side by side.

The algorithm is stable-baselines3's PPO as a hyperparameter file configures it: the file's
entry (:func:`agents.training.train.resolve`, RL Zoo's format) is read by SB3 itself (an SB3 ``PPO`` is
built from it on the Gymnasium env), and the JAX agent takes every setting from that model, so
the two read a file the same way: the MlpPolicy's separate policy and value networks
(``net_arch``, ``activation_fn``, orthogonal initialization with SB3's gains, a
state-independent ``log_std`` from ``log_std_init``), Adam with ``eps = 1e-5`` and the learning
rate and clip range schedules sampled where SB3 samples them (``1 - env steps / total`` after
each rollout), per-minibatch advantage normalization, the clipped surrogate, the unclipped value
loss, the entropy bonus, global gradient-norm clipping, and actions sampled unbounded and
clipped to the action space before the step. ``--hyperparams`` overrides work as for SB3. What
the JAX agent does not do is refused in one line before any work (``use_sde``, ``target_kl``,
``clip_range_vf``, a buffer that ``batch_size`` does not divide, ...).

The environment is the training env of the SB3 run: the version's keywords, the file's
``env_kwargs`` and action mode (``AgentActions``: actions in ``[-1, 1]`` rescaled onto the
mode's range) and ``ScaleReward`` (training rewards times the scale), in float64
(``jax_enable_x64``); the networks are float32, as SB3's.

Each seed's run folder is an SB3 run folder: the trained weights are loaded into that SB3 model
and saved by :func:`agents.common.models.save_run` (``model.zip`` read without unpickling), the final
evaluation is SB3's ``evaluate_policy`` on the Gymnasium evaluation env (the same
``final_eval_cost`` as an SB3 run's), and ``learning_curve.npz`` holds the mean training episode
return (unscaled) after each update. So ``parkour-eval`` and ``parkour-compare`` read them as SB3
runs. Why not rejax (the pure-JAX RL library): its environments are gymnax's, and gymnax pins
``gymnasium < 1.4``, so the ``jax`` extra would downgrade a core dependency.
"""

from __future__ import annotations

import contextlib
import math
import re
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: The SB3 PPO settings the JAX agent mirrors, and the values it needs of the others.
REFUSED = {"use_sde": False, "target_kl": None, "clip_range_vf": None, "sde_sample_freq": -1}

#: The activations the JAX networks have, by SB3's ``activation_fn`` class name.
ACTIVATIONS = {"Tanh": "tanh", "ReLU": "relu", "ELU": "elu", "LeakyReLU": "leaky_relu"}

LEARNING_CURVE_FILE = "learning_curve.npz"


#: The most seeds one ``--seeds`` takes, all its ranges and lists together.
MAX_SEEDS = 4096


def parse_seeds(values: list[str]) -> list[int]:
    """``["0-31"]`` or ``["0", "1", "2"]`` (or ``"0,1,2"``) as a sorted list of distinct seeds.

    Raises:
        ValueError: one line naming the entry that is not a seed or a range, or the number of
            distinct seeds over all entries when it is above :data:`MAX_SEEDS` (counted from the
            ranges, before any list is made).
    """
    ranges: list[tuple[int, int]] = []
    for value in values:
        for part in str(value).split(","):
            part = part.strip()
            match = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
            if not match:
                raise ValueError(f"--seeds: {part!r} is not a seed or a range such as 0-31")
            lo, hi = int(match[1]), int(match[2] if match[2] is not None else match[1])
            if hi < lo:
                raise ValueError(f"--seeds: the range {part!r} is empty (write low-high)")
            ranges.append((lo, hi))
    if not ranges:
        raise ValueError("--seeds: give at least one seed")
    total, end = 0, -1
    for lo, hi in sorted(ranges):  # distinct seeds: the ranges' union
        total += max(0, hi - max(lo, end + 1) + 1)
        end = max(end, hi)
    if total > MAX_SEEDS:
        raise ValueError(f"--seeds: {total} seeds in all; at most {MAX_SEEDS} at once (train the "
                         "rest in another run)")
    return sorted({seed for lo, hi in ranges for seed in range(lo, hi + 1)})


@dataclass(frozen=True)
class Settings:
    """The SB3 PPO's settings the JAX agent runs with (read from a built SB3 model)."""

    n_envs: int
    n_steps: int
    batch_size: int
    n_epochs: int
    gamma: float
    gae_lambda: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    normalize_advantage: bool
    pi: tuple[int, ...]
    vf: tuple[int, ...]
    activation: str
    log_std_init: float
    ortho_init: bool
    num_updates: int
    learning_rates: tuple[float, ...]
    clip_ranges: tuple[float, ...]
    action_low: tuple[float, ...]
    action_high: tuple[float, ...]
    reward_scale: float


def settings_of(model, timesteps: int, n_envs: int, reward_scale: float) -> Settings:
    """:class:`Settings` of an SB3 ``PPO`` ``model`` for ``timesteps`` env steps on ``n_envs``
    envs; ``ValueError`` (one line) for what the JAX agent does not do."""
    for name, wanted in REFUSED.items():
        value = getattr(model, name, wanted)
        if value != wanted and not (name == "clip_range_vf" and value is None):
            raise ValueError(f"--backend jax: PPO's {name} = {value!r} is not in the JAX agent "
                             f"(leave it at {wanted!r}, or train with --backend sb3)")
    policy = model.policy
    kw = model.policy_kwargs
    arch = kw.get("net_arch", dict(pi=[64, 64], vf=[64, 64]))
    if isinstance(arch, list):
        arch = dict(pi=arch, vf=arch)
    activation = policy.activation_fn.__name__
    if activation not in ACTIVATIONS:
        raise ValueError(f"--backend jax: activation_fn {activation} is not in the JAX agent; "
                         f"use one of {', '.join(ACTIVATIONS)}")
    if type(policy.features_extractor).__name__ != "FlattenExtractor":
        raise ValueError("--backend jax: only the MlpPolicy's flatten features extractor is in the "
                         "JAX agent")
    rollout = model.n_steps * n_envs
    if rollout % model.batch_size:
        raise ValueError(f"--backend jax: batch_size {model.batch_size} must divide n_steps x n_envs "
                         f"= {rollout} (SB3 takes a short last minibatch; the JAX agent does not)")
    updates = math.ceil(timesteps / rollout)
    progress = [1.0 - min((u + 1) * rollout, updates * rollout) / timesteps for u in range(updates)]
    space = model.action_space
    return Settings(
        n_envs=n_envs, n_steps=model.n_steps, batch_size=model.batch_size,
        n_epochs=model.n_epochs, gamma=float(model.gamma), gae_lambda=float(model.gae_lambda),
        ent_coef=float(model.ent_coef), vf_coef=float(model.vf_coef),
        max_grad_norm=float(model.max_grad_norm),
        normalize_advantage=bool(model.normalize_advantage),
        pi=tuple(arch["pi"]), vf=tuple(arch["vf"]), activation=ACTIVATIONS[activation],
        log_std_init=float(kw.get("log_std_init", 0.0)), ortho_init=bool(kw.get("ortho_init", True)),
        num_updates=updates,
        learning_rates=tuple(float(model.lr_schedule(p)) for p in progress),
        clip_ranges=tuple(float(model.clip_range(p)) for p in progress),
        action_low=tuple(float(v) for v in space.low), action_high=tuple(float(v) for v in space.high),
        reward_scale=float(reward_scale))


# -- the networks ---------------------------------------------------------------------------


def init_params(key, settings: Settings, obs_dim: int, act_dim: int) -> dict:
    """The MlpPolicy's weights, float32, ``W`` shaped ``(in, out)``: orthogonal with SB3's gains
    (``sqrt 2`` hidden, 0.01 the action head, 1 the value head), zero biases (or PyTorch's
    default initialization without ``ortho_init``).

    Called on the host, once per seed, not under ``jit``/``vmap``: the orthogonal factor is
    numpy's QR of JAX's normal draw (the distribution of ``jax.nn.initializers.orthogonal``).
    A QR batched over seeds is LAPACK called through XLA's CPU thread pool, and each such call
    waits on that pool for its own batch: with two cores, two of them in flight at once hold
    both threads and wait forever (found with gdb in a hung ``parkour-train --backend jax``)."""
    import jax
    import jax.numpy as jnp

    def orthogonal(key, n_in, n_out, gain):
        rows, cols = max(n_in, n_out), min(n_in, n_out)
        q, r = np.linalg.qr(np.asarray(jax.random.normal(key, (rows, cols), jnp.float32),
                                       np.float64))
        q = q * np.sign(np.diag(r))
        return jnp.asarray(gain * (q if n_in >= n_out else q.T), jnp.float32)

    def layer(key, n_in, n_out, gain):
        if settings.ortho_init:
            return {"w": orthogonal(key, n_in, n_out, gain), "b": jnp.zeros(n_out, jnp.float32)}
        k1, k2 = jax.random.split(key)
        bound = 1.0 / math.sqrt(n_in)
        return {"w": jax.random.uniform(k1, (n_in, n_out), jnp.float32, -bound, bound),
                "b": jax.random.uniform(k2, (n_out,), jnp.float32, -bound, bound)}

    def mlp(key, sizes):
        keys = jax.random.split(key, max(len(sizes), 1))
        dims = (obs_dim, *sizes)
        return [layer(keys[i], dims[i], dims[i + 1], math.sqrt(2)) for i in range(len(sizes))]

    k_pi, k_vf, k_a, k_v = jax.random.split(key, 4)
    last_pi = settings.pi[-1] if settings.pi else obs_dim
    last_vf = settings.vf[-1] if settings.vf else obs_dim
    return {"pi": mlp(k_pi, settings.pi), "vf": mlp(k_vf, settings.vf),
            "action": layer(k_a, last_pi, act_dim, 0.01), "value": layer(k_v, last_vf, 1, 1.0),
            "log_std": jnp.full(act_dim, settings.log_std_init, jnp.float32)}


def _forward(params: dict, obs, activation: str):
    """``(mean, value)`` of float32 observations ``(..., obs_dim)``."""
    import jax
    import jax.numpy as jnp

    act = getattr(jax.nn, activation) if activation != "tanh" else jnp.tanh
    h = obs
    for lay in params["pi"]:
        h = act(h @ lay["w"] + lay["b"])
    mean = h @ params["action"]["w"] + params["action"]["b"]
    h = obs
    for lay in params["vf"]:
        h = act(h @ lay["w"] + lay["b"])
    value = (h @ params["value"]["w"] + params["value"]["b"])[..., 0]
    return mean, value


def _log_prob(mean, log_std, action):
    import jax.numpy as jnp

    z = (action - mean) / jnp.exp(log_std)
    return jnp.sum(-0.5 * z * z - log_std - 0.5 * math.log(2 * math.pi), axis=-1)


def to_sb3_state_dict(params: dict) -> dict[str, np.ndarray]:
    """The JAX weights under the names of SB3's ``ActorCriticPolicy.state_dict()`` (``weight``
    shaped ``(out, in)``, as ``torch.nn.Linear`` holds it)."""
    out = {"log_std": np.asarray(params["log_std"])}
    for net in ("pi", "vf"):
        name = "policy_net" if net == "pi" else "value_net"
        for i, lay in enumerate(params[net]):
            out[f"mlp_extractor.{name}.{2 * i}.weight"] = np.asarray(lay["w"]).T
            out[f"mlp_extractor.{name}.{2 * i}.bias"] = np.asarray(lay["b"])
    for head, name in (("action", "action_net"), ("value", "value_net")):
        out[f"{name}.weight"] = np.asarray(params[head]["w"]).T
        out[f"{name}.bias"] = np.asarray(params[head]["b"])
    return out


# -- training -------------------------------------------------------------------------------


def make_trainer(env, env_params, settings: Settings):
    """``(init(key, params) -> carry, run(carry, lrs, clips) -> (carry, curve))`` of one seed,
    for ``jax.vmap`` over seeds (``params`` from :func:`init_params`, on the host): ``run`` does
    ``len(lrs)`` updates (``lax.scan``) and returns the mean unscaled return of the training
    episodes that ended in each (NaN where none did)."""
    import jax
    import jax.numpy as jnp
    import optax

    s = settings
    low, high = jnp.asarray(s.action_low), jnp.asarray(s.action_high)
    # AgentActions: the policy acts in [-1, 1], rescaled onto the env's action range.
    env_low = jnp.asarray(env.action_space.low, jnp.float64)
    env_high = jnp.asarray(env.action_space.high, jnp.float64)
    optimizer = optax.chain(optax.clip_by_global_norm(s.max_grad_norm),
                            optax.inject_hyperparams(optax.adam)(learning_rate=1.0, eps=1e-5))
    reset = jax.vmap(env.reset, in_axes=(0, None))
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    minibatches = s.n_steps * s.n_envs // s.batch_size

    def init(key, params):
        _, k_env, key = jax.random.split(key, 3)
        obs, state = reset(jax.random.split(k_env, s.n_envs), env_params)
        zeros = jnp.zeros(s.n_envs)
        return (params, optimizer.init(params), state, obs, key, zeros)

    def env_action(a):
        a = jnp.clip(a, low, high).astype(jnp.float64)
        return env_low + (env_high - env_low) * ((a - low) / (high - low))

    def rollout_step(carry, _):
        params, state, obs, key, running = carry
        key, k_act, k_env = jax.random.split(key, 3)
        mean, value = _forward(params, obs, s.activation)
        action = mean + jnp.exp(params["log_std"]) * jax.random.normal(k_act, mean.shape)
        logp = _log_prob(mean, params["log_std"], action)
        obs2, state2, reward, done, _ = step(jax.random.split(k_env, s.n_envs), state,
                                             env_action(action), env_params)
        running = running + reward
        finished = jnp.where(done, running, jnp.nan)
        running = jnp.where(done, 0.0, running)
        record = (obs, action, logp, (s.reward_scale * reward).astype(jnp.float32), value, done,
                  finished)
        return (params, state2, obs2, key, running), record

    def loss_fn(params, batch, clip):
        obs, action, old_logp, adv, ret = batch
        mean, value = _forward(params, obs, s.activation)
        logp = _log_prob(mean, params["log_std"], action)
        if s.normalize_advantage:
            adv = (adv - adv.mean()) / (adv.std(ddof=1) + 1e-8)
        ratio = jnp.exp(logp - old_logp)
        surrogate = jnp.minimum(adv * ratio, adv * jnp.clip(ratio, 1 - clip, 1 + clip))
        entropy = jnp.sum(0.5 + 0.5 * math.log(2 * math.pi) + params["log_std"])
        return (-surrogate.mean() - s.ent_coef * entropy
                + s.vf_coef * jnp.mean((ret - value) ** 2))

    grad_fn = jax.grad(loss_fn)

    def update(carry, schedule):
        lr, clip = schedule
        params, opt_state, state, obs, key, running = carry
        (params, state, obs, key, running), traj = jax.lax.scan(
            rollout_step, (params, state, obs, key, running), None, s.n_steps)
        t_obs, t_act, t_logp, t_rew, t_val, t_done, finished = traj
        _, last_value = _forward(params, obs, s.activation)

        def gae(carry, x):
            next_adv, next_value = carry
            reward, value, done = x
            live = 1.0 - done.astype(jnp.float32)
            delta = reward + s.gamma * next_value * live - value
            adv = delta + s.gamma * s.gae_lambda * live * next_adv
            return (adv, value), adv

        _, advantages = jax.lax.scan(gae, (jnp.zeros(s.n_envs), last_value),
                                     (t_rew, t_val, t_done), reverse=True)
        returns = advantages + t_val
        flat = jax.tree.map(lambda a: a.reshape(s.n_steps * s.n_envs, *a.shape[2:]),
                            (t_obs, t_act, t_logp, advantages, returns))
        clipping, adam = opt_state
        opt_state = (clipping, adam._replace(hyperparams={**adam.hyperparams, "learning_rate": lr}))

        def epoch(carry, _):
            params, opt_state, key = carry
            key, k_perm = jax.random.split(key)
            order = jax.random.permutation(k_perm, s.n_steps * s.n_envs)
            batches = jax.tree.map(
                lambda a: a[order].reshape(minibatches, s.batch_size, *a.shape[1:]), flat)

            def minibatch(carry, batch):
                params, opt_state = carry
                grads = grad_fn(params, batch, clip)
                updates, opt_state = optimizer.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), None

            (params, opt_state), _ = jax.lax.scan(minibatch, (params, opt_state), batches)
            return (params, opt_state, key), None

        (params, opt_state, key), _ = jax.lax.scan(epoch, (params, opt_state, key), None,
                                                   s.n_epochs)
        count = jnp.sum(~jnp.isnan(finished))
        mean_return = jnp.where(count > 0, jnp.nansum(finished) / jnp.maximum(count, 1), jnp.nan)
        return (params, opt_state, state, obs, key, running), mean_return

    def run(carry, lrs, clips):
        return jax.lax.scan(update, carry, (lrs, clips))

    return init, run


#: A seed folder's training state: every array of the seed's carry (its weights, Adam's state,
#: its envs' states and observations, its random key) and its ``env_steps``; ``--resume`` goes on
#: from it.
STATE_FILE = "jax_state.npz"


class _Log:
    """Progress lines on ``stream`` and in ``<out>/train.log``: the lines said before the folder
    is made go into the log when it is opened. A log that cannot be written (a full disk) is said
    once on ``stream``; the lines then go on there only."""

    def __init__(self, stream):
        self.stream, self.file, self.early = stream, None, []

    def open(self, path: Path) -> None:
        self.file, early, self.early = path.open("a"), self.early, None
        for text in early:
            self._write(text)

    def __call__(self, text: str) -> None:
        print(text, file=self.stream, flush=True)
        if self.early is not None:
            self.early.append(text)
        self._write(text)

    def _write(self, text: str) -> None:
        if self.file is None:
            return
        try:
            print(text, file=self.file, flush=True)
        except OSError as exc:
            print(f"parkour-train: cannot write {self.file.name} ({exc.strerror or exc}); the "
                  "progress lines go on here only", file=self.stream, flush=True)
            self.close()

    def close(self) -> None:
        file, self.file = self.file, None
        if file is not None:
            with contextlib.suppress(OSError):
                file.close()


def is_seeds_folder(path) -> bool:
    """Whether ``path`` is the ``--out`` of a ``--seeds`` training (its marker's kind, ``seeds``):
    what ``parkour-train --resume`` continues with :func:`train_seeds`."""
    from parkour_gym.files import read_marker

    marker = read_marker(path) if Path(path).is_dir() else None
    return marker is not None and marker.get("kind") == "seeds"


def train_seeds(config, seeds: list[int] | None, log=None) -> list[Path]:
    """Train PPO with the JAX backend for every seed of ``seeds`` at once; one run folder per
    seed, ``<out>/seed-<s>``. ``config`` is an :class:`agents.training.train.TrainConfig` (its ``seed``
    ignored); progress goes to ``log`` (a text stream; stderr by default) and to
    ``<out>/train.log``: the settings resolved, the compilation, the env steps after each chunk
    of updates, each seed saved. With ``config.resume`` (a folder this function wrote; ``seeds``
    unused) every seed goes on from its saved state to ``config.timesteps`` (default: its own).

    ``<out>`` is locked while it is written (:func:`parkour_gym.files.folder_lock`), and each
    seed folder while it is saved; a seed folder is reported saved only once it is checked whole.

    The updates run in chunks (a twentieth of them each, one compiled ``scan``): SIGINT or
    SIGTERM (:func:`agents.common.stopping.stop_on_signals`) stops the training at the end of
    the chunk under way; every seed is then saved with status ``interrupted`` and its training
    state (:data:`STATE_FILE`), and ``parkour-train --resume <out>`` continues them. A signal
    while the seeds are saved lets the save finish.

    Raises:
        ValueError: one line, for a setting the JAX agent does not take, before any work, or a
            seed folder that was not saved whole.
        parkour_gym.files.FolderLockedError: another process writes ``<out>`` (naming its pid).
        agents.training.train.TrainingInterrupted: after a signal, the seeds saved.
        agents.common.stopping.Stopped: after a signal before anything was trained.
        parkour_gym.files.DiskFullError: the disk filled while the seeds were saved: the message
            says which seed folders are whole and which were removed or left unsaved.
    """
    from agents.common.stopping import Stopped, stop_on_signals
    from agents.training.train import TrainingInterrupted

    if config.algo != "ppo":
        raise ValueError(f"--backend jax trains ppo; got --algo {config.algo}")
    for name, value, default in (("--warm-start", config.warm_start, None),
                                 ("--vec-env", config.vec_env, "dummy"),
                                 ("--tensorboard", config.tensorboard, False)):
        if value != default:
            raise ValueError(f"--backend jax does not take {name}")
    say = _Log(log or sys.stderr)
    run: dict = {"saved": None, "finished": False}
    try:
        with stop_on_signals(at_once=False):
            return _train_seeds(config, seeds, say, run)
    except Stopped as stop:
        if stop.__cause__ is not None:  # an error after the signal: the error is the news
            raise stop.__cause__ from None
        if run["finished"]:  # the signal came while the finished seeds were saved
            return run["folders"]
        if run["saved"] is None:
            raise
        raise TrainingInterrupted(
            run["out"], str(stop), run["saved"],
            saved=f"the training state of its {len(run['folders'])} seeds (status interrupted)",
        ) from None
    finally:
        say.close()


def _train_seeds(config, seeds, say: _Log, run: dict) -> list[Path]:
    """:func:`train_seeds`' work, inside its signal handling; ``run`` notes how far it got."""
    from agents.common.stopping import check_stop, stop_signal
    from agents.training.train import default_run_name, resolve
    from parkour_gym.files import check_output, folder_lock, new_folder

    with contextlib.ExitStack() as held:
        if config.resume is not None:
            out = Path(config.resume)
            held.enter_context(folder_lock(out, "parkour-train", create=False))
            say(f"parkour-train --backend jax: reading the seeds of {out}")
            resolved, previous, states = _saved_seeds(out, config.timesteps)
            seeds = [res["seed"] for res in resolved]
        else:
            # Bad input is one line before any other: the settings and the folder are checked
            # before the first progress line.
            first = resolve(_with_seed(config, seeds[0]))
            if len(seeds) > 1:  # the seeds differ in the seed only: resolve checks the largest
                resolve(_with_seed(config, seeds[-1]))
            resolved = [{**first, "seed": seed} for seed in seeds]
            previous, states = [{} for _ in seeds], None
            out = (Path(config.out) if config.out is not None
                   else Path("runs") / default_run_name(config.task, "ppo-jax", seeds[0]))
            check_output(out, config.force)
            _check_memory(first, len(seeds))
            say(f"parkour-train --backend jax: settings of {len(seeds)} seeds resolved; "
                f"writing {out}")
        folders = [out / f"seed-{seed}" for seed in seeds]
        first = resolved[0]
        check_stop()
        try:
            import jax
        except ImportError as exc:
            raise ValueError('--backend jax needs jax: pip install "parkour-gym[jax]"') from exc
        from parkour_gym.threads import use_jax_cpu_devices

        # One device per core, the seeds split among them (parkour_gym.threads says why).
        n_devices = min(use_jax_cpu_devices(), len(seeds))
        jax.config.update("jax_enable_x64", True)
        import parkour_gym.jax as pj

        say(f"  building the SB3 model of the file's entry and the JAX twin of {first['env_id']}")
        model, eval_env = _sb3_model(first)
        held.callback(eval_env.close)
        held.callback(model.get_env().close)
        settings = settings_of(model, first["timesteps"], first["n_envs"], first["reward_scale"])
        env, env_params = pj.func_env(first["env_id"], **first["env_kwargs"])
        rollout = settings.n_steps * settings.n_envs
        done = int(previous[0].get("env_steps", 0))
        begin = done // rollout
        if done % rollout or any(len(curve) != begin for _, curve in states or []):
            raise ValueError(f"--resume {out}: its seeds' {done} env steps are not whole updates of "
                             f"{rollout} env steps, or their learning curves do not have {begin} "
                             "points; they were not saved by this version: train again")
        if config.resume is None:
            held.enter_context(folder_lock(out, "parkour-train"))
            new_folder(out, config.force, kind="seeds")
        say.open(out / "train.log")
        run.update(out=out, folders=folders)
        say(f"parkour-train --backend jax: {len(seeds)} seeds of PPO on {first['env_id']}, "
            f"{settings.num_updates} updates of {settings.n_steps} x {settings.n_envs} env steps, "
            f"device {jax.devices()[0].platform} x {n_devices}")
        if begin:
            say(f"  resuming at update {begin}/{settings.num_updates} ({done} env steps per seed)")
        init, run_fn = make_trainer(env, env_params, settings)
        start = time.perf_counter()
        # The seeds as (device, seed on it): the last seed repeated to fill the last device.
        per_device = -(-len(seeds) // n_devices)
        padded = seeds + [seeds[-1]] * (n_devices * per_device - len(seeds))
        keys = jax.vmap(jax.random.PRNGKey)(np.asarray(padded, dtype=np.uint32))
        nets = [init_params(jax.random.split(key, 3)[0], settings, env.observation_space.shape[0],
                            env.action_space.shape[0]) for key in keys]

        def by_device(a):
            return a.reshape(n_devices, per_device, *a.shape[1:])

        def by_seed(a):
            return np.asarray(a).reshape(n_devices * per_device, *a.shape[2:])[:len(seeds)]

        devices = jax.devices()[:n_devices]
        carry = jax.pmap(jax.vmap(init), devices=devices)(
            by_device(keys), jax.tree.map(lambda *a: by_device(np.stack(a)), *nets))
        if states is not None:
            carry = _restored(carry, [leaves for leaves, _ in states], len(padded), by_device, out)
        runner = jax.pmap(jax.vmap(run_fn, in_axes=(0, None, None)), in_axes=(0, None, None),
                          devices=devices)
        lrs = np.asarray(settings.learning_rates, np.float32)
        clips = np.asarray(settings.clip_ranges, np.float32)
        chunk = max(1, settings.num_updates // 20)
        total = settings.num_updates * rollout
        say(f"  compiling the updates for {len(seeds)} seeds (the first chunk's time includes it); "
            f"then {-(-(settings.num_updates - begin) // chunk)} chunks of {chunk} updates, a stop "
            "(SIGINT, SIGTERM) honoured between chunks")
        curves = ([np.stack([curve for _, curve in states])] if states
                  else [np.zeros((len(seeds), 0))])
        update = begin
        while update < settings.num_updates and stop_signal() is None:
            end = min(update + chunk, settings.num_updates)
            carry, curve = runner(carry, lrs[update:end], clips[update:end])
            curves.append(by_seed(curve))
            update = end
            last = curves[-1][:, -1]
            latest = np.nanmedian(last) if np.isfinite(last).any() else math.nan
            say(f"  {update * rollout}/{total} env steps per seed, "
                f"{time.perf_counter() - start:.1f} s, median over seeds of the mean training "
                f"episode return {latest:.4g}")
        status = "complete" if update == settings.num_updates else "interrupted"
        wall = time.perf_counter() - start
        curves = np.concatenate(curves, axis=1)
        params = jax.tree.map(by_seed, carry[0])
        leaves = [by_seed(leaf) for leaf in jax.tree.leaves(carry)]
        env_steps = update * rollout
        if status == "interrupted":
            say(f"  {signal.Signals(stop_signal()).name}: stopping at {env_steps} env steps per "
                "seed")
        say(f"  saving {len(seeds)} seeds (status {status}"
            + (", a final evaluation each)" if status == "complete" else ")"))
        for i, (folder, res) in enumerate(zip(folders, resolved, strict=True)):
            one = jax.tree.map(lambda a, i=i: a[i], params)
            try:
                with folder_lock(folder, "parkour-train"):
                    cost = _save_seed(folder, res, one, [leaf[i] for leaf in leaves], curves[i],
                                      env_steps, previous[i].get("wall_time", 0.0) + wall,
                                      len(seeds), model, eval_env, status, previous[i])
                    _check_saved(folder, status, env_steps)
            except OSError as exc:
                _disk_full(exc, folders, i, fresh=config.resume is None)
            shown = "" if math.isnan(cost) else f", final evaluation cost {cost:.4g}"
            say(f"  saved {folder}: status {status} at {env_steps} env steps{shown}")
        run.update(saved=env_steps, finished=status == "complete")
        return folders


def _saved_seeds(out: Path, timesteps: int | None):
    """``(resolved, summaries, states)`` of the seed folders of ``out`` that ``--resume``
    continues: each seed's ``config.yaml`` (``timesteps`` replaced), ``summary.json`` and
    ``(arrays of its state, its learning curve)``.

    Raises:
        RunFolderError: one line naming the seed folder that cannot be continued and why.
    """
    from agents.common import run_folder
    from agents.training.train import _integer

    folders = sorted((p for p in out.iterdir() if re.fullmatch(r"seed-\d+", p.name) and p.is_dir()),
                     key=lambda p: int(p.name[5:]))
    if not folders:
        raise run_folder.RunFolderError(f"--resume {out}: it holds no seed folder (seed-<s>) to "
                                        "continue: nothing was saved; train again with --force")
    resolved, summaries, states = [], [], []
    for folder in folders:
        status = run_folder.run_status(folder)
        if status in ("complete", "interrupted", "checkpoint"):
            config = run_folder.read_config(folder)
            if config.get("backend") != "jax":
                raise run_folder.RunFolderError(
                    f"--resume {out}: its seeds were trained one by one by stable-baselines3; "
                    f"resume each seed folder (parkour-train --resume {folder})")
        if status not in ("complete", "interrupted") or not (folder / STATE_FILE).is_file():
            raise run_folder.RunFolderError(
                f"--resume {out}: {folder} holds no saved JAX training state (status "
                f"{status or 'none'}{'' if (folder / STATE_FILE).is_file() else ', no ' + STATE_FILE}); "
                "move it away to continue the others")
        summary = run_folder.read_summary(folder)
        try:
            with np.load(folder / STATE_FILE, allow_pickle=False) as data:
                arrays = {key: data[key] for key in data.files}
            with np.load(folder / LEARNING_CURVE_FILE, allow_pickle=False) as data:
                curve = data["mean_training_return"]
        except (OSError, ValueError, KeyError, EOFError) as exc:
            raise run_folder.RunFolderError(f"--resume {out}: {folder}: its state or learning curve "
                                            f"is not readable ({exc})") from None
        n = len(arrays) - 1
        if (arrays.get("env_steps", np.zeros(2)).shape != () or set(arrays) != {
                "env_steps", *(f"leaf_{j}" for j in range(n))} or curve.ndim != 1
                or int(arrays["env_steps"]) != summary.get("env_steps")):
            raise run_folder.RunFolderError(
                f"--resume {out}: {folder}/{STATE_FILE} does not match its summary.json (a save cut "
                "short); move the seed folder away to continue the others")
        resolved.append(config)
        summaries.append(summary)
        states.append(([arrays[f"leaf_{j}"] for j in range(n)], curve))
    same = [{k: v for k, v in res.items() if k not in ("seed", "model")} for res in resolved]
    steps = {summary["env_steps"] for summary in summaries}
    if any(s != same[0] for s in same) or len(steps) != 1:
        raise run_folder.RunFolderError(f"--resume {out}: its seed folders differ in their settings "
                                        "or env steps; they were not trained together")
    done = steps.pop()
    total = (resolved[0]["timesteps"] if timesteps is None
             else _integer("timesteps", timesteps, 1))
    if total <= done:
        statuses = ", ".join(sorted({s["status"] for s in summaries}))
        raise ValueError(f"--resume {out}: its seeds have {done} env steps already ({statuses}); "
                         "ask for more with --timesteps")
    resolved = [{**{k: v for k, v in res.items() if k != "model"}, "timesteps": total}
                for res in resolved]
    return resolved, summaries, states


def _restored(carry, states: list[list[np.ndarray]], n_padded: int, by_device, out: Path):
    """``carry`` (a fresh one, for its structure) with the saved seeds' arrays in place (the last
    seed repeated to fill the last device).

    Raises:
        RunFolderError: a saved state that is not of this carry's shapes.
    """
    import jax

    from agents.common import run_folder

    fresh, tree = jax.tree.flatten(carry)
    rows = [states[min(i, len(states) - 1)] for i in range(n_padded)]
    for leaves in states:
        if len(leaves) != len(fresh) or any(
                a.shape != f.shape[2:] or a.dtype != f.dtype for a, f in zip(leaves, fresh, strict=False)):
            raise run_folder.RunFolderError(f"--resume {out}: a seed's {STATE_FILE} does not fit the "
                                            "networks and envs of its config.yaml")
    return jax.tree.unflatten(tree, [by_device(np.stack([row[j] for row in rows]))
                                     for j in range(len(fresh))])


def _check_saved(folder: Path, status: str, env_steps: int) -> None:
    """Raise :class:`RunFolderError` unless ``folder`` holds a whole seed folder of ``status`` at
    ``env_steps`` (read back from the disk)."""
    from agents.common import run_folder

    needed = [run_folder.MODEL_FILE, run_folder.CONFIG_FILE, run_folder.SUMMARY_FILE,
              LEARNING_CURVE_FILE, STATE_FILE] + (
                  [run_folder.EVALUATIONS_FILE] if status == "complete" else [])
    missing = [name for name in needed if not (folder / name).is_file()]
    summary = {} if missing else run_folder.read_summary(folder)
    if missing or run_folder.run_status(folder) != status or summary.get("env_steps") != env_steps:
        what = (f"it lacks {', '.join(missing)}" if missing
                else f"its summary.json is not the one written (status {summary.get('status')}, "
                     f"{summary.get('env_steps')} env steps)")
        raise run_folder.RunFolderError(f"{folder} was not saved whole: {what}; did another "
                                        "process write it?")


def _disk_full(exc: OSError, folders: list[Path], i: int, fresh: bool) -> None:
    """Re-raise ``exc`` unless it is a full disk; else :class:`DiskFullError` saying which seed
    folders are whole, and the half-written ``folders[i]`` removed (a new one) or named."""
    import shutil

    from parkour_gym.files import DiskFullError, is_disk_full

    if not is_disk_full(exc):
        raise exc
    folder = folders[i]
    if fresh:
        shutil.rmtree(folder, ignore_errors=True)
    kept = (f"kept {i} whole seed folder{'s' if i != 1 else ''} ({_names(folders[:i])})" if i
            else "kept no seed folder")
    cut = (f"removed the half-written {folder.name}" if fresh
           else f"{folder.name} is half written (--resume refuses it)")
    rest = folders[i + 1:]
    lost = f"; {_names(rest)} not saved" if rest else ""
    raise DiskFullError(f"no space left on device while saving {folder}: {kept}; {cut}{lost}; "
                        "free space and train the rest again") from None


def _names(folders: list[Path]) -> str:
    names = [f.name for f in folders]
    return ", ".join(names) if len(names) <= 4 else f"{names[0]} ... {names[-1]} ({len(names)})"


def _with_seed(config, seed: int):
    import dataclasses

    return dataclasses.replace(config, seed=seed)


def _check_memory(resolved: dict, n_seeds: int) -> None:
    """Refuse in one line, before anything is built, a run whose SB3 model (the file's entry)
    and ``n_seeds`` seeds' rollouts and networks beside it would not fit in memory
    (:func:`agents.common.models.check_memory`, as the SB3 backend checks its one model)."""
    from agents.common import envs
    from agents.common.models import check_memory
    from agents.training.train import sb3_kwargs

    env = envs.make_env(resolved["task"], resolved["env_kwargs"])
    try:
        kwargs = sb3_kwargs("ppo", resolved["hyperparameters"], env.action_space.shape)
        check_memory("ppo", kwargs, env.observation_space, env.action_space, resolved["n_envs"],
                     copies=1 + n_seeds)
    finally:
        env.close()


def _sb3_model(resolved: dict):
    """An SB3 PPO built from the resolved entry on the Gymnasium training env (the file read
    as SB3 reads it), and the evaluation env."""
    import functools

    import stable_baselines3
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.common import envs
    from agents.training.train import make_vec_env, sb3_kwargs
    from parkour_gym.threads import set_torch_threads

    set_torch_threads()
    train_env = make_vec_env(resolved, None)
    kwargs = sb3_kwargs("ppo", resolved["hyperparameters"], train_env.action_space.shape)
    try:
        model = stable_baselines3.PPO(resolved["hyperparameters"].get("policy", "MlpPolicy"),
                                      train_env, seed=resolved["seed"], device="cpu", **kwargs)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"bad hyperparameters for ppo: {exc}") from exc
    eval_env = DummyVecEnv([functools.partial(
        envs.make_env, resolved["task"], resolved["eval_env_kwargs"], resolved["seed"] + 10_000)])
    return model, eval_env


def _save_seed(folder: Path, resolved: dict, params: dict, state: list[np.ndarray],
               curve: np.ndarray, env_steps: int, wall: float, n_seeds: int, model, eval_env,
               status: str, previous: dict) -> float:
    """One seed's run folder (made, or written over in place after ``--resume``): its weights in
    the SB3 model, its training state, the curve, and for a ``complete`` seed SB3's final
    evaluation; returns the final evaluation cost (NaN for an interrupted seed without one)."""
    import stable_baselines3
    import torch
    from stable_baselines3.common.evaluation import evaluate_policy

    from agents.common import models, run_folder
    from parkour_gym.files import atomic_path

    model.seed = resolved["seed"]  # the one SB3 model of the entry, each seed's weights in turn
    weights = {k: torch.as_tensor(np.array(v)) for k, v in to_sb3_state_dict(params).items()}
    model.policy.load_state_dict(weights, strict=True)
    model.num_timesteps = env_steps
    n_eval = resolved["n_eval_episodes"]
    history = (run_folder.load_evaluations(folder) if previous else None) or {
        "timesteps": np.zeros(0, int), "results": np.zeros((0, n_eval)),
        "ep_lengths": np.zeros((0, n_eval), int)}
    earlier = np.asarray(history["timesteps"]) < env_steps
    history = {key: np.asarray(value)[earlier] for key, value in history.items()}
    if not previous:
        folder = run_folder.new_run_folder(folder)
    if status == "complete":
        eval_env.seed(resolved["seed"] + 10_000)
        returns, lengths = evaluate_policy(model, eval_env, n_eval, deterministic=True,
                                           return_episode_rewards=True, warn=False)
        history = {"timesteps": np.append(history["timesteps"], env_steps),
                   "results": np.vstack([history["results"], [returns]]),
                   "ep_lengths": np.vstack([history["ep_lengths"], [lengths]])}
    cost = float(-np.mean(history["results"][-1])) if len(history["timesteps"]) else math.nan
    with atomic_path(folder / STATE_FILE) as tmp:
        np.savez(tmp, env_steps=np.int64(env_steps),
                 **{f"leaf_{j}": np.asarray(leaf) for j, leaf in enumerate(state)})
    with atomic_path(folder / LEARNING_CURVE_FILE) as tmp:
        np.savez(tmp, mean_training_return=curve)
    resumed = ([*previous.get("resumed", []), {"from_env_steps": int(previous["env_steps"])}]
               if previous else [])
    summary = {"task": resolved["task"], "algo": "ppo", "seed": int(resolved["seed"]),
               "env_steps": env_steps, "wall_time": wall, "final_eval_cost": cost,
               "n_envs": resolved["n_envs"], "sb3_version": stable_baselines3.__version__,
               "status": status, "backend": "jax", "seeds_trained_together": n_seeds,
               **({"resumed": resumed} if resumed else {})}
    models.save_run(folder, model, {**resolved, "backend": "jax"}, summary,
                    evaluations=history if len(history["timesteps"]) else None)
    return cost
