"""Systems from outside the package: modules that register their own tasks, loaded by every command.

A system of your own is a module that calls :func:`parkour_gym.tasks.register_task` on import
(``docs/systems.md``, "Your own system through every command"). Three ways load it:

* ``--import MODULE`` on every ``parkour-*`` command (repeatable): a dotted module name found on
  ``sys.path`` (``PYTHONPATH``), or the path of a ``.py`` file. The command imports it before it
  reads any task or environment id (:func:`import_systems`);
* the environment variable :data:`IMPORT_VARIABLE` (``PARKOUR_GYM_IMPORT``): the same names,
  ``os.pathsep``-separated, imported by ``import parkour_gym``. :func:`import_systems` appends
  to it, so every process a command starts (SB3's ``SubprocVecEnv`` workers, ``parkour-tune``'s
  trials, benchmark subprocesses) loads the same systems;
* an installed package's entry points in the group :data:`ENTRY_POINT_GROUP`
  (``parkour_gym.systems``), each loaded by ``import parkour_gym``::

      [project.entry-points."parkour_gym.systems"]
      my_robot = "my_package.my_robot"

  A plugin that fails to load (an exception, or ``sys.exit`` at import) is one
  :class:`PluginWarning` line, not a failed import.

Every module is imported once per process: a ``.py`` file under the module name of its stem
(``tests/outside_system.py`` is ``outside_system``), so that its objects pickle by name.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import os
import sys
import warnings
from collections.abc import Iterable
from pathlib import Path
from types import ModuleType

from parkour_gym.files import not_a_file, note_system_file

#: The environment variable of the modules every process imports with ``parkour_gym``.
IMPORT_VARIABLE = "PARKOUR_GYM_IMPORT"

#: The entry-point group of installed packages' systems.
ENTRY_POINT_GROUP = "parkour_gym.systems"

#: How an unknown task or environment id says to load another.
IMPORT_HINT = "load your own system's module with --import MODULE"

#: Import key (a file's resolved path, or a dotted name) -> the module.
_IMPORTED: dict[str, ModuleType] = {}


class SystemImportError(ValueError):
    """An ``--import`` module that cannot be imported; the message is one line naming it."""


class PluginWarning(RuntimeWarning):
    """An installed ``parkour_gym.systems`` entry point, or a :data:`IMPORT_VARIABLE` module,
    that failed to load."""


def _is_path(name: str) -> bool:
    return name.endswith(".py") or os.sep in name or (os.altsep is not None and os.altsep in name)


def _key(name: str) -> str:
    """What identifies ``name`` across processes: a file's absolute path, or the dotted name."""
    return str(Path(name).expanduser().resolve()) if _is_path(name) else name


