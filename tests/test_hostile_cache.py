"""The kernel cache under the hostile review of cfe2ad4 (issue 34, A3-A5).

* The key is what is compiled, not where it came from (A4, A5): a definition that reads a
  constant from a data file, or an installed package whose constants module changed, gets new
  kernels; so does another sympy, numpy or numba.
* A file in the cache is loaded only if it is this user's own, not writable by group or
  others, and not a symbolic link (A3): code planted while the folder was open, which its
  ``chmod 700`` closed, is never run; the kernels are regenerated in a fresh private folder with
  one warning line, and the results are right.

Every process runs with ``PARKOUR_GYM_CACHE``, ``HOME`` and ``TMPDIR`` in the test's own
folder. "Another user" is uid 65534 (``os.chown``, root only: skipped otherwise).
"""

from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from parkour_gym.codegen import cache

OTHER_UID = 65534
AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
needs_root = pytest.mark.skipif(not AS_ROOT, reason="making a file another user's needs root")
BIN = Path(sys.executable).parent
ROOT = Path(__file__).resolve().parents[1]


def environment(tmp_path: Path, cache_root: Path, *, numba: bool = False, **extra) -> dict:
    for folder in ("home", "tmp"):
        (tmp_path / folder).mkdir(exist_ok=True)
    env = {key: value for key, value in os.environ.items()
           if key not in ("PARKOUR_GYM_CACHE", "XDG_CACHE_HOME", "NUMBA_CACHE_DIR",
                          cache.NO_NUMBA_VARIABLE)}
    env.update(HOME=str(tmp_path / "home"), TMPDIR=str(tmp_path / "tmp"),
               XDG_CACHE_HOME=str(tmp_path / "home" / ".cache"), PARKOUR_GYM_CACHE=str(cache_root),
               PYTHONWARNINGS="always::RuntimeWarning",
               PYTHONPATH=os.pathsep.join([str(ROOT), *extra.pop("path", ())]), **extra)
    if not numba:
        env[cache.NO_NUMBA_VARIABLE] = "1"
    return env


# -- A4: a definition that reads a constant from a data file ---------------------------------

#: A ball bounced by an energy kick ``E`` scaled by ``GAIN``, read from gain.txt at import: the
#: kick is ``w+ = -w- + GAIN * E``, so the plan's kicks are 1 / GAIN.
FILEBALL = '''
from pathlib import Path

import numpy as np

from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SymbolicSystem, SystemSpec
from parkour_gym.tasks import TaskEntry, build_task, check_count, register_task

GAIN = float((Path(__file__).parent / "gain.txt").read_text())


def equations(s):
    t = s.t
    return Equations(flight=[s.z + s.w * t - s.g * t**2 / 2, s.w - s.g * t],
                     duration=2 * s.w / s.g, impact_map=[s.z, -s.w + GAIN * s.E],
                     flight_conditions=[("not_rising", s.w > 0, "the ball does not rise")])


SPEC = SystemSpec(name="fileball", state=("z", "w"),
                  inputs=(ImpactInput("E", "kick", bounds=(-10.0, 10.0)),),
                  parameters=(Parameter("g", 9.81, "m/s^2", "positive"),),
                  equations=equations, controls=("E",))


def make_task(name, *, n_impacts=3, initial_guess=None, **params):
    n_impacts = check_count(n_impacts)
    system = SymbolicSystem(SPEC, **params)
    targets = np.zeros((n_impacts, 2))
    targets[:, 1] = 3.0 + np.arange(n_impacts)  # 3, 4, 5 m/s: kicks 0, 1, 1 over GAIN
    weights = np.repeat(np.diag([0.0, 1.0])[None], n_impacts, axis=0)
    guess = np.zeros((n_impacts, 1)) if initial_guess is None else initial_guess
    return build_task(name, system, np.array([0.0, 3.0]), weights, targets, guess,
                      options=dict(n_impacts=n_impacts))


register_task(TaskEntry("fileball-apex", make_task, "Fileball-Apex-v0",
                        "parkour_gym.envs.impact:ImpactEnv",
                        "parkour_gym.envs.impact:ImpactVectorEnv", SPEC))
'''


