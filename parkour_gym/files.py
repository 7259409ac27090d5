"""The project's output files and folders: atomic writes, and the marker that lets ``--force``
replace only what the project made.

Every command that writes results (``parkour-train``, ``parkour-eval``, ``parkour-compare``,
``parkour-paper``, ...) writes into a folder made by :func:`new_folder`, which carries
:data:`MARKER_FILE` (``{"kind": ..., "version": 1}``). ``--force`` deletes an existing folder only
if it carries that marker, and never ``""``, ``.``, the working directory or a parent of it, the
home directory or a parent of it, ``/``, a symbolic link, a folder with a mount point inside, a
folder holding another live process's lock anywhere inside, nor an output that is, holds or lies
in an input of the same command (:func:`check_output` says so before any work). The inputs are
the ones a command names (``inputs=``), every path its command line names
(:func:`note_argument_inputs`, which the project's argument parser calls) and the files of the
systems it imported (:func:`note_system_file`): one place, so that no option
is forgotten.

Every file is written to a temporary sibling and moved into place with :func:`os.replace`
(:func:`atomic_write`, :func:`atomic_path`), so an interrupted write never leaves a half file
where a good one was: the old file or the new one, nothing in between.

Locks
-----
Every writer of a folder (``parkour-train``, new run or ``--resume``; ``parkour-compare --out``;
``parkour-eval --out``; ``parkour-dataset``) holds :func:`folder_lock` on it while it works: an
exclusive ``fcntl.flock`` on :data:`LOCK_FILE` inside, which records the holder's pid. A second
writer (or ``--force`` onto the folder) is refused at once with :class:`FolderLockedError`, one
line naming that pid. The kernel drops a flock when its process dies, so a lock file left by a
killed process is stale and simply taken over. The lock file is the project's own: a folder
holding only it counts as empty, ``--force`` replaces the rest of a folder whose lock this
process holds, and the file is removed when the lock is let go.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

#: The marker file every output folder of the project carries: its kind and format version.
MARKER_FILE = ".parkour-gym.json"
#: The marker's format version.
MARKER_VERSION = 1


#: The lock file of a folder being written (:func:`folder_lock`): the holder's pid and command.
LOCK_FILE = ".parkour-gym.lock"


class RunExistsError(FileExistsError):
    """The output folder already holds something (pass ``force`` to replace a project folder)."""


class FolderLockedError(RunExistsError):
    """Another live process holds the folder's lock (:func:`folder_lock`); the message names its pid."""


#: The folders whose lock this process holds: resolved path -> [fd, depth].
_HELD: dict[Path, list[int]] = {}

#: The existing paths the running command's line names (:func:`note_argument_inputs`).
_ARGUMENT_INPUTS: list[Path] = []
#: The source files of the system modules this process imported (:func:`note_system_file`).
_SYSTEM_FILES: list[Path] = []


def note_argument_inputs(paths) -> None:
    """Record the existing paths a command line names as the command's inputs, replacing those
    of the last command parsed in this process: :func:`check_output` refuses an output that is,
    holds or lies in one of them, whatever option named it."""
    _ARGUMENT_INPUTS[:] = [Path(p) for p in paths]


def note_system_file(path) -> None:
    """Record the source file of a system module this process imported
    (:func:`parkour_gym.plugins.import_system` calls it): what a command that imported it reads,
    so :func:`check_output` refuses an output that is, holds or lies in it."""
    if Path(path) not in _SYSTEM_FILES:
        _SYSTEM_FILES.append(Path(path))


def command_inputs(inputs=()) -> list[Path]:
    """``inputs``, the paths of the command line (:func:`note_argument_inputs`) and the files of
    the imported systems (:func:`note_system_file`)."""
    return [*map(Path, inputs), *_ARGUMENT_INPUTS, *_SYSTEM_FILES]


def _locked_message(folder: Path, holder: str) -> str:
    return (f"{folder} is in use by another process ({holder}); wait for it to finish, stop it, "
            "or choose another folder")


def _holder(fd: int) -> str:
    """What a lock file records: ``pid N (command)``, or ``pid unknown`` while it is being written."""
    try:
        text = os.pread(fd, 200, 0).decode(errors="replace").split()
    except OSError:
        text = []
    if not text or not text[0].isdigit():
        return "pid unknown"
    return f"pid {text[0]}" + (f", {' '.join(text[1:])}" if len(text) > 1 else "")


