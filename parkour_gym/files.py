"""The project's output files and folders: atomic writes, and the marker that lets ``--force``
replace only what the project made.

Every command that writes results (``parkour-train``, ``parkour-eval``, ``parkour-compare``,
``parkour-paper``, ...) writes into a folder made by :func:`new_folder`, which carries
:data:`MARKER_FILE` (``{"kind": ..., "version": 1}``). ``--force`` deletes an existing folder only
if it carries that marker, and never ``""``, ``.``, the working directory or a parent of it, the
home directory or a parent of it, ``/``, a symbolic link, a folder with a mount point inside, nor
an output that is, holds or lies in an input of the same command (:func:`check_output` says so
before any work).

Every file is written to a temporary sibling and moved into place with :func:`os.replace`
(:func:`atomic_write`, :func:`atomic_path`), so an interrupted write never leaves a half file
where a good one was: the old file or the new one, nothing in between.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

#: The marker file every output folder of the project carries: its kind and format version.
MARKER_FILE = ".parkour-gym.json"
#: The marker's format version.
MARKER_VERSION = 1


class RunExistsError(FileExistsError):
    """The output folder already holds something (pass ``force`` to replace a project folder)."""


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


def check_output(folder: str | Path, force: bool = False, inputs=()) -> None:
    """Raise :class:`RunExistsError` now if :func:`new_folder` would refuse ``folder`` (so a
    command can say so before any work).

    Also refuses a path whose nearest existing parent is not a writable folder (a file, or
    ``/proc``), naming it, and an output that is, contains or lies inside one of ``inputs``
    (the paths the same command reads: ``--force`` would delete its own input first).
    """
    folder = Path(folder)
    if str(folder) in ("", "."):
        raise RunExistsError(f"refuses --out {str(folder)!r}: it is the current directory; "
                             "name a new folder")
    resolved = folder.resolve()
    for path in inputs:
        source = Path(path).resolve()
        if resolved == source or resolved in source.parents or source in resolved.parents:
            raise RunExistsError(f"--out {folder} is, contains or lies inside the input {path}; "
                                 "write the output elsewhere")
    if folder.exists() and (not folder.is_dir() or any(folder.iterdir())):
        if not force:
            raise RunExistsError(f"{folder} already exists; choose a new --out or pass --force")
        reason = _refuse_to_replace(folder)
        if reason is not None:
            raise RunExistsError(f"--force refuses to replace it: {reason}")
    parent = folder if folder.is_dir() else folder.parent
    while not parent.exists():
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
    for root, dirs, _ in os.walk(folder):
        for name in dirs:
            inner = Path(root) / name
            if os.path.ismount(inner) or inner.stat().st_dev != device:
                return f"{inner} inside it is a mount point (another file system)"
    return None


def read_marker(folder: str | Path) -> dict | None:
    """The marker of ``folder`` (``{"kind", "version"}``), or ``None`` if it has none or it is
    not a JSON object."""
    path = Path(folder) / MARKER_FILE
    try:
        marker = json.loads(path.read_text())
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
    """
    folder = Path(folder)
    check_output(folder, force, inputs)
    if folder.exists() and any(folder.iterdir()):
        shutil.rmtree(folder)
    folder.mkdir(parents=True, exist_ok=True)
    mark(folder, kind)
    return folder


def mark(folder: str | Path, kind: str) -> None:
    """Write ``folder``'s marker (:data:`MARKER_FILE`) of ``kind``."""
    atomic_write(Path(folder) / MARKER_FILE,
                 json.dumps({"kind": kind, "version": MARKER_VERSION}) + "\n")
