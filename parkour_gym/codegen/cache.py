"""Where the generated kernels are kept, and loading them (numpy's, then numba's compiled).

The sources are written to a cache folder (``$PARKOUR_GYM_CACHE``, else
``$XDG_CACHE_HOME/parkour-gym`` or ``~/.cache/parkour-gym``; a temporary folder if that is not
writable) under a name keyed by the source of the module that defines the system, the code
generator's own sources and the choice of controls, so a changed definition regenerates and an
unchanged one is imported without sympy. The files are ordinary, readable Python
(:attr:`parkour_gym.symbolic.SymbolicSystem.kernel_path` names the file).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
import tempfile
from pathlib import Path

#: Bump when the generated code's conventions change (it is part of the cache key too).
FORMAT_VERSION = 3

#: The code generator's sources as imported (read once: a process keeps the key of the code it
#: runs even if the files change on disk meanwhile).
_OWN_SOURCE = b"".join(path.read_bytes() for path in sorted(Path(__file__).parent.glob("*.py")))

#: Set to a non-empty value to use the numpy kernels even where numba is installed.
NO_NUMBA_VARIABLE = "PARKOUR_GYM_NO_NUMBA"

#: Why the compiled kernels of a module name are not used (``load_compiled`` returned None).
COMPILE_FAILURES: dict[str, str] = {}


def cache_folder() -> Path:
    """Where generated kernels are kept (created if needed)."""
    root = os.environ.get("PARKOUR_GYM_CACHE")
    if root:
        folder = Path(root)
    else:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        folder = Path(base) / "parkour-gym"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_text("")
        probe.unlink()
    except OSError:
        folder = Path(tempfile.gettempdir()) / f"parkour-gym-{os.getuid()}"
        folder.mkdir(parents=True, exist_ok=True)
    return folder


def cache_key(spec, controls: tuple[str, ...]) -> str:
    """A digest of everything the generated kernels depend on."""
    digest = hashlib.sha256()
    digest.update(inspect.getsource(sys.modules[spec.equations.__module__]).encode())
    digest.update(_OWN_SOURCE)
    digest.update(repr((FORMAT_VERSION, spec.name, controls)).encode())
    return digest.hexdigest()[:16]


def _module_name(spec, controls: tuple[str, ...]) -> str:
    return f"parkour_gym_kernels_{spec.name.replace('-', '_')}_{cache_key(spec, controls)}"


def _import(name: str, path: Path):
    module_spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(module_spec)
    sys.modules[name] = module  # before running it: numba's cache finds the module by name
    try:
        module_spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _generated(spec, controls: tuple[str, ...]) -> Path:
    """The numpy kernels' file, with the compiled kernels' file beside it, generated on a miss."""
    from parkour_gym.codegen import generate_sources

    name = _module_name(spec, controls)
    path = cache_folder() / f"{name}.py"
    compiled = path.with_name(f"{name}_compiled.py")
    if not path.exists() or not compiled.exists():
        sources = generate_sources(spec, controls)
        for target, source in ((compiled, sources[1]), (path, sources[0])):
            tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
            tmp.write_text(source)
            os.replace(tmp, target)  # atomic: concurrent generators write the same text
    return path


def load_kernels(spec, controls: tuple[str, ...]):
    """The generated numpy kernel module of ``spec`` with ``controls``, generating it on a miss."""
    name = _module_name(spec, controls)
    if name in sys.modules:
        return sys.modules[name]
    return _import(name, _generated(spec, controls))


def load_compiled(spec, controls: tuple[str, ...]):
    """The numba-compiled kernels of ``spec`` with ``controls`` (``@njit(cache=True)``), or
    ``None`` where they cannot be used: numba missing, ``$PARKOUR_GYM_NO_NUMBA`` set, or a
    kernel that does not compile (the reason is kept in :data:`COMPILE_FAILURES` and warned
    about once). The callers then use
    :func:`load_kernels`' numpy kernels, generated from the same expressions.

    The step's kernels (``flight``, ``impact``, ``start_state``, ``step_batch``) are compiled,
    or loaded from numba's cache beside the source, here; the derivatives on first use.
    """
    name = _module_name(spec, controls) + "_compiled"
    if name in sys.modules or name in COMPILE_FAILURES:
        return sys.modules.get(name)
    if os.environ.get(NO_NUMBA_VARIABLE):
        return None
    if importlib.util.find_spec("numba") is None:
        return None
    path = _generated(spec, controls).with_name(f"{name}.py")
    try:
        module = _import(name, path)
        module.warm_up()
    except Exception as err:  # numba's typing and lowering errors have no common base
        sys.modules.pop(name, None)
        COMPILE_FAILURES[name] = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        import warnings

        warnings.warn(f"{spec.name}: the compiled kernels failed ({COMPILE_FAILURES[name]}); "
                      "using the numpy kernels", RuntimeWarning, stacklevel=2)
        return None
    return module