def lock_holder(folder: str | Path) -> str | None:
    """``"pid N, command"`` of another live process holding ``folder``'s lock, else ``None`` (no
    lock file, a stale one of a dead process, or this process's own lock). Takes nothing."""
    folder = Path(folder)
    if _key(folder) in _HELD:
        return None
    try:
        fd = os.open(folder / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _holder(fd)
    except OSError:
        return None
    finally:
        os.close(fd)
    return None


def _key(folder: Path) -> Path:
    return Path(os.path.abspath(folder)).resolve()


def _same_file(fd: int, path: Path) -> bool:
    try:
        here, there = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (here.st_ino, here.st_dev) == (there.st_ino, there.st_dev)


def acquire_lock(folder: str | Path, prog: str | None = None) -> None:
    """Take ``folder``'s lock (:func:`folder_lock`); re-entrant within one process.

    Raises:
        FolderLockedError: if another live process holds it (naming its pid), or the lock file
            cannot be made.
    """
    folder = Path(folder)
    key = _key(folder)
    if key in _HELD:
        _HELD[key][1] += 1
        return
    path = folder / LOCK_FILE
    for _ in range(100):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise FolderLockedError(f"cannot lock {folder}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(fd)
            os.close(fd)
            raise FolderLockedError(_locked_message(folder, holder)) from None
        except OSError as exc:
            os.close(fd)
            raise FolderLockedError(f"cannot lock {folder}: {exc.strerror or exc}") from None
        if _same_file(fd, path):  # not a file its last holder removed as it let go
            break
        os.close(fd)
    else:
        raise FolderLockedError(f"cannot lock {folder}: its lock file keeps changing")
    command = Path(prog or (sys.argv[0] if sys.argv and sys.argv[0] else "python")).name
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()} {command}\n".encode(), 0)
    _HELD[key] = [fd, 1]


def release_lock(folder: str | Path) -> None:
    """Let go of ``folder``'s lock taken by :func:`acquire_lock` (its file removed with the last)."""
    key = _key(Path(folder))
    held = _HELD.get(key)
    if held is None:
        return
    held[1] -= 1
    if held[1] > 0:
        return
    del _HELD[key]
    fd, path = held[0], Path(folder) / LOCK_FILE
    try:
        if _same_file(fd, path):
            path.unlink()
    except OSError:
        pass
    os.close(fd)


def holds_lock(folder: str | Path) -> bool:
    """Whether this process holds ``folder``'s lock."""
    return _key(Path(folder)) in _HELD


@contextlib.contextmanager
def folder_lock(folder: str | Path, prog: str | None = None, create: bool = True) -> Iterator[Path]:
    """Hold an exclusive advisory lock on ``folder`` while the block runs.

    ``folder`` is made first (with ``create``; its parents too; removed again if it is left
    empty). The lock is an ``fcntl.flock``
    on ``folder/``:data:`LOCK_FILE`, which records this process's pid and ``prog``; it dies with
    the process, so a killed writer's lock is taken over by the next. Re-entrant within one
    process.

    Raises:
        FolderLockedError: another live process holds it (one line naming its pid).

    >>> import tempfile
    >>> folder = Path(tempfile.mkdtemp()) / "out"
    >>> with folder_lock(folder, "demo"):
    ...     lock_holder(folder) is None, (folder / LOCK_FILE).read_text().split()[1]
    (True, 'demo')
    >>> folder.exists()  # made for the lock and left empty
    False
    """
    folder = Path(folder)
    made = create and not folder.exists()
    if create:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise FolderLockedError(f"cannot make {folder}: {exc.strerror or exc}") from None
    try:
        acquire_lock(folder, prog)
    except FolderLockedError:
        if made:
            _remove_if_empty(folder)
        raise
    try:
        yield folder
    finally:
        outer = _HELD.get(_key(folder), [0, 1])[1] > 1
        release_lock(folder)
        if made and not outer:  # a folder made for the lock and left empty is removed
            _remove_if_empty(folder)


def _remove_if_empty(folder: Path) -> None:
    with contextlib.suppress(OSError):
        folder.rmdir()


def _entries(folder: Path) -> list[Path]:
    """What ``folder`` holds, its lock file aside."""
    return [p for p in folder.iterdir() if p.name != LOCK_FILE]


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary sibling of ``path`` to write to; moved onto ``path`` when the block ends.

    The sibling keeps ``path``'s suffix (``.model.<pid>.tmp.zip`` for ``model.zip``), so writers
    that pick a format by the name (``np.savez``, ``model.save``, ``fig.savefig``) write the same
    thing. If the block raises, the sibling is removed and ``path`` is untouched.

    >>> import tempfile
    >>> target = Path(tempfile.mkdtemp()) / "table.md"
    >>> with atomic_path(target) as tmp:
    ...     _ = tmp.write_text("| a |")
    >>> target.read_text()
    '| a |'
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8, or bytes) to ``path`` atomically (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        if isinstance(data, bytes):
            tmp.write_bytes(data)
        else:
            tmp.write_text(data, encoding="utf-8")
    return Path(path)


def _path_error(folder: Path, exc: BaseException) -> RunExistsError:
    """The one-line :class:`RunExistsError` of a path the OS refuses to look at (a loop of
    symbolic links, a name longer than the file system allows)."""
    shown = str(folder)
    if len(shown) > 120:
        shown = f"{shown[:100]}... ({len(shown)} characters)"
    if isinstance(exc, RuntimeError) or getattr(exc, "errno", None) == errno.ELOOP:  # 3.11's resolve()
        return RunExistsError(f"cannot write {shown}: it goes through a loop of symbolic links")
    if getattr(exc, "errno", None) == errno.ENAMETOOLONG:
        return RunExistsError(f"cannot write {shown}: a name in it is longer than the file system "
                              "allows (File name too long)")
    return RunExistsError(f"cannot write {shown}: {getattr(exc, 'strerror', None) or exc}")


def overlapping_input(folder: str | Path, inputs=()) -> Path | None:
    """The first input of the command (:func:`command_inputs`) that ``folder`` is, contains or
    lies inside, else ``None``."""
    resolved = Path(folder).resolve()
    for path in command_inputs(inputs):
        source = path.resolve()
        if resolved == source or resolved in source.parents or source in resolved.parents:
            return path
    return None


def check_output(folder: str | Path, force: bool = False, inputs=()) -> None:
    """Raise :class:`RunExistsError` now if :func:`new_folder` would refuse ``folder`` (so a
    command can say so before any work).

    Also refuses a path whose nearest existing parent is not a writable folder (a file, or
    ``/proc``), naming it, a path the OS cannot follow (a loop of symbolic links, a name longer
    than the file system allows), and an output that is, contains or lies inside an input of
    the command (:func:`command_inputs`: ``inputs``, the paths its command line names and the
    files of the systems it imported; ``--force`` would delete its own input first).
    """
    folder = Path(folder)
    try:
        _check_output(folder, force, inputs)
    except (OSError, RuntimeError) as exc:
        if isinstance(exc, FileExistsError):  # RunExistsError and FolderLockedError
            raise
        raise _path_error(folder, exc) from None


def _check_output(folder: Path, force: bool, inputs) -> None:
    """:func:`check_output`'s checks."""
    if str(folder) in ("", "."):
        raise RunExistsError(f"refuses --out {str(folder)!r}: it is the current directory; "
                             "name a new folder")
    clash = overlapping_input(folder, inputs)
    if clash is not None:
        raise RunExistsError(f"--out {folder} is, contains or lies inside the input {clash}; "
                             "write the output elsewhere")
    if folder.is_dir() and not folder.is_symlink():
        holder = lock_holder(folder)
        if holder is not None:
            raise FolderLockedError(_locked_message(folder, holder))
    if folder.exists() and (not folder.is_dir() or _entries(folder)):
        if not force:
            raise RunExistsError(f"{folder} already exists; choose a new --out or pass --force")
        reason = _refuse_to_replace(folder)
        if reason is not None:
            raise RunExistsError(f"--force refuses to replace it: {reason}")
    if folder.is_symlink() and not folder.exists():
        try:
            os.stat(folder)  # ELOOP: a loop
        except FileNotFoundError:
            raise RunExistsError(f"cannot write {folder}: it is a symbolic link to a missing "
                                 f"{os.readlink(folder)}") from None
    parent = folder if folder.is_dir() else folder.parent
    while not parent.exists():
        if parent.is_symlink():
            os.stat(parent)
        parent = parent.parent
    if not parent.is_dir():
        raise RunExistsError(f"cannot write {folder}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK) or _is_virtual(parent):
        raise RunExistsError(f"cannot write {folder}: {parent} is not writable")


def _is_virtual(path: Path) -> bool:
    """Whether ``path`` lies on a kernel file system (``/proc``, ``/sys``) where nothing can be
    made even as root."""
    resolved = path.resolve()
    return any(resolved == Path(p) or Path(p) in resolved.parents for p in ("/proc", "/sys"))


def _refuse_to_replace(folder: Path) -> str | None:
    """Why ``folder`` must not be deleted by ``--force`` (``None``: it may be)."""
    resolved = folder.resolve()
    cwd, home = Path.cwd().resolve(), Path.home().resolve()
    if (resolved == Path(resolved.anchor) or resolved in (home, cwd) or resolved in cwd.parents
            or resolved in home.parents):
        return (f"{folder} is the root, the home directory or a parent of it, or the working "
                "directory or a parent of it")
    if not folder.is_dir():
        return f"{folder} is a file, not a folder parkour-gym made"
    if folder.is_symlink():
        return f"{folder} is a symbolic link; --force replaces only a folder itself"
    if not (folder / MARKER_FILE).is_file():
        return (f"{folder} was not made by parkour-gym (it has no {MARKER_FILE} marker); "
                "delete it yourself or choose another --out")
    device = folder.stat().st_dev
    for root, dirs, files in os.walk(folder):
        holder = lock_holder(root) if LOCK_FILE in files else None
        if holder is not None:
            return f"{root} inside it is in use by another process ({holder})"
        for name in dirs:
            inner = Path(root) / name
            if os.path.ismount(inner) or inner.stat().st_dev != device:
                return f"{inner} inside it is a mount point (another file system)"
    return None


def not_a_file(path: str | Path) -> str | None:
    """Why ``path`` cannot be read as a file someone gave (``None``: it is a regular file): "no
    such file", "is a folder, not a file" or "is not a regular file" (a device such as
    ``/dev/zero``, a pipe, a socket), so a message names what is really wrong."""
    path = Path(path)
    if path.is_file():
        return None
    if path.is_dir():
        return "is a folder, not a file"
    return "is not a regular file" if path.exists() else "no such file"


#: How deep the JSON files of run folders, evaluations and datasets may nest: the project's own
#: nest a few levels; a deeper one (``[[[...]]]`` 200000 times) is refused before it is parsed,
#: not a RecursionError from the decoder.
MAX_JSON_DEPTH = 100

_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_JSON_BRACKETS = re.compile(r"[\[{]+|[\]}]+")


class JSONTooDeep(ValueError):
    """A JSON document nested deeper than :data:`MAX_JSON_DEPTH` (a ``ValueError``, as
    ``json.JSONDecodeError`` is, so each reader's one-line error names its file)."""


def load_json(path: str | Path):
    """The JSON file ``path``, parsed, refused with :class:`JSONTooDeep` if it nests deeper than
    :data:`MAX_JSON_DEPTH` (counted before parsing: brackets outside strings).

    Raises:
        OSError, UnicodeDecodeError: as ``Path.read_text``; ``ValueError`` (``JSONDecodeError``
        or :class:`JSONTooDeep`) for what is not JSON.
    """
    text = Path(path).read_text()
    depth = deepest = 0
    for run in _JSON_BRACKETS.finditer(_JSON_STRING.sub("", text)):
        depth += len(run.group()) if run.group()[0] in "[{" else -len(run.group())
        deepest = max(deepest, depth)
    if deepest > MAX_JSON_DEPTH:
        raise JSONTooDeep(f"it nests {deepest} levels deep, more than MAX_JSON_DEPTH = "
                          f"{MAX_JSON_DEPTH}; refused")
    return json.loads(text)


def read_marker(folder: str | Path) -> dict | None:
    """The marker of ``folder`` (``{"kind", "version"}``), or ``None`` if it has none or it is
    not a JSON object."""
    path = Path(folder) / MARKER_FILE
    try:
        marker = load_json(path)
    except (OSError, ValueError):
        return None
    return marker if isinstance(marker, dict) else None


def new_folder(folder: str | Path, force: bool = False, kind: str = "output", inputs=()) -> Path:
    """Create an output folder that must not hold anything yet, marked as the project's.

    The folder gets :data:`MARKER_FILE` (``{"kind": kind, "version": 1}``). An existing empty
    folder is used as it is.

    Raises:
        RunExistsError: if ``folder`` exists and is not empty, unless ``force``; with ``force``,
            if it is not a folder this project made (no marker), or is ``""``, ``.``, the
            working directory or a parent of it, the home directory or a parent of it, ``/``,
            a symbolic link or a folder with a mount point inside: nothing is deleted then.
            Also if it cannot be written or is, holds or lies in one of ``inputs``
            (:func:`check_output`).
        FolderLockedError: if another live process holds its lock (:func:`folder_lock`), even
            with ``force``. A lock this process holds is kept (the rest is replaced).
    """
    folder = Path(folder)
    check_output(folder, force, inputs)
    if folder.exists() and _entries(folder):
        if holds_lock(folder):
            for entry in _entries(folder):
                if entry.is_dir() and not entry.is_symlink():
                    shutil.rmtree(entry)
                else:
                    entry.unlink()
        else:
            shutil.rmtree(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _path_error(folder, exc) from None
    mark(folder, kind)
    return folder


def mark(folder: str | Path, kind: str) -> None:
    """Write ``folder``'s marker (:data:`MARKER_FILE`) of ``kind``."""
    atomic_write(Path(folder) / MARKER_FILE,
                 json.dumps({"kind": kind, "version": MARKER_VERSION}) + "\n")


#: The ``errno`` of a write refused for want of space: a full disk, an exhausted quota.
DISK_FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is a write refused for want of space (:data:`DISK_FULL_ERRNOS`)."""
    return isinstance(exc, OSError) and exc.errno in DISK_FULL_ERRNOS


class DiskFullError(Exception):
    """The disk filled while a command saved its results; the message (one line) says what was
    kept whole and what was not saved."""
