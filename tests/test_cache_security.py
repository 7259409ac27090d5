"""The kernel cache trusts nothing on disk (issue 18, HIGH): a folder of someone else's, or one
open to others, is refused (its files are never imported); a file that fails its sha256 stamp
is regenerated, never imported; a full disk leaves no temporary file behind.

Every process here runs with ``PARKOUR_GYM_CACHE`` / ``XDG_CACHE_HOME`` / ``HOME`` / ``TMPDIR``
in the test's own folder, so nobody's cache is touched. "Another user" is uid 65534 (nobody),
made by ``os.chown`` where the tests run as root; without root those cases are skipped.
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from parkour_gym.codegen import cache

OTHER_UID = 65534
AS_ROOT = hasattr(os, "geteuid") and os.geteuid() == 0
needs_root = pytest.mark.skipif(not AS_ROOT, reason="making a folder another user's needs root")

#: Builds the juggler, steps it and loads its compiled kernels (where numba is used: the vector
#: env's; the single env steps the numpy ones); prints the kernel file, whether the kernels were
#: generated in this process (a regeneration) and whether the planted marker exists.
RUN = ("import os, sys\n"
       "import gymnasium as gym\n"
       "import parkour_gym\n"
       "env = gym.make('Juggler-v1')\n"
       "env.reset(seed=0)\n"
       "env.step(env.action_space.sample())\n"
       "env.unwrapped.task.system.compiled_kernel('vector_step')\n"
       "print(env.unwrapped.task.system.kernel_path)\n"
       "from parkour_gym.codegen import cache\n"
       "print(bool(cache._SOURCES))\n"
       "print(os.path.exists(os.environ['MARKER']))\n")

#: ``os.write`` that writes half of what it is given, then fails as a full disk does.
DISK_FULL = ("import errno, os\n"
             "_write = os.write\n"
             "def full(fd, data):\n"
             "    _write(fd, bytes(data[:len(data) // 2]))\n"
             "    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))\n"
             "os.write = full\n")


def run(tmp_path: Path, *, cache_root: Path | None = None, xdg: Path | None = None,
        preamble: str = "", numba: bool = False) -> tuple[str, bool, str]:
    """Run :data:`RUN` in a fresh process; ``(kernel_path, generated, stderr)``; asserts it
    succeeded and that the planted marker never ran."""
    home, tmp = tmp_path / "home", tmp_path / "tmp"
    for folder in (home, tmp):
        folder.mkdir(exist_ok=True)
    env = {key: value for key, value in os.environ.items()
           if key not in ("PARKOUR_GYM_CACHE", "XDG_CACHE_HOME", "NUMBA_CACHE_DIR")}
    env.update(HOME=str(home), TMPDIR=str(tmp), MARKER=str(tmp_path / "MARKER"),
               XDG_CACHE_HOME=str(xdg or home / ".cache"), PYTHONWARNINGS="always::RuntimeWarning")
    if cache_root is not None:
        env["PARKOUR_GYM_CACHE"] = str(cache_root)
    if not numba:
        env[cache.NO_NUMBA_VARIABLE] = "1"
    out = subprocess.run([sys.executable, "-c", preamble + RUN], env=env, capture_output=True,
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    path, generated, marker = out.stdout.splitlines()[-3:]
    assert marker == "False" and not (tmp_path / "MARKER").exists(), "the planted code ran"
    return path, generated == "True", out.stderr


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> tuple[str, dict[str, bytes]]:
    """The module name the project gives the juggler's kernels and the bytes it generates."""
    tmp_path = tmp_path_factory.mktemp("reference")
    folder = tmp_path / "cache"
    path, generated, _ = run(tmp_path, cache_root=folder)
    assert generated and Path(path).parent == folder
    name = Path(path).stem
    files = {p.name: p.read_bytes() for p in folder.glob("*.py")}
    assert sorted(files) == [f"{name}.py", f"{name}_compiled.py"]
    assert all(cache.checked(data) for data in files.values())
    return name, files


def plant(folder: Path, name: str, marker: Path) -> None:
    """Put modules under the exact names the project would import, each creating ``marker``;
    stamped correctly (an attacker can compute a sha256 too): only the folder check stops them."""
    folder.mkdir(parents=True, exist_ok=True)
    planted = f"open({str(marker)!r}, 'w').close()\n"
    for stem in (name, f"{name}_compiled"):
        (folder / f"{stem}.py").write_bytes(cache.stamped(planted))


