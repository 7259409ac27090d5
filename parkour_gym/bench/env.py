"""``parkour-bench-env``: the environments' speed next to Gymnasium's CartPole, with the aims.

Measured in one run on one machine:

* microseconds per ``step`` of ``ParkourBot-Bounce-v0`` and of ``CartPole-v1``, both made by
  ``gym.make`` (so both carry the same order-enforcing and passive-checker wrappers, and
  CartPole its ``TimeLimit``); each loop resets when an episode ends, so ParkourBot's figure
  includes a ``reset`` every 6 steps;
* env-steps per second of the native vector environments of both ParkourBot tasks and the
  juggler, and of CartPole's ``CartPoleVectorEnv``, all made by ``gym.make_vec(...,
  vectorization_mode="vector_entry_point")``, at several ``N``; each includes its autoresets
  (NEXT_STEP).

ParkourBot's actions are the paper's period-1 bounce (``pi/4`` at the right wall, ``3 pi/4``
at the left), so no bounce episode fails; the juggler's are a flat, still paddle; CartPole's
alternate 0 and 1. Each figure is the best of ``--repeats`` timed loops, ours and CartPole's
taking turns. numpy does no BLAS work here, so BLAS thread settings do not matter.

Aims (issue 11), each printed with MET or NOT MET: a single step at most 0.7 times
CartPole-v1's time, and every vector environment at least 1.5 times ``CartPoleVectorEnv``'s
steps per second at N = 1024 and 16384.

The recommended ``-v2`` (feasible actions, :mod:`parkour_gym.feasible`) beside ``-v1``, on
:data:`V2_ID` and its ``-v1``: the single step and the vector env at N = :data:`V2_VECTOR_N`,
with CartPole's in the same loops. Each episode applies the same :data:`V2_UNIT_ACTIONS` (one
per impact), and ``-v1`` the actions ``-v2`` mapped them to (its box's coordinates, float32),
so both fly the same impacts. Aims (issue 36): the ``-v2`` step at most :data:`V2_AIM` times
``-v1``'s time, and the ``-v2`` vector env at least ``1 /`` :data:`V2_AIM` times its steps per
second. These figures are the process's CPU time (``time.process_time``): every loop is one
thread, so on an idle machine that is its wall time, and on a shared one it leaves out the time
other processes took, which inflates the longer loop's best wall time more (the ratio's
``-v2``). ``--v2`` prints only this section.

``--startup`` prints instead what ``parkour-bench-startup`` prints (:mod:`parkour_gym.bench.startup`).
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable, Sequence

import gymnasium as gym
import numpy as np

import parkour_gym  # noqa: F401  (registers the environments)
from parkour_gym.bench import verdict
from parkour_gym.cli import ArgumentParser, console
from parkour_gym.tasks import older_versions_quiet

PARKOUR_ID = "ParkourBot-Bounce-v0"
CARTPOLE_ID = "CartPole-v1"
DEFAULT_N_ENVS = (1, 64, 1024, 16384)
#: The vector benchmark's ids, with the action each step applies (one per sub-environment).
VECTOR_IDS = ("ParkourBot-Bounce-v0", "ParkourBot-Climb-v0", "Juggler-v0")
#: The aims: single step time ours / CartPole's at most, and vector throughput ratio at least.
SINGLE_AIM = 0.7
VECTOR_AIM = 1.5
VECTOR_AIM_N = (1024, 16384)
#: At most this many vector steps per timed loop (small N would otherwise take long).
MAX_VECTOR_STEPS = 2000
#: The paper's period-1 bounce: right wall, left wall.
BOUNCE_ANGLES = (math.pi / 4, 3 * math.pi / 4)
#: The feasible-actions id measured against its -v1, the unit actions of its six impacts, the
#: vector env's N and the aim (time ratio -v2 / -v1 at most, issue 36).
V2_ID = "ParkourBot-Climb-v2"
V2_UNIT_ACTIONS = (0.3, -0.5, 0.7, -0.2, 0.0, 0.5)
V2_VECTOR_N = 1024
V2_AIM = 2.0


def best_times(loops: Sequence[Callable[[], None]], repeats: int,
               clock: Callable[[], float] = time.perf_counter) -> list[float]:
    """The least time (seconds, by ``clock``: wall time by default) of ``repeats`` calls of each
    loop.

    The loops take turns, so that a change of the machine's load during the run affects all
    of them alike.
    """
    best = [math.inf] * len(loops)
    for _ in range(repeats):
        for i, loop in enumerate(loops):
            start = clock()
            loop()
            best[i] = min(best[i], clock() - start)
    return best


def single_step_loop(env: gym.Env, actions: Sequence, steps: int) -> Callable[[], None]:
    """A loop of ``steps`` steps cycling through ``actions`` from each reset."""
    env.reset(seed=0)

    def loop():
        i = 0
        for _ in range(steps):
            _, _, terminated, truncated, _ = env.step(actions[i % len(actions)])
            i += 1
            if terminated or truncated:
                env.reset()
                i = 0

    return loop


def vector_step_loop(env: gym.vector.VectorEnv, actions: Sequence, steps: int) -> Callable[[], None]:
    """A loop of ``steps`` vector steps cycling through ``actions``."""
    env.reset(seed=0)

    def loop():
        for i in range(steps):
            env.step(actions[i % len(actions)])

    return loop


def bench_single(steps: int, repeats: int) -> tuple[float, float]:
    """Microseconds per step ``(ParkourBot, CartPole)`` through ``gym.make``."""
    parkour = gym.make(PARKOUR_ID)
    cartpole = gym.make(CARTPOLE_ID)
    parkour_actions = [np.array([a], dtype=np.float32) for a in BOUNCE_ANGLES * 3]
    cartpole_actions = [np.int64(0), np.int64(1)]
    t_parkour, t_cartpole = best_times([single_step_loop(parkour, parkour_actions, steps),
                                        single_step_loop(cartpole, cartpole_actions, steps)],
                                       repeats)
    return 1e6 * t_parkour / steps, 1e6 * t_cartpole / steps


def bench_vector(env_id: str, n: int, env_steps: int, repeats: int) -> tuple[float, float]:
    """Env-steps per second ``(env_id, CartPole)`` of the native vector envs at ``n``."""
    steps = min(max(21, env_steps // n), MAX_VECTOR_STEPS)
    ours = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    cartpole = gym.make_vec(CARTPOLE_ID, num_envs=n, vectorization_mode="vector_entry_point")
    if env_id.startswith("ParkourBot"):
        # Six impacts, then the autoreset step (its action is ignored).
        actions = [np.full((n, 1), a, dtype=np.float32) for a in BOUNCE_ANGLES * 3 + (0.0,)]
    else:
        actions = [np.zeros(ours.action_space.shape, dtype=np.float32)]
    cartpole_actions = [np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)]
    t_ours, t_cartpole = best_times([vector_step_loop(ours, actions, steps),
                                     vector_step_loop(cartpole, cartpole_actions, steps)], repeats)
    ours.close()
    cartpole.close()
    return n * steps / t_ours, n * steps / t_cartpole


#: (label, env id measured, its keywords, closed-form env id, aim): the guard-only and integrated
#: paths against the closed form of the same system (planners.bench.twins has the planner's).
TWIN_PAIRS = (
    ("juggler, guard only", "JugglerGuard-v1", {}, "Juggler-v1", 2.0),
    ("ParkourBot, guard only", "ParkourBotGuard-Bounce-v1", {}, "ParkourBot-Bounce-v1", 2.0),
    ("hopper, guard only", "Hopper-Stones-v1", {}, "HopperClosed-Stones-v1", 2.0),
    ("ParkourBot, integrated drag flight", "ParkourBot-Bounce-v1", {"drag": 0.05},
     "ParkourBot-Bounce-v1", None),
)


def v1_actions() -> list[np.ndarray]:
    """The actions of :data:`V2_ID`'s ``-v1`` that fly the impacts :data:`V2_UNIT_ACTIONS` fly in
    ``-v2`` (float32 ``(1,)`` each): the feasible map's values at each impact of one episode."""
    env = gym.make(V2_ID).unwrapped
    with older_versions_quiet():
        v1 = gym.make(v1_id()).unwrapped
    _, info = env.reset(seed=0)
    actions = []
    for a in V2_UNIT_ACTIONS:
        values = env.inputs_from_action([a], info["state"])
        actions.append(np.asarray(v1.action_from_inputs(values, info["state"]), dtype=np.float32))
        info = env.step(np.array([a], dtype=np.float32))[4]
    return actions


