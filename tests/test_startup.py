"""The environment path's start-up (issue 36): what a cached ``gym.make`` imports, the index of
the package's own definitions, and ``parkour-bench-startup``."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from parkour_gym.codegen import cache

ROOT = Path(__file__).resolve().parents[1]

#: Makes and resets every -v0 and -v1 id ``import parkour_gym`` registers, then steps those of
#: a closed-form flight; prints the ids, the guard-only ones, and the libraries of the
#: environment path's aim imported after the resets and after the steps.
MAKE_ALL = """
import sys, warnings
warnings.simplefilter("ignore")
import gymnasium as gym
import parkour_gym
def imported():
    return " ".join(m for m in ("numba", "sympy", "scipy", "llvmlite") if m in sys.modules) or "-"
ids = [i for i in parkour_gym.ENV_IDS if i.endswith(("-v0", "-v1"))]
envs = {env_id: gym.make(env_id) for env_id in ids}
for env in envs.values():
    env.reset(seed=0)
after_reset = imported()
guard_only = [i for i, env in envs.items() if not env.unwrapped.task.system._closed_form]
for env_id, env in envs.items():
    if env_id not in guard_only:
        env.step(env.action_space.sample())
print(*ids)
print(*guard_only, "-")
print(after_reset)
print(imported())
"""


def make_all() -> tuple[list[str], list[str], str, str]:
    out = subprocess.run([sys.executable, "-c", MAKE_ALL], capture_output=True, text=True,
                         timeout=1200)
    assert out.returncode == 0, out.stderr[-3000:]
    ids, guard_only, after_reset, after_step = out.stdout.strip().splitlines()[-4:]
    return ids.split(), guard_only.split()[:-1], after_reset, after_step


def test_a_cached_make_reset_step_imports_neither_numba_nor_sympy():
    """Every -v0/-v1 id's make and reset, and a closed-form flight's step, from the cache and the
    index load only what stepping needs (the first process may generate what is missing, with
    sympy). A guard-only flight's step (the hopper's root solve) is numba's: not stepped here."""
    make_all()
    ids, guard_only, after_reset, after_step = make_all()
    assert "ParkourBot-Climb-v1" in ids and "Juggler-v0" in ids and len(ids) >= 14
    assert guard_only == ["Hopper-Stones-v0", "Hopper-Stones-v1"]
    assert (after_reset, after_step) == ("-", "-")


#: Makes, resets and steps each -v2 id given, prints whether SciPy's linalg was imported, then
#: compiles np.dot of matrices (SciPy's BLAS) and of vectors and prints their error against
#: numpy's and whether linalg is imported now.
MAKE_V2 = """
import sys, warnings
warnings.simplefilter("ignore")
import gymnasium as gym
import numpy as np
import parkour_gym
for env_id in sys.argv[1:]:
    env = gym.make(env_id)
    env.reset(seed=0)
    env.step(env.action_space.sample())
print("scipy.linalg" in sys.modules)
import numba
dot = numba.njit(lambda a, b: np.dot(a, b))
a, v = np.arange(6.0).reshape(2, 3), np.arange(3.0)
print(float(abs(dot(a, a.T) - a @ a.T).max() + abs(dot(v, v) - v @ v)), "scipy.linalg" in sys.modules)
"""


def test_a_cached_v2_step_defers_numba_s_blas_check_to_a_kernel_that_needs_it():
    """A cached -v2 make + reset + step loads numba's registries without SciPy's linalg (its
    BLAS check, 0.13 s of CPU, deferred); a kernel typed later with ``np.dot`` of matrices
    still finds SciPy's BLAS, vectors too, with numpy's numbers."""
    command = [sys.executable, "-c", MAKE_V2, "Juggler-v2", "ParkourBot-Climb-v2"]
    for _ in range(2):  # the first process may compile the kernels
        out = subprocess.run(command, capture_output=True, text=True, timeout=1200)
        assert out.returncode == 0, out.stderr[-3000:]
    after_step, line = out.stdout.strip().splitlines()[-2:]
    error, after_dot = line.split()
    assert (after_step, float(error), after_dot) == ("False", 0.0, "True")


def test_the_deferred_blas_check_asks_once_and_keeps_the_answer():
    from parkour_gym.codegen.numba_blas import DeferredBlasCheck

    for answer in (True, False):
        asked = []
        check = DeferredBlasCheck(lambda answer=answer, asked=asked: asked.append(answer) or answer)
        assert not asked  # not asked when made
        assert [bool(check), bool(check)] == [answer, answer]
        assert asked == [answer]


def test_the_package_key_is_for_the_package_s_own_definitions_only():
    from parkour_gym.systems.juggler import SPEC

    key = cache.package_key(SPEC, SPEC.controls)
    assert re.fullmatch(r"[0-9a-f]{16}", key)

    def equations(s):  # the same equations from outside the package: keyed by content only
        return SPEC.equations(s)

    assert cache.package_key(dataclasses.replace(SPEC, equations=equations), SPEC.controls) is None
    first = SPEC.parameters[0]
    others = {cache.package_key(dataclasses.replace(SPEC, parameters=(
                  dataclasses.replace(first, default=first.default * 2), *SPEC.parameters[1:])),
                  SPEC.controls),
              cache.package_key(SPEC, SPEC.controls[:1])}
    assert key not in others and len(others) == 2