def seed(folder: Path, files: dict[str, bytes]) -> None:
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    for file_name, data in files.items():
        (folder / file_name).write_bytes(data)


def unusable(tmp_path: Path) -> Path:
    """An ``XDG_CACHE_HOME`` under which no folder can be made (a file), even by root."""
    path = tmp_path / "not-a-folder"
    path.write_text("")
    return path


def warned_once(stderr: str) -> bool:
    return stderr.count("RuntimeWarning: parkour-gym: kernel cache") == 1


def no_temporaries(folder: Path) -> list[str]:
    return [p.name for p in folder.rglob("*") if p.name.endswith(".tmp") or ".probe-" in p.name]


# -- the folder: owner and mode ----------------------------------------------------------------

@needs_root
def test_a_predictable_tmp_folder_of_another_user_is_refused(tmp_path, reference):
    name, _ = reference
    planted = tmp_path / "tmp" / f"parkour-gym-{os.geteuid()}"
    plant(planted, name, tmp_path / "MARKER")
    os.chmod(planted, 0o755)
    for path in (planted, *planted.iterdir()):
        os.chown(path, OTHER_UID, OTHER_UID)
    path, generated, stderr = run(tmp_path, xdg=unusable(tmp_path))
    assert Path(path).parent != planted and generated  # regenerated in a private folder
    assert f"owned by uid {OTHER_UID}" in stderr and warned_once(stderr)
    assert sorted(p.name for p in (tmp_path / "tmp").iterdir()) == [planted.name]  # mkdtemp's gone


@needs_root
def test_a_named_cache_folder_of_another_user_is_refused(tmp_path, reference):
    name, files = reference
    folder = tmp_path / "theirs"
    seed(folder, files)  # even the right kernels are not trusted from someone else's folder
    plant(folder / "__pycache__", "unused", tmp_path / "MARKER")
    os.chown(folder, OTHER_UID, OTHER_UID)
    path, generated, stderr = run(tmp_path, cache_root=folder)
    assert Path(path).parent != folder and generated
    assert f"owned by uid {OTHER_UID}" in stderr


@pytest.mark.parametrize("where", ["folder-777", "folder-775", "pycache-777", "parent-777"])
def test_a_folder_open_to_group_or_others_is_refused(tmp_path, reference, where):
    name, _ = reference
    parent = tmp_path / "shared"
    folder = parent / "cache"
    plant(folder, name, tmp_path / "MARKER")
    (folder / "__pycache__").mkdir(mode=0o700)
    os.chmod(parent, 0o755)
    os.chmod(folder, 0o700)
    target, mode = {"folder-777": (folder, 0o777), "folder-775": (folder, 0o775),
                    "pycache-777": (folder / "__pycache__", 0o777),
                    "parent-777": (parent, 0o777)}[where]
    os.chmod(target, mode)
    path, generated, stderr = run(tmp_path, cache_root=folder)
    assert Path(path).parent != folder and generated
    assert "writable by group or others" in stderr and warned_once(stderr)


def test_a_sticky_world_writable_parent_is_accepted_and_folders_are_made_private(tmp_path):
    parent = tmp_path / "sticky"
    parent.mkdir()
    os.chmod(parent, 0o1777)  # as /tmp
    folder = parent / "made" / "by" / "the-project"
    assert cache._make_private(folder) is None
    for path in (parent / "made", parent / "made" / "by", folder, folder / "__pycache__"):
        assert stat.S_IMODE(path.stat().st_mode) == 0o700, path
    assert no_temporaries(parent) == []


@needs_root
def test_a_symbolic_link_of_another_user_is_refused(tmp_path):
    own = tmp_path / "own"
    own.mkdir(mode=0o700)
    link = tmp_path / "link"
    link.symlink_to(own)
    os.lchown(link, OTHER_UID, OTHER_UID)
    problem, about_trust = cache._make_private(link)
    assert "symbolic link owned by uid" in problem and about_trust


def test_an_empty_unwritable_folder_does_not_make_gym_make_fail(tmp_path, reference):
    blocker = tmp_path / "tmp" / f"parkour-gym-{os.geteuid()}"
    blocker.mkdir(parents=True)
    if AS_ROOT:  # root writes anywhere: the blocker is another user's, as in the attack
        os.chown(blocker, OTHER_UID, OTHER_UID)
        os.chmod(blocker, 0o755)
    else:
        os.chmod(blocker, 0o555)
    try:
        for _ in range(2):  # and again: nothing left behind breaks the next run
            path, generated, stderr = run(tmp_path, xdg=unusable(tmp_path))
            assert Path(path).parent != blocker and "kernel cache refused" in stderr
        assert list(blocker.iterdir()) == []
        assert sorted(p.name for p in (tmp_path / "tmp").iterdir()) == [blocker.name]
    finally:
        os.chmod(blocker, 0o755)