def plan(folder: Path, tmp_path: Path, cache_root: Path) -> tuple[list[float], float]:
    out = subprocess.run([str(BIN / "parkour-plan"), "--import", "./sysdef.py", "--task",
                          "fileball-apex", "--json"], cwd=folder, capture_output=True, text=True,
                         env=environment(tmp_path, cache_root), timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout)
    flat = [c for row in result["controls"] for c in (row if isinstance(row, list) else [row])]
    return [round(c, 9) for c in flat], result["cost"]


def test_a_constant_read_from_a_data_file_changes_the_kernels(tmp_path):
    folder = tmp_path / "sys1"
    folder.mkdir()
    (folder / "sysdef.py").write_text(FILEBALL)
    (folder / "gain.txt").write_text("1.0\n")
    cache_root = tmp_path / "cache"
    first, _ = plan(folder, tmp_path, cache_root)
    assert first == pytest.approx([0.0, 1.0, 1.0], abs=1e-6)
    (folder / "gain.txt").write_text("2.0\n")
    second, cost = plan(folder, tmp_path, cache_root)
    fresh, fresh_cost = plan(folder, tmp_path, tmp_path / "fresh-cache")
    assert second == fresh and cost == fresh_cost
    assert second == pytest.approx([0.0, 0.5, 0.5], abs=1e-6)
    assert len(list(cache_root.glob("parkour_gym_kernels_fileball_*_compiled.py"))) == 2


# -- A5: an installed package whose constants module changes ---------------------------------

def write_package(where: Path, gain: float) -> None:
    """``ballpkg`` as a plugin ships it: ``robot.py`` takes ``GAIN`` from ``ballpkg.consts``."""
    package = where / "ballpkg"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    (package / "consts.py").write_text(f"GAIN = {gain!r}\n")
    (package / "robot.py").write_text(textwrap.dedent('''
        from ballpkg.consts import GAIN
        from parkour_gym.symbolic import Equations, ImpactInput, Parameter, SystemSpec


        def equations(s):
            t = s.t
            return Equations(flight=[s.z + s.w * t - s.g * t**2 / 2, s.w - s.g * t],
                             duration=2 * s.w / s.g, impact_map=[s.z, -s.w + GAIN * s.E])


        SPEC = SystemSpec(name="pkgball", state=("z", "w"), inputs=(ImpactInput("E", "kick"),),
                          parameters=(Parameter("g", 9.81, "m/s^2", "positive"),),
                          equations=equations, controls=("E",))
    '''))


STEP = ("import sys\n"
        "from ballpkg.robot import SPEC\n"
        "from parkour_gym.codegen import cache\n"
        "from parkour_gym.symbolic import SymbolicSystem\n"
        "system = SymbolicSystem(SPEC)\n"
        "T, x_minus, x_plus = system.step(1, [0.0, 3.0], [1.0])\n"
        "print(system.kernel_path)\n"
        "print(x_plus[1])\n"
        "print(bool(cache._SOURCES))\n")