STEP = ("import gymnasium as gym, sys, warnings\n"
        "warnings.simplefilter('ignore')\n"
        "import parkour_gym\n"
        "from parkour_gym.codegen import cache\n"
        "env = gym.make('Juggler-v1')\n"
        "env.reset(seed=0)\n"
        "_, reward, *_ = env.step((env.action_space.low + env.action_space.high) / 2)\n"
        "print(env.unwrapped.task.system.kernel_path, repr(float(reward)), 'sympy' in sys.modules)\n")


def step(cache_root: Path) -> tuple[str, float, bool]:
    env = {key: value for key, value in os.environ.items()
           if key not in ("XDG_CACHE_HOME", "NUMBA_CACHE_DIR")}
    env.update(PARKOUR_GYM_CACHE=str(cache_root), PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", STEP], capture_output=True, text=True,
                         timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    path, reward, sympy = out.stdout.split()
    return path, float(reward), sympy == "True"


def test_an_index_that_names_no_kernels_or_is_not_the_user_s_own_is_not_followed(tmp_path):
    """The index is a file of the cache like the kernels: checked (stamp, owner, mode) and read
    only as a module name of this system; anything else is ignored and the key computed."""
    folder = tmp_path / "cache"
    path, reward, sympy = step(folder)
    assert sympy  # generated
    (index,) = folder.glob("parkour_gym_index_juggler_*.txt")
    assert cache.checked(index.read_bytes()) and Path(path).stem in index.read_text()
    assert step(folder) == (path, reward, False)  # the index found the kernels
    for planted in (cache.stamped("os\n"), cache.stamped("parkour_gym_kernels_juggler_zz\n"),
                    b"parkour_gym_kernels_juggler_0123456789abcdef\n"):
        index.write_bytes(planted)
        assert step(folder) == (path, reward, True)  # ignored: the key computed, the index rewritten
        assert index.read_bytes() != planted
    os.chmod(index, 0o666)
    assert step(folder) == (path, reward, True)  # writable by others: not read


def test_bench_startup_prints_every_row_with_its_aim(capsys):
    from parkour_gym.bench.startup import main

    main(["--repeats", "1", "--env-ids", "Juggler-v1", "--no-first-use"])
    out = capsys.readouterr().out
    assert re.search(r"^  CartPole-v1 +(\d+\.\d+ +){4}", out, flags=re.M)
    for state in ("cached", "compile", "first use"):
        assert re.search(rf"^  Juggler-v1, {state} +(\d+\.\d+ +){{4}}", out, flags=re.M), out
    assert re.search(r"Juggler-v1, cached .* over CartPole \(<= 0.3: (MET|NOT MET)\)", out)
    helps = re.findall(r"^  (parkour-\S+|python -m agents\.clients) +\d+\.\d+ s .*"
                       r"\(<= 0.3: (MET|NOT MET)\)  imported (.+)$", out, flags=re.M)
    assert {"parkour-plan", "parkour-bench-env", "python -m agents.clients"} <= {
        name for name, *_ in helps}
    assert all(imported.startswith("gymnasium, numpy") for *_, imported in helps)


def test_bench_startup_splits_a_v2_process_where_its_numba_goes():
    """A cached ``-v2`` process in four parts (gymnasium + parkour_gym, numba's import, numba's
    registries, the kernels' load + reset + step), each a positive CPU time."""
    from parkour_gym.bench.startup import NUMBA_PARTS, numba_split

    split = numba_split("Juggler-v2", 1)
    assert len(split) == len(NUMBA_PARTS) and all(v > 0.0 for v in split)


#: What no command's ``--help`` may import: none builds a parser from them.
HEAVY_FOR_HELP = ("sympy", "numba", "llvmlite", "scipy", "torch", "jax", "matplotlib")


def test_help_of_every_command_imports_no_heavy_library():
    """``--help`` of every console script and of ``python -m agents.clients`` prints its usage
    and imports none of :data:`HEAVY_FOR_HELP` (gymnasium and numpy are ``import
    parkour_gym``'s: it registers every task with Gymnasium)."""
    from parkour_gym.bench.startup import commands, help_run

    names = []
    for name, target in commands():
        _, out, imported = help_run(name, target)
        assert out.startswith("usage: "), (name, out[:200])
        assert not set(imported) & set(HEAVY_FOR_HELP), (name, imported)
        names.append(name)
    assert {"parkour-plan", "parkour-train", "python -m agents.clients"} <= set(names)


def test_bench_startup_rejects_bad_options():
    from parkour_gym.bench.startup import main

    for argv in (["--repeats", "0"], ["--env-ids", "NoSuchEnv-v0"]):
        with pytest.raises(SystemExit):
            main(argv)


class _Terminal:
    """A stderr that says it is a terminal, keeping what is written."""

    def __init__(self):
        self.lines: list[str] = []

    def isatty(self):
        return True

    def write(self, text):
        self.lines += [line for line in text.splitlines() if line]

    def flush(self):
        pass


def test_a_first_use_longer_than_the_threshold_says_so_on_a_terminal_only(monkeypatch):
    import io
    import time

    terminal = _Terminal()
    monkeypatch.setattr(cache, "PROGRESS_AFTER", 0.05)
    monkeypatch.setattr(sys, "stderr", terminal)
    with cache.progress("slow work"):
        time.sleep(0.3)
    with cache.progress("quick work"):
        pass
    assert terminal.lines[0] == "parkour-gym: slow work ..."
    assert re.fullmatch(r"parkour-gym: slow work: done in \d+\.\d s", terminal.lines[1])
    assert len(terminal.lines) == 2
    pipe = io.StringIO()
    monkeypatch.setattr(sys, "stderr", pipe)
    with cache.progress("slow work"):
        time.sleep(0.3)
    assert pipe.getvalue() == ""
