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

``--startup`` measures instead what a user waits for before the first step: ``import
parkour_gym`` and ``gym.make`` in fresh processes (median of ``--repeats``): with the kernels
cached (the generated sources and numba's compiled code), with the sources cached but numba's
cache empty (the first call's compilation), and on first use (an empty cache folder: sympy's
generation and numba's compilation), next to ``gym.make`` of CartPole-v1 in the same processes.
"""

from __future__ import annotations

import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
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


def best_times(loops: Sequence[Callable[[], None]], repeats: int) -> list[float]:
    """The least wall time (seconds) of ``repeats`` calls of each loop.

    The loops take turns, so that a change of the machine's load during the run affects all
    of them alike.
    """
    best = [math.inf] * len(loops)
    for _ in range(repeats):
        for i, loop in enumerate(loops):
            start = time.perf_counter()
            loop()
            best[i] = min(best[i], time.perf_counter() - start)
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


_STARTUP = """
import time
start = time.perf_counter()
import parkour_gym
imported = time.perf_counter()
import gymnasium as gym
ready = time.perf_counter()
gym.make({env_id!r})
made = time.perf_counter()
gym.make("CartPole-v1")
print(imported - start, made - ready, time.perf_counter() - made)
"""


#: The start-up's cache states: the kernels cached, numba's cache empty, nothing cached.
STARTUP_STATES = ("cached", "compile", "generated")


def startup_times(env_id: str, repeats: int, state: str) -> tuple[float, float, float]:
    """Medians over fresh processes: ``(import parkour_gym, gym.make(env_id), gym.make of
    CartPole-v1)`` in seconds, in a cache ``state`` of :data:`STARTUP_STATES` (``compile``:
    the generated sources copied into an empty folder, so numba compiles; ``generated``: an
    empty folder)."""
    from parkour_gym.codegen import cache_folder

    with older_versions_quiet():  # the -v0 ids on purpose: no "out of date" line mid-table
        gym.make(env_id)  # the sources exist in this process's cache
    rows = []
    for _ in range(repeats):
        env = dict(os.environ)
        with tempfile.TemporaryDirectory() as folder:
            if state != "cached":
                env["PARKOUR_GYM_CACHE"] = folder
            if state == "compile":
                for path in cache_folder().glob("parkour_gym_kernels_*.py"):
                    shutil.copy(path, folder)
            out = subprocess.run([sys.executable, "-c", _STARTUP.format(env_id=env_id)], env=env,
                                 capture_output=True, text=True, check=True).stdout
        rows.append([float(v) for v in out.split()])
    return tuple(statistics.median(column) for column in zip(*rows, strict=True))


def print_startup(repeats: int) -> None:
    print(f"start-up in fresh processes, median of {repeats}")
    print(f"  {'env id':<22} {'kernels':<9} {'import parkour_gym':>19} {'gym.make':>10} "
          f"{'CartPole-v1 make':>17}")
    for env_id in (PARKOUR_ID, "ParkourBot-Climb-v0", "Juggler-v0"):
        for state in STARTUP_STATES:
            t_import, t_make, t_cartpole = startup_times(env_id, repeats, state)
            print(f"  {env_id:<22} {state:<9} {t_import * 1e3:>16.0f} ms "
                  f"{t_make * 1e3:>7.1f} ms {t_cartpole * 1e3:>14.2f} ms")
    print("  (cached: sources and numba's compiled code; compile: numba compiles the step's "
          "kernels; generated: sympy derives them first)")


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
                        help="measure import and gym.make in fresh processes instead")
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
        print_startup(args.repeats)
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