def v1_id() -> str:
    return V2_ID.removesuffix("-v2") + "-v1"


def bench_v2_single(steps: int, repeats: int) -> tuple[float, float, float]:
    """CPU microseconds per step ``(-v2, -v1, CartPole)`` through ``gym.make``."""
    with older_versions_quiet():
        envs = [gym.make(V2_ID), gym.make(v1_id()), gym.make(CARTPOLE_ID)]
    actions = [[np.array([a], dtype=np.float32) for a in V2_UNIT_ACTIONS], v1_actions(),
               [np.int64(0), np.int64(1)]]
    times = best_times([single_step_loop(env, acts, steps)
                        for env, acts in zip(envs, actions, strict=True)], repeats,
                       time.process_time)
    return tuple(1e6 * t / steps for t in times)


def bench_v2_vector(n: int, env_steps: int, repeats: int) -> tuple[float, float, float]:
    """Env-steps per CPU second ``(-v2, -v1, CartPole)`` of the native vector envs at ``n`` (each
    ParkourBot episode its six impacts, then the autoreset step)."""
    steps = min(max(21, env_steps // n), MAX_VECTOR_STEPS)
    with older_versions_quiet():
        envs = [gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
                for env_id in (V2_ID, v1_id(), CARTPOLE_ID)]
    units = [np.full((n, 1), a, dtype=np.float32) for a in V2_UNIT_ACTIONS + (0.0,)]
    layout = [np.tile(a, (n, 1)) for a in v1_actions()] + [np.zeros((n, 1), dtype=np.float32)]
    cartpole = [np.zeros(n, dtype=np.int64), np.ones(n, dtype=np.int64)]
    times = best_times([vector_step_loop(env, acts, steps)
                        for env, acts in zip(envs, (units, layout, cartpole), strict=True)], repeats,
                       time.process_time)
    for env in envs:
        env.close()
    return tuple(n * steps / t for t in times)


def print_v2(single_steps: int, env_steps: int, repeats: int) -> None:
    """The ``-v2`` section: single step and vector env beside ``-v1`` and CartPole, with the
    aims."""
    print("-v2 (feasible actions) against -v1 and CartPole, CPU time (issue 36's aims)")
    print(f"  {'':<22} {V2_ID:>20} {v1_id():>20} {CARTPOLE_ID:>12} {'-v2/-v1 time':>13}  aim")
    v2, v1, cartpole = bench_v2_single(single_steps, repeats)
    ratio = v2 / v1
    print(f"  {'single step, us':<22} {v2:>20.2f} {v1:>20.2f} {cartpole:>12.2f} {ratio:>12.2f}x"
          f"  <= {V2_AIM:g}: {verdict(ratio <= V2_AIM)}")
    v2, v1, cartpole = bench_v2_vector(V2_VECTOR_N, env_steps, repeats)
    ratio = v1 / v2
    label = f"vector N={V2_VECTOR_N}, steps/s"
    print(f"  {label:<22} {v2:>20.3g} {v1:>20.3g} {cartpole:>12.3g} {ratio:>12.2f}x"
          f"  <= {V2_AIM:g}: {verdict(ratio <= V2_AIM)}\n")


def bench_twins(n: int, env_steps: int, repeats: int) -> list[tuple]:
    """``(label, env id, steps/s, closed-form steps/s, aim)`` of :data:`TWIN_PAIRS` at ``n``
    sub-environments, the two vector envs taking turns (random actions in the box, fixed)."""
    import parkour_gym.systems.twins  # noqa: F401  (registers the twins' ids)

    steps = min(max(21, env_steps // n), MAX_VECTOR_STEPS)
    rows = []
    for label, env_id, kwargs, peer_id, aim in TWIN_PAIRS:
        envs = [gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs),
                gym.make_vec(peer_id, num_envs=n, vectorization_mode="vector_entry_point")]
        space = envs[0].action_space
        space.seed(0)
        actions = [space.sample() for _ in range(7)]
        times = best_times([vector_step_loop(env, actions, steps) for env in envs], repeats)
        rows.append((label, env_id, n * steps / times[0], n * steps / times[1], aim))
        for env in envs:
            env.close()
    return rows




@console
def main(argv: Sequence[str] | None = None) -> None:
    parser = ArgumentParser(prog="parkour-bench-env", description=__doc__.split("\n")[0])
    parser.add_import_option()
    parser.add_argument("--n-envs", type=int, nargs="+", default=list(DEFAULT_N_ENVS),
                        help="numbers of sub-environments of the vector benchmark")
    parser.add_argument("--repeats", type=int, default=5, help="timed loops per figure (best)")
    parser.add_argument("--single-steps", type=int, default=20000,
                        help="steps per timed loop of the single-env benchmark")
    parser.add_argument("--env-steps", type=int, default=200000,
                        help="env-steps (N x steps) per timed loop of the vector benchmark")
    parser.add_argument("--startup", action="store_true",
                        help="print instead what parkour-bench-startup prints (the start-up in "
                             "fresh processes)")
    parser.add_argument("--v2", action="store_true",
                        help="measure only the -v2 section (issue 36's aims: -v2 against -v1 and "
                             "CartPole, single step and vector env at N = 1024)")
    parser.add_argument("--jax", action="store_true",
                        help="the JAX twins instead: ParkourBot-Climb-v2's steps/s in a "
                             "PureJaxRL-style loop beside gymnax's Pendulum-v1 (if installed), "
                             "and every twin's compile seconds")
    parser.add_argument("--jax-envs", type=int, default=1024,
                        help="environments of the --jax loop and compilations")
    parser.add_argument("--jax-steps", type=int, default=1000, help="steps of the --jax loop")
    parser.add_argument("--jax-ids", nargs="+", metavar="ENV_ID",
                        help="compile only these twins with --jax (default: every shipped one)")
    parser.add_argument("--twins", action="store_true",
                        help="step only the guard-only and integrated-flight vector envs "
                             "against the closed form of the same system (N = 1024)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or args.single_steps < 1 or args.env_steps < 1 or min(args.n_envs) < 1:
        parser.error("--repeats, --single-steps, --env-steps and --n-envs must be positive")
    if args.startup:
        from parkour_gym.bench.startup import report

        report(args.repeats)
        return
    if args.jax:
        from parkour_gym.bench.jax_env import print_jax

        if args.jax_steps < 1 or args.jax_envs < 1:
            parser.error("--jax-steps and --jax-envs must be positive")
        print_jax(args.jax_envs, args.jax_steps, args.repeats, args.jax_ids)
        return

    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"load average {load}; Python {platform.python_version()}, numpy {np.__version__}, "
          f"gymnasium {gym.__version__}")
    print(f"best of {args.repeats} timed loops per figure\n")

    if args.twins:
        print("vector env, N = 1024: each path against the closed form of the same system "
              "(time ratio)")
        for label, env_id, sps, sps_closed, aim in bench_twins(1024, args.env_steps, args.repeats):
            ratio = sps_closed / sps
            target = f"<= {aim:g}: {verdict(ratio <= aim)}" if aim else "compiled (no aim)"
            print(f"  {label:<36} {env_id:<26} {sps:>10.3g} vs {sps_closed:>10.3g} steps/s "
                  f"{ratio:5.2f}x  {target}")
        return

    print_v2(args.single_steps, args.env_steps, args.repeats)
    if args.v2:
        return
    t_parkour, t_cartpole = bench_single(args.single_steps, args.repeats)
    ratio = t_parkour / t_cartpole
    print(f"single env, gym.make, {args.single_steps} steps per loop (resets included)")
    print(f"  {PARKOUR_ID:<22} {t_parkour:8.2f} us/step")
    print(f"  {CARTPOLE_ID:<22} {t_cartpole:8.2f} us/step")
    print(f"  time ratio ParkourBot/CartPole {ratio:.2f} (aim <= {SINGLE_AIM:g}: "
          f"{verdict(ratio <= SINGLE_AIM)})\n")

    print(f"vector env, make_vec vector_entry_point, ~{args.env_steps} env-steps per loop")
    print(f"  {'env id':<22} {'N':>6} {'steps/s':>10} {'CartPole steps/s':>17} {'ratio':>6}  aim")
    for env_id in VECTOR_IDS:
        for n in args.n_envs:
            sps, sps_cartpole = bench_vector(env_id, n, args.env_steps, args.repeats)
            ratio = sps / sps_cartpole
            aim = (f">= {VECTOR_AIM:g}: {verdict(ratio >= VECTOR_AIM)}" if n in VECTOR_AIM_N
                   else "-")
            print(f"  {env_id:<22} {n:>6} {sps:>10.3g} {sps_cartpole:>17.3g} {ratio:>6.2f}  {aim}")


if __name__ == "__main__":
    main()