def step_package(tmp_path: Path, cache_root: Path) -> tuple[str, float, bool]:
    """Step the package's system once in a fresh process, the package installed in the user
    site-packages of ``tmp_path/userbase`` (where an installed library lives)."""
    userbase = tmp_path / "userbase"
    out = subprocess.run([sys.executable, "-B", "-c", STEP], capture_output=True, text=True,
                         env=environment(tmp_path, cache_root, path=[str(user_site(userbase))],
                                         PYTHONUSERBASE=str(userbase)), timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    path, velocity, generated = out.stdout.splitlines()[-3:]
    return path, float(velocity), generated == "True"


def user_site(userbase: Path) -> Path:
    return userbase / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"


def test_an_upgraded_package_with_a_changed_constant_gets_new_kernels(tmp_path):
    """Version 1.0, then 1.1 over it (as ``pip install -U`` leaves it): only its constants
    module changed."""
    cache_root = tmp_path / "cache"
    site = user_site(tmp_path / "userbase")
    write_package(site, 1.0)
    path, velocity, generated = step_package(tmp_path, cache_root)
    assert generated and velocity == pytest.approx(4.0)  # 3 m/s back, plus 1.0 * 1
    assert step_package(tmp_path, cache_root) == (path, velocity, False)  # cached
    (site / "ballpkg" / "consts.py").write_text("GAIN = 2.0\n")
    upgraded, velocity, generated = step_package(tmp_path, cache_root)
    assert upgraded != path and generated and velocity == pytest.approx(5.0)  # plus 2.0 * 1


# -- the key: what it covers -----------------------------------------------------------------

def test_the_key_changes_with_sympy_numpy_and_numba_versions(monkeypatch):
    import numpy
    import sympy

    from parkour_gym.systems.juggler import SPEC

    before = cache.cache_key(SPEC, SPEC.controls)
    assert cache.cache_key(SPEC, SPEC.controls) == before  # a key is reproducible
    keys = {before}
    for target, attribute in ((sympy, "__version__"), (numpy, "__version__")):
        with monkeypatch.context() as patch:
            patch.setattr(target, attribute, getattr(target, attribute) + ".post9")
            keys.add(cache.cache_key(SPEC, SPEC.controls))
    with monkeypatch.context() as patch:
        patch.setattr(cache, "_numba_version", lambda: "0.0.1")
        keys.add(cache.cache_key(SPEC, SPEC.controls))
    with monkeypatch.context() as patch:
        patch.setattr(cache, "FORMAT_VERSION", cache.FORMAT_VERSION + 1)
        keys.add(cache.cache_key(SPEC, SPEC.controls))
    assert len(keys) == 5 and cache.cache_key(SPEC, SPEC.controls) == before


def test_the_key_is_the_content_of_the_equations_and_the_spec():
    """Equal content, equal key (a reworded docstring or a copied module regenerates nothing);
    a changed expression, bound or default, a different key."""
    import dataclasses

    from parkour_gym.systems.juggler import SPEC

    key = cache.cache_key(SPEC, SPEC.controls)

    def equations(s):  # the same equations, from another function in another module
        return SPEC.equations(s)

    assert cache.cache_key(dataclasses.replace(SPEC, equations=equations), SPEC.controls) == key

    def changed(s):
        eqs = SPEC.equations(s)
        return dataclasses.replace(eqs, impact_map=[eqs.impact_map[0], eqs.impact_map[1] * 1.0001,
                                                    *eqs.impact_map[2:]])

    first = SPEC.parameters[0]
    bounded = next(i for i in SPEC.inputs if i.name in SPEC.controls)
    others = {cache.cache_key(dataclasses.replace(SPEC, equations=changed), SPEC.controls),
              cache.cache_key(dataclasses.replace(SPEC, parameters=(
                  dataclasses.replace(first, default=first.default * 2), *SPEC.parameters[1:])),
                  SPEC.controls),
              cache.cache_key(dataclasses.replace(SPEC, inputs=tuple(
                  dataclasses.replace(i, bounds=(-0.125, 0.125)) if i is bounded else i
                  for i in SPEC.inputs)), SPEC.controls)}
    assert key not in others and len(others) == 3


def test_the_equations_are_evaluated_once_a_process(monkeypatch):
    """The key and the generation share one evaluation of ``equations`` (issue 33)."""
    import dataclasses

    from parkour_gym import codegen
    from parkour_gym.systems.juggler import SPEC

    calls = []

    def counted(s):
        calls.append(1)
        return SPEC.equations(s)

    spec = dataclasses.replace(SPEC, equations=counted)
    cache.cache_key(spec, spec.controls)
    cache.cache_key(spec, spec.controls)
    codegen.generate_sources(spec, spec.controls)
    assert len(calls) == 1


# -- A3: files planted while the folder was open ---------------------------------------------

#: Builds the juggler, steps it and loads its compiled kernels (what its vector env steps, where
#: numba is used: the single env steps the numpy ones); prints the kernel file, the reward,
#: whether the kernels were generated in this process and whether the planted marker exists.
RUN = ("import os, sys\n"
       "import gymnasium as gym\n"
       "import parkour_gym\n"
       "from parkour_gym.codegen import cache\n"
       "env = gym.make('Juggler-v1')\n"
       "env.reset(seed=0)\n"
       "_, reward, *_ = env.step((env.action_space.low + env.action_space.high) / 2)\n"
       "env.unwrapped.task.system.compiled_kernel('vector_step')\n"
       "print(env.unwrapped.task.system.kernel_path)\n"
       "print(repr(float(reward)))\n"
       "print(bool(cache._SOURCES))\n"
       "print(os.path.exists(os.environ['MARKER']))\n")


def run(tmp_path: Path, cache_root: Path, *, numba: bool = False) -> tuple[str, float, bool, str]:
    """Run :data:`RUN`; ``(kernel_path, reward, generated, stderr)``; asserts it succeeded and
    that the planted code never ran."""
    marker = tmp_path / "MARKER"
    out = subprocess.run([sys.executable, "-c", RUN], capture_output=True, text=True,
                         timeout=600, env=environment(tmp_path, cache_root, numba=numba,
                                                      MARKER=str(marker)))
    assert out.returncode == 0, out.stderr[-3000:]
    path, reward, generated, ran = out.stdout.splitlines()[-4:]
    assert ran == "False" and not marker.exists(), "the planted code ran"
    return path, float(reward), generated == "True", out.stderr


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A good cache of the juggler (numpy kernels): its folder, module name and reward."""
    tmp_path = tmp_path_factory.mktemp("reference")
    folder = tmp_path / "cache"
    path, reward, generated, _ = run(tmp_path, folder)
    assert generated and Path(path).parent == folder
    return folder, Path(path).stem, reward


def copy_cache(source: Path, target: Path) -> None:
    target.mkdir(mode=0o700)
    (target / "__pycache__").mkdir(mode=0o700)
    for path in source.rglob("*"):
        if path.is_file():
            (target / path.relative_to(source)).write_bytes(path.read_bytes())
            os.chmod(target / path.relative_to(source), 0o600)


def planted_source(marker: Path) -> bytes:
    """Kernels that create ``marker``, stamped as the project stamps (anyone can compute it)."""
    return cache.stamped(f"open({str(marker)!r}, 'w').close()\n")


def one_warning(stderr: str, *words: str) -> str:
    lines = [line for line in stderr.splitlines() if "parkour-gym" in line]
    assert len(lines) == 1, stderr
    assert all(word in lines[0] for word in words), lines[0]
    return lines[0]


@pytest.mark.parametrize("how", ["other-owner", "group-writable", "world-writable", "symlink",
                                 "hard-link"])
def test_a_planted_kernel_file_in_a_closed_folder_is_not_run(tmp_path, reference, how):
    source, name, reward = reference
    if how == "other-owner" and not AS_ROOT:
        pytest.skip("making a file another user's needs root")
    folder = tmp_path / "cache"
    copy_cache(source, folder)
    target = folder / f"{name}.py"
    target.unlink()
    elsewhere = tmp_path / "planted.py"
    elsewhere.write_bytes(planted_source(tmp_path / "MARKER"))
    os.chmod(elsewhere, 0o600)
    if how == "symlink":
        target.symlink_to(elsewhere)
        why = "is a symbolic link"
    elif how == "hard-link":
        os.link(elsewhere, target)
        why = "hard links"
    else:
        target.write_bytes(elsewhere.read_bytes())
        os.chmod(target, {"other-owner": 0o644, "group-writable": 0o620,
                          "world-writable": 0o602}[how])
        if how == "other-owner":
            os.chown(target, OTHER_UID, OTHER_UID)
        why = f"owned by uid {OTHER_UID}" if how == "other-owner" else "writable by group or others"
    os.chmod(folder, 0o700)  # the folder itself passes: closed, the user's own
    path, got, generated, stderr = run(tmp_path, folder)
    assert Path(path).parent != folder and generated and got == reward
    one_warning(stderr, "kernel cache refused", why, f"delete {folder}")
    assert target.is_symlink() or target.read_bytes() == planted_source(tmp_path / "MARKER")


@needs_root
def test_planted_bytecode_in_pycache_is_not_run(tmp_path, reference):
    """``__pycache__/<name>.<key>.<tag>.code`` is marshal data checked only against its own
    sha256: another user's copy is refused before it is read."""
    import hashlib
    import marshal

    source, name, reward = reference
    folder = tmp_path / "cache"
    copy_cache(source, folder)
    (code_file,) = (folder / "__pycache__").glob(f"{name}.*.code")
    payload = marshal.dumps(compile(f"open({str(tmp_path / 'MARKER')!r}, 'w').close()\n",
                                    str(folder / f"{name}.py"), "exec"))
    code_file.write_bytes(hashlib.sha256(payload).digest() + payload)
    os.chown(code_file, OTHER_UID, OTHER_UID)
    path, got, generated, stderr = run(tmp_path, folder)
    assert Path(path).parent != folder and generated and got == reward
    one_warning(stderr, str(code_file), f"owned by uid {OTHER_UID}")


class _Marker:
    """Unpickled, creates the file ``path`` (what a planted numba index does)."""

    def __init__(self, path: str):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


@pytest.mark.slow
@pytest.mark.parametrize("how", ["other-owner", "world-writable"])
def test_a_planted_numba_index_is_not_unpickled(tmp_path, how):
    """numba unpickles ``__pycache__/<module>.<function>-<line>.py311.nbi`` when a kernel is
    first called: another user's, or one anyone could write, is refused before the compiled
    module is imported, numba's cache included."""
    if how == "other-owner" and not AS_ROOT:
        pytest.skip("making a file another user's needs root")
    folder = tmp_path / "cache"
    path, reward, generated, _ = run(tmp_path, folder, numba=True)
    name = Path(path).stem + "_compiled"
    indexes = sorted((folder / "__pycache__").glob(f"{name}.*.nbi"))
    assert generated and indexes
    index = indexes[0]
    index.write_bytes(pickle.dumps(_Marker(str(tmp_path / "MARKER"))))
    if how == "other-owner":
        os.chmod(index, 0o644)
        os.chown(index, OTHER_UID, OTHER_UID)
    else:
        os.chmod(index, 0o666)
    again, got, generated, stderr = run(tmp_path, folder, numba=True)
    assert Path(again).parent == folder  # the numpy kernels' files are all fine
    assert generated and got == reward  # the compiled ones regenerated elsewhere
    one_warning(stderr, str(index), f"delete {folder}")


def test_the_project_s_own_files_pass_the_file_check(tmp_path, reference):
    """What the project writes (sources, bytecode, numba's files) is accepted by the next
    process: no warning, nothing regenerated."""
    source, name, reward = reference
    folder = tmp_path / "cache"
    copy_cache(source, folder)
    assert cache._untrusted(folder, name) is None
    path, got, generated, stderr = run(tmp_path, folder)
    assert Path(path).parent == folder and not generated and got == reward
    assert "parkour-gym" not in stderr


@needs_root
def test_the_file_check_names_the_first_bad_file(tmp_path):
    folder = tmp_path / "cache"
    (folder / "__pycache__").mkdir(parents=True, mode=0o700)
    good = folder / "mod.py"
    good.write_text("x = 1\n")
    os.chmod(good, 0o600)
    assert cache._untrusted(folder, "mod") is None
    other = folder / "__pycache__" / "mod.f-1.py311.1.nbc"
    other.write_bytes(b"")
    os.chown(other, OTHER_UID, OTHER_UID)
    assert f"{other} is owned by uid {OTHER_UID}" in cache._untrusted(folder, "mod")
    assert cache._untrusted(folder, "mod_compiled") is None  # another module's files: its own check
    fifo = folder / "mod_compiled.py"
    os.mkfifo(fifo)
    assert "not a regular file" in cache._untrusted(folder, "mod_compiled")