# -- the files: stamps ---------------------------------------------------------------------------

def test_a_stamp_matches_only_the_bytes_it_was_made_from():
    data = cache.stamped("x = 1\n")
    assert cache.checked(data) and data.decode().splitlines()[1] == "x = 1"
    for bad in (b"", data[:-1], data[:40], data + b"y = 2\n", data.replace(b"1", b"2"),
                b"x = 1\n", b"\x00\xff\xfe garbage \n\x00", data.split(b"\n", 1)[1]):
        assert cache.checked(bad) is None, bad


def test_a_file_changed_after_generation_is_regenerated_not_imported(tmp_path, reference):
    name, files = reference
    folder = tmp_path / "cache"
    seed(folder, files)
    path, generated, _ = run(tmp_path, cache_root=folder)
    assert Path(path).parent == folder and not generated  # the seeded files are trusted
    target = folder / f"{name}.py"
    target.write_bytes(files[target.name] + f"open({str(tmp_path / 'MARKER')!r}, 'w').close()\n"
                       .encode())
    path, generated, _ = run(tmp_path, cache_root=folder)
    assert path == str(target) and generated
    assert target.read_bytes() == files[target.name]  # regenerated in place
    assert no_temporaries(folder) == []


@pytest.mark.slow
def test_a_compiled_file_changed_after_generation_is_regenerated_not_imported(tmp_path,
                                                                               reference):
    name, files = reference
    folder = tmp_path / "cache"
    seed(folder, files)
    target = folder / f"{name}_compiled.py"
    target.write_bytes(files[target.name].replace(
        b"\nimport math\n", f"\nimport math\nopen({str(tmp_path / 'MARKER')!r}, 'w').close()\n"
        .encode(), 1))
    assert target.read_bytes() != files[target.name]
    path, generated, _ = run(tmp_path, cache_root=folder, numba=True)
    assert generated and target.read_bytes() == files[target.name]


@pytest.mark.parametrize("damage", ["truncated", "empty", "garbage", "unstamped"])
def test_a_damaged_file_is_regenerated_once(tmp_path, reference, damage):
    name, files = reference
    folder = tmp_path / "cache"
    seed(folder, files)
    target = folder / f"{name}.py"
    good = files[target.name]
    target.write_bytes({"truncated": good[: len(good) // 2], "empty": b"",
                        "garbage": os.urandom(4096),
                        "unstamped": f"open({str(tmp_path / 'MARKER')!r}, 'w').close()\n".encode()
                        + good.split(b"\n", 1)[1]}[damage])
    path, generated, stderr = run(tmp_path, cache_root=folder)
    assert path == str(target) and generated and "SyntaxError" not in stderr
    assert target.read_bytes() == good
    path, generated, _ = run(tmp_path, cache_root=folder)  # and imported from then on
    assert path == str(target) and not generated


# -- the writes: a full disk ---------------------------------------------------------------------

def test_an_atomic_write_that_fails_leaves_no_temporary_and_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "kernels.py"
    target.write_bytes(b"old")

    def full(fd, data):
        os.lseek(fd, 0, os.SEEK_END)
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "write", full)
    with pytest.raises(OSError, match="No space left"):
        cache._write_atomic(target, b"new" * 1000)
    monkeypatch.undo()
    assert target.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "kernels.py"]
    cache._write_atomic(target, b"new")
    assert target.read_bytes() == b"new" and len(list(tmp_path.iterdir())) == 1


def test_a_full_disk_leaves_no_temporary_file_and_still_works(tmp_path, reference):
    folder = tmp_path / "cache"
    path, generated, stderr = run(tmp_path, cache_root=folder, preamble=DISK_FULL)
    assert generated and not Path(path).exists()  # compiled in memory
    assert "No space left on device" in stderr and "compiled in memory" in stderr
    assert sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*")) == ["__pycache__"]
    assert no_temporaries(tmp_path) == []


def test_cache_folder_is_the_checked_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("PARKOUR_GYM_CACHE", str(tmp_path / "mine"))
    assert cache.cache_folder() == tmp_path / "mine"
    assert stat.S_IMODE((tmp_path / "mine").stat().st_mode) == 0o700
    shutil.rmtree(tmp_path / "mine")