def _import_file(path: Path, name: str) -> ModuleType:
    """Import the file ``path`` (given as ``name``) under the module name of its stem."""
    reason = not_a_file(path)
    if reason == "no such file":
        raise SystemImportError(f"--import {name}: no such file ({path})")
    if reason is not None:  # a folder, /dev/zero: say so, not "no such file"
        raise SystemImportError(f"--import {name}: {path} {reason.replace('a file', 'a .py file')}")
    if path.suffix != ".py":
        raise SystemImportError(f"--import {name}: not a .py file")
    module_name = path.stem
    if not module_name.isidentifier():
        raise SystemImportError(f"--import {name}: {module_name!r} is not a module name")
    loaded = sys.modules.get(module_name)
    if loaded is not None:
        if Path(getattr(loaded, "__file__", "") or "").resolve() == path:
            return loaded
        raise SystemImportError(f"--import {name}: a module named {module_name!r} is already "
                                f"imported from {getattr(loaded, '__file__', None) or 'elsewhere'}")
    try:
        installed = importlib.util.find_spec(module_name)
    except (ImportError, ValueError):
        installed = None
    if installed is not None and Path(installed.origin or ".").resolve() != path:
        raise SystemImportError(f"--import {name}: its module name {module_name!r} is the installed "
                                f"module {module_name} ({installed.origin or 'a namespace package'}), "
                                "which it would hide; rename the file")
    spec = importlib.util.spec_from_file_location(module_name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[module_name]
        raise
    return module


def import_system(name: str) -> ModuleType:
    """Import one system module (once per process) and return it.

    Args:
        name: a dotted module name on ``sys.path`` (``my_package.my_robot``) or the path of a
            ``.py`` file (absolute or relative to the current directory).

    Raises:
        SystemImportError: one line naming the module and what went wrong (not found, or the
            exception its code raised).
    """
    name = str(name).strip()
    if not name:
        raise SystemImportError("--import needs a module name or a .py path, got ''")
    key = _key(name)
    if key in _IMPORTED:
        return _IMPORTED[key]
    try:
        if _is_path(name):
            module = _import_file(Path(key), name)
        else:
            module = importlib.import_module(name)
    except SystemImportError:
        raise
    except ModuleNotFoundError as exc:
        if exc.name is not None and name.startswith(exc.name):
            raise SystemImportError(f"--import {name}: no module named {exc.name!r} on sys.path (give a "
                                    "file's path, e.g. ./my_system.py, or set PYTHONPATH)") from exc
        raise SystemImportError(f"--import {name}: {type(exc).__name__}: {exc}") from exc
    except (Exception, SystemExit) as exc:  # the module's own code failed: name it, one line
        raise SystemImportError(f"--import {name}: {_failure(exc)}") from exc
    _IMPORTED[key] = module
    if getattr(module, "__file__", None):
        note_system_file(module.__file__)
    return module


def imported() -> tuple[str, ...]:
    """The import keys of this process's system modules, in import order (absolute paths for
    files)."""
    return tuple(_IMPORTED)


def import_systems(names: Iterable[str]) -> list[ModuleType]:
    """Import every module of ``names`` (:func:`import_system`) and record it in
    :data:`IMPORT_VARIABLE`, so that the processes this one starts import it too.

    Raises:
        SystemImportError: for the first that cannot be imported (nothing after it is imported).
    """
    modules = []
    for name in names:
        modules.append(import_system(name))
        _record(_key(str(name).strip()))
    return modules


def _record(key: str) -> None:
    present = [v for v in os.environ.get(IMPORT_VARIABLE, "").split(os.pathsep) if v]
    if key not in present:
        os.environ[IMPORT_VARIABLE] = os.pathsep.join([*present, key])


def _failure(exc: BaseException) -> str:
    """``Type: first line of its message`` of a module's failed import (a ``SystemExit`` says
    its code: ``sys.exit("...")`` at import)."""
    text = str(exc).strip()
    if isinstance(exc, SystemExit):
        return f"it called sys.exit({exc.code!r}) at import"
    return f"{type(exc).__name__}: {text.splitlines()[0] if text else ''}"


def _warn(message: str) -> None:
    # filename without a source line: the warning prints as one line
    warnings.warn_explicit(message, PluginWarning, filename="parkour_gym", lineno=0)


def load_plugins() -> None:
    """Load the installed :data:`ENTRY_POINT_GROUP` entry points, then the modules of
    :data:`IMPORT_VARIABLE` (``import parkour_gym`` calls this once). Each failure is one
    :class:`PluginWarning`; the others still load."""
    for entry_point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            entry_point.load()
        except (Exception, SystemExit) as exc:  # sys.exit at import too: not every command's end
            _warn(f"the {ENTRY_POINT_GROUP} plugin {entry_point.name!r} ({entry_point.value}) "
                  f"failed to load: {_failure(exc)}")
    for name in os.environ.get(IMPORT_VARIABLE, "").split(os.pathsep):
        if name:
            try:
                import_system(name)
            except SystemImportError as exc:
                _warn(f"{IMPORT_VARIABLE}: {exc}")
