"""``parkour-bench-startup``: what a user waits for before the first step, and where it goes.

Every figure is the CPU time (user + system, seconds) of fresh processes, the median of
``--repeats``, so a loaded machine's waiting does not count:

* ``python -c pass`` and ``CartPole-v1`` (``import gymnasium``, ``gym.make``, ``reset``, one
  ``step``), the peers;
* each env id of :data:`ENV_IDS` through the same four phases (the CPU time at the end of each,
  cumulative), with the kernel cache in each state of :data:`STATES`: ``cached`` (the user's
  cache folder, warmed first), ``compile`` (the generated sources and the index copied into an
  empty folder: what numba compiles where the path uses it) and ``first use`` (an empty cache
  folder: sympy's derivation first);
* a small system's first use (:data:`BALL`, a 2-state ball written outside the package, from an
  empty cache folder): its first ``gym.make`` + ``reset`` + ``step``, then its first
  ``parkour-plan`` in the same folder;
* ``--help`` of every console script of the installed distribution and ``python -m
  agents.clients``, with the libraries each imported.

The aims (issue 36), each printed with MET or NOT MET: a cached make + reset + step of every
id within :data:`CACHED_AIM` s of CartPole's, ``--help`` of every command within
:data:`HELP_AIM` s of ``python -c pass``, the small system's first env step within
:data:`FIRST_STEP_AIM` s and its first plan within :data:`FIRST_PLAN_AIM` s. The ``-v2`` ids'
feasible-action map is numba-compiled, so their start-up includes numba's import, split into
numba's import, its registries and the kernels' load (:func:`numba_split`).
Each row also names the heavy libraries the process imported (:data:`HEAVY`).
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from parkour_gym.bench import verdict
from parkour_gym.cli import ArgumentParser, console

#: The env ids measured: the climb and the juggler, every version.
ENV_IDS = ("ParkourBot-Climb-v0", "ParkourBot-Climb-v1", "ParkourBot-Climb-v2", "Juggler-v0",
           "Juggler-v1", "Juggler-v2")
CARTPOLE_ID = "CartPole-v1"
#: The kernel cache's states: the user's folder, warm; the sources without numba's cache; empty.
STATES = ("cached", "compile", "first use")
#: The aims, in CPU seconds.
CACHED_AIM = 0.3
HELP_AIM = 0.3
FIRST_STEP_AIM = 10.0
FIRST_PLAN_AIM = 20.0
#: Libraries a row reports having imported.
HEAVY = ("sympy", "numba", "scipy", "yaml", "torch", "jax")

#: One process: import, make, reset, step, printing the CPU seconds after each and the heavy
#: libraries imported (JSON). ``{env_id}`` and ``{imports}`` are filled in.
_PHASES = """
import json, resource, sys
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
import gymnasium as gym
{imports}
times = [cpu()]
env = gym.make({env_id!r})
times.append(cpu())
env.reset(seed=0)
times.append(cpu())
env.step(env.action_space.sample())
times.append(cpu())
print(json.dumps({{"cpu": times, "heavy": [m for m in {heavy!r} if m in sys.modules]}}))
"""

#: A cached ``-v2`` process split where its numba goes: the CPU seconds after gymnasium and
#: parkour_gym, after ``import numba``, after numba's typing and lowering registries (which it
#: loads once per process before any kernel, from its cache or not; SciPy's BLAS check deferred
#: as the env's path defers it, :mod:`parkour_gym.codegen.numba_blas`) and after make, reset and
#: one step (JSON). ``{env_id}`` is filled in.
_NUMBA_PHASES = """
import json, resource
def cpu():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime
import gymnasium as gym
import parkour_gym
times = [cpu()]
import numba
times.append(cpu())
from parkour_gym.codegen.numba_blas import defer_blas_check
defer_blas_check()
from numba.core.registry import cpu_target
cpu_target.target_context.refresh()
cpu_target.typing_context.refresh()
times.append(cpu())
env = gym.make({env_id!r})
env.reset(seed=0)
env.step(env.action_space.sample())
times.append(cpu())
print(json.dumps(times))
"""
#: The parts :data:`_NUMBA_PHASES` splits a cached ``-v2`` process into.
NUMBA_PARTS = ("gymnasium + parkour_gym", "numba's import", "numba's registries",
               "kernels' load + reset + step")


def numba_split(env_id: str, repeats: int) -> list[float]:
    """The median CPU seconds of each part of :data:`NUMBA_PARTS` of a cached ``env_id``
    process (the user's cache folder, warmed by :func:`report`)."""
    runs = []
    for _ in range(repeats):
        _, out = child_cpu([sys.executable, "-c", _NUMBA_PHASES.format(env_id=env_id)],
                           _environment(None))
        times = json.loads(out.splitlines()[-1])
        runs.append([times[0], *(b - a for a, b in zip(times, times[1:], strict=False))])
    return [statistics.median(column) for column in zip(*runs, strict=True)]


#: A small system from outside the package: a ball (height, velocity) bounced by a floor that
#: adds the energy ``E`` per unit mass, with one task and its env id.
BALL = '''
import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, register_task


def equations(s):
    import sympy as sp

    return Equations(
        flight=[s.z + s.w * s.t - s.g * s.t**2 / 2, s.w - s.g * s.t],
        duration=(s.w + sp.sqrt(s.w**2 + 2 * s.g * s.z)) / s.g,
        impact_map=[s.z, sp.sqrt(s.w**2 + 2 * s.E)],
        flight_conditions=[("never_lands", s.T > 0, "the ball does not come down")],
        impact_conditions=[("energy_too_low", s.w**2 + 2 * s.E >= 0, "E removes too much")])


BALL = SystemSpec(name="startup-ball", state=("z", "w"),
                  inputs=(ImpactInput("E", "energy per unit mass, J/kg", bounds=(-5.0, 5.0)),),
                  parameters=(Parameter("g", 9.81, "gravity, m/s^2", "positive"),),
                  equations=equations, controls=("E",))


def make_apex_task(name, *, n_impacts=4, **params):
    system = SymbolicSystem(BALL, **params)
    targets = np.zeros((n_impacts, 2))
    targets[:, 1] = np.sqrt(2 * system.params.g * 1.5)
    weights = np.repeat(np.diag([0.0, 1.0])[None], n_impacts, axis=0)
    return build_task(name, system, np.array([1.0, 0.0]), weights, targets,
                      np.zeros((n_impacts, 1)), options={"n_impacts": n_impacts})


register_task(TaskEntry("startup-ball", make_apex_task, "StartupBall-v0",
                        "parkour_gym.envs.impact:ImpactEnv",
                        "parkour_gym.envs.impact:ImpactVectorEnv", BALL))
'''


def _environment(cache: Path | None, **extra: str) -> dict:
    env = {key: value for key, value in os.environ.items()
           if key not in ("PARKOUR_GYM_NO_NUMBA", "NUMBA_CACHE_DIR", "PARKOUR_GYM_IMPORT")}
    if cache is not None:
        env["PARKOUR_GYM_CACHE"] = str(cache)
    env["PYTHONWARNINGS"] = "ignore"
    env.update(extra)
    return env


def child_cpu(command: list[str], env: dict, cwd: str | None = None) -> tuple[float, str]:
    """``(CPU seconds, stdout)`` of ``command`` run to its end (its own and its children's user +
    system time); a failure is a ``RuntimeError`` with the end of its stderr."""
    before = os.times()
    out = subprocess.run(command, env=env, cwd=cwd, capture_output=True, text=True)
    after = os.times()
    if out.returncode != 0:
        raise RuntimeError(f"{' '.join(command)} failed ({out.returncode}): {out.stderr[-2000:]}")
    cpu = (after.children_user - before.children_user) + (after.children_system
                                                          - before.children_system)
    return cpu, out.stdout


def phases(env_id: str, env: dict, imports: str = "import parkour_gym", cwd: str | None = None):
    """One fresh process's cumulative CPU seconds after import, make, reset and step, and the
    heavy libraries it imported."""
    code = _PHASES.format(env_id=env_id, imports=imports, heavy=HEAVY)
    _, out = child_cpu([sys.executable, "-c", code], env, cwd)
    result = json.loads(out.splitlines()[-1])
    return result["cpu"], result["heavy"]


def median_phases(runs: list[tuple[list[float], list[str]]]) -> tuple[list[float], list[str]]:
    """The median of each phase over ``runs``, and the heavy libraries any run imported."""
    cpu = [statistics.median(column) for column in zip(*(r[0] for r in runs), strict=True)]
    heavy = sorted({m for r in runs for m in r[1]}, key=HEAVY.index)
    return cpu, heavy


def env_startup(env_id: str, state: str, repeats: int) -> tuple[list[float], list[str]]:
    """:func:`phases` of ``env_id`` in the cache ``state`` of :data:`STATES`, median of
    ``repeats`` processes (each ``compile`` and ``first use`` one in a new folder)."""
    from parkour_gym.codegen import cache_folder

    runs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as folder:
            cache = None
            if state == "compile":
                cache = Path(folder) / "cache"
                cache.mkdir(mode=0o700)
                for path in cache_folder().glob("parkour_gym_*"):
                    if path.is_file():
                        shutil.copy(path, cache)
            elif state == "first use":
                cache = Path(folder) / "cache"
            runs.append(phases(env_id, _environment(cache)))
    return median_phases(runs)


#: The command that is no console script: ``python -m agents.clients``'s ``__main__``.
MODULE_COMMANDS = (("python -m agents.clients", "agents.clients.compare:main"),)
#: What a ``--help`` row reports having imported: the libraries under the registration
#: (``import parkour_gym`` registers every task with Gymnasium) and the heavy ones.
HELP_HEAVY = ("gymnasium", "numpy", *HEAVY, "matplotlib", "llvmlite")

#: One ``--help`` process: the command's function called as its script calls it, then the
#: libraries of :data:`HELP_HEAVY` it imported (JSON, the last line of stdout).
_HELP = """
import json, sys
sys.argv = [{name!r}, "--help"]
try:
    from {module} import {function}
    {function}()
    code = 0
except SystemExit as exc:
    code = exc.code
print(json.dumps([m for m in {heavy!r} if m in sys.modules]))
sys.exit(code)
"""


def commands() -> list[tuple[str, str]]:
    """``(name, "module:function")`` of every console script of the installed parkour-gym, then
    :data:`MODULE_COMMANDS`."""
    points = importlib.metadata.distribution("parkour-gym").entry_points
    scripts = sorted((p.name, p.value) for p in points if p.group == "console_scripts")
    return scripts + list(MODULE_COMMANDS)


def help_run(name: str, target: str) -> tuple[float, str, list[str]]:
    """``(CPU seconds, stdout, libraries of HELP_HEAVY imported)`` of one ``--help`` of the
    command ``name`` (``target``: its ``module:function``), in a fresh process."""
    module, _, function = target.partition(":")
    code = _HELP.format(name=name, module=module, function=function, heavy=HELP_HEAVY)
    cpu, out = child_cpu([sys.executable, "-c", code], _environment(None))
    head, _, last = out.rstrip().rpartition("\n")
    return cpu, head, json.loads(last)


def help_cpu(name: str, target: str, repeats: int) -> tuple[float, list[str]]:
    """The median CPU seconds of ``--help`` of the command ``name`` (``target``:
    ``module:function``) over ``repeats`` processes, and the libraries it imported."""
    runs = [help_run(name, target) for _ in range(repeats)]
    return statistics.median(r[0] for r in runs), runs[0][2]


def first_use(repeats: int) -> tuple[float, float, list[str]]:
    """The small system's (:data:`BALL`) median first ``gym.make`` + ``reset`` + ``step`` and
    first ``parkour-plan`` (in that order, each from the folder the previous one left), in CPU
    seconds, each from an empty cache folder, and the heavy libraries the env process imported."""
    steps, plans, heavy = [], [], set()
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as folder:
            (Path(folder) / "startup_ball.py").write_text(BALL)
            env = _environment(Path(folder) / "cache")
            cpu, imported = phases("StartupBall-v0", env, "import parkour_gym\nimport startup_ball",
                                   cwd=folder)
            steps.append(cpu[-1])
            heavy.update(imported)
            plans.append(child_cpu([sys.executable, "-m", "planners.cli", "--import",
                                    "./startup_ball.py", "--task", "startup-ball"], env, folder)[0])
    return statistics.median(steps), statistics.median(plans), sorted(heavy, key=HEAVY.index)


def _row(label: str, cpu: Sequence[float], heavy: Sequence[str], note: str = "") -> str:
    figures = " ".join(f"{v:7.3f}" for v in cpu)
    return f"  {label:<34} {figures}  {', '.join(heavy) or '-':<28} {note}".rstrip()


def report(repeats: int, first: bool = True, env_ids: Sequence[str] = ENV_IDS) -> None:
    """Print every table of the module's docstring for ``env_ids`` (``first``: the small
    system's first use too)."""
    from parkour_gym.codegen import cache_folder

    base = statistics.median(child_cpu([sys.executable, "-c", "pass"], _environment(None))[0]
                             for _ in range(repeats))
    print(f"CPU seconds (user + system) of fresh processes, median of {repeats}; "
          f"`python -c pass`: {base:.3f} s; kernel cache: {cache_folder()}\n")
    print(f"  {'env id, kernels':<34} {'import':>7} {'make':>7} {'reset':>7} {'step':>7}  "
          f"{'imported':<28} aim")
    peer, peer_heavy = median_phases([phases(CARTPOLE_ID, _environment(None), imports="")
                                      for _ in range(repeats)])
    print(_row(CARTPOLE_ID, peer, peer_heavy))
    for env_id in env_ids:
        phases(env_id, _environment(None))  # warm the user's cache
        for state in STATES:
            cpu, heavy = env_startup(env_id, state, repeats)
            note = ""
            if state == "cached":
                above = cpu[-1] - peer[-1]
                note = (f"+{above:.2f} s over CartPole (<= {CACHED_AIM:g}: "
                        f"{verdict(above <= CACHED_AIM)})")
            print(_row(f"{env_id}, {state}", cpu, heavy, note))
    print("  (cumulative CPU at the end of each phase: import gymnasium and parkour_gym, "
          "gym.make, reset, one step)\n")
    v2 = [env_id for env_id in env_ids if env_id.endswith("-v2")]
    if v2:
        print("where a cached -v2 process's time goes (the feasible-action map is numba's)")
        print(f"  {'env id':<24}  " + "  ".join(NUMBA_PARTS))
        for env_id in v2:
            split = numba_split(env_id, repeats)
            print(f"  {env_id:<24}  " + "  ".join(f"{v:>{len(part)}.3f}"
                                                  for v, part in zip(split, NUMBA_PARTS, strict=True)))
        print()

    if first:
        step, plan, heavy = first_use(repeats)
        print("a small system's first use (a 2-state ball from outside the package, an empty "
              "cache folder)")
        print(f"  first gym.make + reset + step {step:7.2f} s  imported {', '.join(heavy)}  "
              f"(<= {FIRST_STEP_AIM:g}: {verdict(step <= FIRST_STEP_AIM)})")
        print(f"  then its first parkour-plan    {plan:7.2f} s  "
              f"(<= {FIRST_PLAN_AIM:g}: {verdict(plan <= FIRST_PLAN_AIM)})\n")

    print("--help of every command (imported: gymnasium and numpy are `import parkour_gym`'s, "
          "which registers every task)")
    for name, target in commands():
        cpu, heavy = help_cpu(name, target, repeats)
        print(f"  {name:<24} {cpu:6.3f} s  +{cpu - base:.3f} s over `python -c pass` "
              f"(<= {HELP_AIM:g}: {verdict(cpu - base <= HELP_AIM)})  imported "
              f"{', '.join(heavy) or '-'}")


@console
def main(argv: Sequence[str] | None = None) -> None:
    parser = ArgumentParser(prog="parkour-bench-startup", description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="fresh processes per figure (median)")
    parser.add_argument("--no-first-use", action="store_true",
                        help="skip the small system's first use (its first plan compiles for "
                             "tens of seconds)")
    parser.add_argument("--env-ids", nargs="+", default=list(ENV_IDS), metavar="ID",
                        help="the env ids measured (default: the climb and the juggler, every "
                             "version)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"--repeats must be positive, got {args.repeats}")
    import gymnasium as gym

    import parkour_gym  # noqa: F401  (registers the ids)

    unknown = [env_id for env_id in args.env_ids if env_id not in gym.registry]
    if unknown:
        parser.error(f"--env-ids: unknown id {unknown[0]!r}")
    report(args.repeats, first=not args.no_first_use, env_ids=args.env_ids)


if __name__ == "__main__":
    main()
