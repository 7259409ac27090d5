"""Where the generated kernels are kept, and loading them (numpy's, then numba's compiled).

The sources are written to a cache folder under a name keyed by what they are generated from,
by content (:func:`cache_key`): the definition's equations as built (``sympy.srepr`` of the
expressions ``spec.equations`` returned, so a constant read from a data file, an environment
variable or an installed package's module enters as its value) and the spec's data, the
chosen controls, the code generator (:data:`FORMAT_VERSION` and its own sources) and the
versions of sympy, numpy and numba. Whatever changed, the key changes and the kernels are
regenerated. Computing that key imports sympy and runs ``spec.equations`` once
(:func:`~parkour_gym.codegen.derivation.built_equations`, shared with the generation). The
files are ordinary, readable Python (:attr:`parkour_gym.symbolic.SymbolicSystem.kernel_path`
names the file).

The package's own definitions (a module-level ``equations`` function of a ``parkour_gym``
module, no closure, no default arguments: every shipped system) are made of nothing but the
package's source, so their key is also found by an index (:func:`package_key`): a file
``parkour_gym_index_<name>_<package key>.txt`` holding the content key's module name, where the
package key is the digest of every ``parkour_gym/**/*.py`` as imported, the equations function's
name, the simple constants (numbers, strings, tuples of them) its code reads from its module,
the spec's data, the controls, :data:`FORMAT_VERSION` and the libraries' versions (read from
their metadata). A cached ``gym.make`` of a shipped id therefore imports neither sympy nor the
definition's equations; the first one of a package version computes the content key and writes
the index. A definition from outside the package (whose equations may read a data file or
another package's constants) is always keyed by its content.

Trust. A cached kernel file is code that every later ``gym.make`` runs, and numba's cache
beside it (``__pycache__/*.nbi``, ``*.nbc``) is pickles, so both are only as trustworthy as
the folder that holds them. A folder is used only if it is the current user's own (as ``ssh``
and pip's cache require):

* the folder and its ``__pycache__`` are owned by the current user (a symbolic link to them
  too) and not writable by group or others; the project creates them, and any missing folder
  on the path down to them, with mode ``0o700``;
* every folder above it is owned by the current user or root and not writable by group or
  others unless sticky (``/tmp``), so nobody else can rename it away and put another in its
  place.

The candidates, in order: ``$PARKOUR_GYM_CACHE`` if set; else ``$XDG_CACHE_HOME/parkour-gym``
(``~/.cache/parkour-gym``), then ``$TMPDIR/parkour-gym-<uid>``. A candidate that fails a check
is refused; where none passes, a private folder of this process (``tempfile.mkdtemp``, removed
at exit: the kernels are regenerated in every process), and where even that cannot be made, or
a write fails (a full disk), the kernels are compiled in memory (numba without its cache). A
refusal or a fallback is one ``RuntimeWarning`` line, once per process. The numba cache lives
in ``__pycache__`` inside the checked folder, so the checks protect it; where
``$NUMBA_CACHE_DIR`` is set numba keeps it there instead, outside these checks.

Integrity. Each generated file's first line records the sha256 of the rest of it, and a file
is imported only from the bytes read and checked (never read twice): a file whose content does
not match (changed after generation, truncated, empty, garbage) is regenerated, never
imported. Files are written to a temporary file in the same folder, fsynced and renamed over
the target (``os.replace``); the temporary file is removed on any error, so a full disk leaves
nothing behind. The bytecode of a checked source is kept in ``__pycache__`` too
(``<name>.<digest>.<tag>.code``, marshal data under its own sha256), so a cached start-up does
not recompile the module.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import functools
import hashlib
import importlib.metadata
import importlib.util
import inspect
import marshal
import os
import shutil
import stat
import sys
import tempfile
import threading
import time
import types
import warnings
from pathlib import Path

from parkour_gym.codegen.numba_blas import defer_blas_check

#: Bump when the generated code's conventions change (it is part of the cache key too).
FORMAT_VERSION = 5

#: The digest of the code generator's sources as imported (read once: a process keeps the key of
#: the code it runs even if the files change on disk meanwhile): this folder's, and the
#: definition types and the symbolic system that drive it.
_OWN_DIGEST = hashlib.sha256(b"".join(path.read_bytes() for path in (
    *sorted(Path(__file__).parent.glob("*.py")), Path(__file__).parents[1] / "definition.py",
    Path(__file__).parents[1] / "symbolic.py"))).digest()

#: The package's folder, and the digest of its sources as imported (:func:`package_key`).
_PACKAGE = Path(__file__).resolve().parents[1]
_PACKAGE_DIGEST = hashlib.sha256(b"".join(
    path.relative_to(_PACKAGE).as_posix().encode() + b"\0" + path.read_bytes()
    for path in sorted(_PACKAGE.rglob("*.py")))).digest()

#: Set to a non-empty value to use the numpy kernels even where numba is installed.
NO_NUMBA_VARIABLE = "PARKOUR_GYM_NO_NUMBA"

#: Why the compiled kernels of a module name are not used (``load_compiled`` returned None).
COMPILE_FAILURES: dict[str, str] = {}

#: The first line of every generated file: the sha256 (hex) of the bytes after that line.
STAMP_PREFIX = b"# parkour-gym generated kernels; sha256 of the lines below: "

_UID = os.geteuid() if hasattr(os, "geteuid") else None  # who owns what this process makes
#: This process's private fallback folder (``tempfile.mkdtemp``), made on first need.
_PROCESS_FOLDER: list[Path] = []
#: The generated sources of a module name (stamped bytes of the numpy and the compiled module),
#: kept so that a second regeneration in one process does not run sympy again.
_SOURCES: dict[str, tuple[bytes, bytes]] = {}
_WARNED: list[str] = []
#: Cache folders (real paths) refused in this process for a file in them, with why.
_DISTRUSTED: dict[str, str] = {}
#: ``(folder, module name)`` of the compiled modules imported from a cache folder: numba's files
#: of them are made not writable by group or others at exit (:func:`_tighten`).
_NUMBA_MODULES: list[tuple[Path, str]] = []


#: Seconds a first use (sympy's generation, a numba compilation) runs before a line says so.
PROGRESS_AFTER = 1.0


@contextlib.contextmanager
def progress(what: str):
    """Say on stderr, where it is a terminal, that ``what`` is under way once it has run
    :data:`PROGRESS_AFTER` seconds, and how long it took when it ends; nothing when it is quicker
    or stderr is not a terminal (a pipe's reader, a log, the tests see only the results)."""
    stream = sys.stderr
    if stream is None or not stream.isatty():
        yield
        return
    start = time.perf_counter()
    said = []

    def say():
        said.append(True)
        print(f"parkour-gym: {what} ...", file=stream, flush=True)

    timer = threading.Timer(PROGRESS_AFTER, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()
        timer.join()
        if said:
            print(f"parkour-gym: {what}: done in {time.perf_counter() - start:.1f} s", file=stream,
                  flush=True)


#: The numba listener of :func:`_watch_numba`, once installed.
_COMPILE_LISTENER: list = []


def _watch_numba() -> None:
    """Put every outermost numba compilation of this process (a kernel's first call without a
    cached machine code: the step's, a planner's, the compiled solver's) under
    :func:`progress`, naming the kernel. Installed once, when compiled kernels are first loaded."""
    if _COMPILE_LISTENER:
        return
    from numba.core import event

    class Compiling(event.Listener):
        def __init__(self):
            self.open: list = []

        def on_start(self, ev):
            if not self.open:
                name = getattr(ev.data["dispatcher"].py_func, "__name__", "a kernel")
                said = progress(f"numba compiles {name} (its first use; cached for the next "
                                "process)")
                said.__enter__()
                self.open.append(said)
            else:
                self.open.append(None)

        def on_end(self, ev):
            said = self.open.pop() if self.open else None
            if said is not None:
                said.__exit__(None, None, None)

    _COMPILE_LISTENER.append(Compiling())
    event.register("numba:compile", _COMPILE_LISTENER[0])


def _warn_line(message: str) -> None:
    """``message`` as a ``RuntimeWarning`` of one line (no source line printed under it)."""
    warnings.warn_explicit(message, RuntimeWarning, __file__, 0, module=__name__)


def _warn_once(message: str) -> None:
    if message not in _WARNED:
        _WARNED.append(message)
        _warn_line(message)


# -- the folder ----------------------------------------------------------------------------------

def _refusal(path: Path, *, own: bool) -> str | None:
    """Why ``path`` may not hold (``own``) or lie above (not ``own``) the cache, or None."""
    if _UID is None:  # no POSIX owners (Windows): the user's profile folders are private
        return None
    st = os.lstat(path)
    if stat.S_ISLNK(st.st_mode):
        if st.st_uid not in (_UID, 0):
            return f"{path} is a symbolic link owned by uid {st.st_uid}"
        st = os.stat(path)
    if not stat.S_ISDIR(st.st_mode):
        return f"{path} is not a folder"
    if own:
        if st.st_uid != _UID:
            return f"{path} is owned by uid {st.st_uid}, not by you (uid {_UID})"
        if st.st_mode & 0o022:
            return f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):#o})"
    else:
        if st.st_uid not in (_UID, 0):
            return f"{path}, above the cache, is owned by uid {st.st_uid}"
        if st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
            return (f"{path}, above the cache, is writable by group or others and not sticky "
                    f"(mode {stat.S_IMODE(st.st_mode):#o})")
    return None


def _make_private(folder: Path) -> tuple[str, bool] | None:
    """Create ``folder`` (mode 0o700, with any missing parents) and its ``__pycache__`` if
    needed; None if it is fit to hold the cache, else why not (one line) and whether that is
    about trust (someone else's, open to others) rather than a folder that cannot be written."""
    try:
        folder = Path(os.path.abspath(folder))
        missing = []
        for path in (folder, *folder.parents):
            if os.path.lexists(path):
                break
            missing.append(path)
        for path in reversed(missing):
            with contextlib.suppress(FileExistsError):
                path.mkdir(mode=0o700)
        above = dict.fromkeys((*folder.parents, *Path(os.path.realpath(folder)).parents))
        for path, own in ((folder, True), *((parent, False) for parent in above)):
            problem = _refusal(path, own=own)
            if problem:
                return problem, True
        pycache = folder / "__pycache__"
        with contextlib.suppress(FileExistsError):
            pycache.mkdir(mode=0o700)
        problem = _refusal(pycache, own=True)
        if problem:
            return problem, True
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".probe-")  # root passes os.access
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        return f"{folder} cannot be written ({err.strerror or err})", False
    return None


def _process_folder() -> Path | None:
    """This process's private folder (``tempfile.mkdtemp``: mode 0o700, a random name, removed
    at exit), or None where none can be made."""
    if not _PROCESS_FOLDER:
        try:
            folder = Path(tempfile.mkdtemp(prefix=f"parkour-gym-{_UID}-"))
        except OSError:
            return None
        if _make_private(folder) is not None:
            shutil.rmtree(folder, ignore_errors=True)
            return None
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        _PROCESS_FOLDER.append(folder)
    return _PROCESS_FOLDER[0]


def _candidates() -> list[tuple[Path, bool]]:
    """The cache folders to try, in order, each with whether it was asked for by name."""
    root = os.environ.get("PARKOUR_GYM_CACHE")
    if root:
        return [(Path(root), True)]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [(Path(base) / "parkour-gym", False),
            (Path(tempfile.gettempdir()) / f"parkour-gym-{_UID}", False)]


def _worst(refusals: list[tuple[str, bool]]) -> str:
    """The refusal to name: the first about trust, else the first."""
    return next((problem for problem, about_trust in refusals if about_trust), refusals[0][0])


def _usable_folder() -> Path | None:
    """The first candidate fit to hold the cache, else this process's private folder, else
    None (compile in memory); a refusal worth saying is one warning line a process."""
    refusals = []
    for folder, explicit in _candidates():
        refusal = _make_private(folder)
        if refusal is None and os.path.realpath(folder) in _DISTRUSTED:
            refusal = (_DISTRUSTED[os.path.realpath(folder)], True)
        if refusal is None:
            # the default folder merely not writable (a read-only home) is not worth a
            # warning; one owned by someone else or open to others is
            if any(about_trust for _, about_trust in refusals):
                _warn_once(f"parkour-gym: kernel cache refused: {_worst(refusals)}; "
                           f"using {folder}")
            return folder
        refusals.append((refusal[0], refusal[1] or explicit))
    fallback = _process_folder()
    if fallback is not None and os.path.realpath(fallback) in _DISTRUSTED:
        fallback = None
    where = (f"this process's private folder {fallback} (regenerated in every process)"
             if fallback else "kernels compiled in memory (not cached)")
    _warn_once(f"parkour-gym: kernel cache refused: {_worst(refusals)}; using {where}")
    return fallback


def cache_folder() -> Path:
    """Where generated kernels are kept (created if needed): the first candidate folder that is
    the current user's own and closed to others, else this process's private folder (see the
    module's docstring); ``OSError`` where there is none (the kernels are then compiled in
    memory)."""
    folder = _usable_folder()
    if folder is None:
        raise OSError(errno.EACCES, "no private folder for the parkour-gym kernel cache")
    return folder


# -- the files -----------------------------------------------------------------------------------

def _file_refusal(path: Path) -> str | None:
    """Why the file ``path`` in a cache folder may not be read, or None (also where it does not
    exist): it must be a regular file (not a symbolic link), with one link, owned by the current
    user and not writable by group or others; whoever else wrote or could write it while the
    folder was open (a folder closed later by ``chmod 700``) could have put code in it."""
    if _UID is None:
        return None
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None
    except OSError as err:
        return f"{path} cannot be examined ({err.strerror or err})"
    if stat.S_ISLNK(st.st_mode):
        return f"{path} is a symbolic link"
    if not stat.S_ISREG(st.st_mode):
        return f"{path} is not a regular file"
    if st.st_uid != _UID:
        return f"{path} is owned by uid {st.st_uid}, not by you (uid {_UID})"
    if st.st_mode & 0o022:
        return f"{path} is writable by group or others (mode {stat.S_IMODE(st.st_mode):#o})"
    if st.st_nlink != 1:
        return f"{path} has {st.st_nlink} hard links"
    return None


def _numba_folder(folder: Path) -> Path | None:
    """Where numba keeps the cache of a module in ``folder`` if ``$NUMBA_CACHE_DIR`` moves it out
    of ``folder/__pycache__`` (numba's ``UserProvidedCacheLocator``), else None."""
    root = os.environ.get("NUMBA_CACHE_DIR")
    if not root:
        return None
    here = os.path.abspath(folder)
    return Path(root) / f"{os.path.basename(here)}_{hashlib.sha1(here.encode()).hexdigest()}"


def _untrusted(folder: Path, name: str) -> str | None:
    """Why a file that importing module ``name`` from ``folder`` would read may not be trusted,
    or None: its source, its bytecode (``__pycache__/<name>.*.code``) and numba's index and
    data files of it (``<name>.*.nbi``, ``*.nbc``, which numba unpickles), in ``__pycache__`` or
    under ``$NUMBA_CACHE_DIR`` (that folder, where it exists, is checked as the cache folder)."""
    problem = _file_refusal(folder / f"{name}.py")
    places = [folder / "__pycache__"]
    numba_folder = _numba_folder(folder)
    if numba_folder is not None:
        for path in (numba_folder.parent, numba_folder):
            with contextlib.suppress(FileNotFoundError):
                problem = problem or _refusal(path, own=True)
        places.append(numba_folder)
    for place in places:
        if problem:
            break
        try:
            entries = sorted(os.listdir(place))
        except FileNotFoundError:
            continue
        except OSError as err:
            return f"{place} cannot be listed ({err.strerror or err})"
        for entry in entries:
            if entry.startswith(f"{name}."):
                problem = problem or _file_refusal(place / entry)
    return problem


def _trusted_folder(name: str) -> Path | None:
    """The cache folder to import module ``name`` from (:func:`_usable_folder`) if every file
    of it there passes :func:`_untrusted`; else that folder is refused for the rest of the
    process (one warning line naming the file) and the next candidate, this process's private
    folder, or None (compile in memory) is tried the same way."""
    folder = _usable_folder()
    while folder is not None:
        problem = _untrusted(folder, name)
        if problem is None:
            return folder
        _DISTRUSTED[os.path.realpath(folder)] = f"{problem} (delete {folder}: it is rebuilt)"
        folder = _usable_folder()
    return None


def _tighten() -> None:
    """Take write permission for group and others off numba's files of the compiled modules
    this process imported from a cache folder (numba writes them under the umask, 0o664 under
    ``umask 002``), so that the next process's check (:func:`_file_refusal`) accepts them.
    Only files this user owns, in a folder that is the user's own and closed to others."""
    for folder, name in _NUMBA_MODULES:
        numba_folder = _numba_folder(folder)
        for place in (folder / "__pycache__", *([numba_folder] if numba_folder else [])):
            with contextlib.suppress(OSError):
                for entry in os.scandir(place):
                    if not entry.name.startswith(f"{name}."):
                        continue
                    st = entry.stat(follow_symlinks=False)
                    if stat.S_ISREG(st.st_mode) and st.st_uid == _UID and st.st_mode & 0o022:
                        os.chmod(entry.path, stat.S_IMODE(st.st_mode) & ~0o022)


atexit.register(_tighten)


def _nodes(value):
    """Every sympy object in ``value`` (nested lists, tuples, dicts, matrices), subexpressions too."""
    import sympy as sp

    if isinstance(value, sp.Basic):
        yield from sp.preorder_traversal(value)
    elif isinstance(value, sp.MatrixBase):
        for item in value:
            yield from _nodes(item)
    elif isinstance(value, dict):
        for key, item in value.items():
            yield from _nodes(key)
            yield from _nodes(item)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _nodes(item)


def _class_source(cls) -> str:
    """The source of a class that is not sympy's (a definition's own ``sympy.Function``
    subclass: its derivative or evaluation rules shape the generated code, not its name only)."""
    try:
        return inspect.getsource(cls)
    except (OSError, TypeError):
        return f"<no source: {cls.__module__}.{cls.__qualname__} {sorted(vars(cls))}>"


def _default(p) -> object:
    return f"<derived: {getattr(p.default, '__qualname__', p.default)!r}>" if callable(p.default) \
        else p.default


#: ``id(spec) -> (spec, digest)``: :func:`definition_digest` of this process (the spec kept, so
#: that its id is not reused).
_DEFINITION_DIGESTS: dict[int, tuple] = {}


def definition_digest(spec) -> bytes:
    """The sha256 of what a system's kernels are generated from in its definition, by content:
    the equations as built (``sympy.srepr`` of every field of the
    :class:`~parkour_gym.definition.Equations` that ``spec.equations`` returned on the spec's
    symbols: a constant read from a file or an installed package enters as its value), the
    source of any class in them that is not sympy's, and the spec's data (name, state, inputs
    with their defaults and bounds, parameters with their checks and defaults, controls, noise
    input). Computed once a process per spec, from the evaluation the generation uses too
    (:func:`~parkour_gym.codegen.derivation.built_equations`); sympy needed."""
    entry = _DEFINITION_DIGESTS.get(id(spec))
    if entry is not None and entry[0] is spec:
        return entry[1]
    import dataclasses

    import sympy as sp

    from parkour_gym.codegen.derivation import built_equations

    _, eqs = built_equations(spec)
    fields = [(f.name, getattr(eqs, f.name)) for f in dataclasses.fields(eqs)]
    digest = hashlib.sha256(sp.srepr(fields).encode())
    foreign = {cls for node in _nodes([value for _, value in fields]) for cls in type(node).__mro__
               if (cls.__module__ or "sympy").partition(".")[0] not in ("sympy", "builtins")}
    for cls in sorted(foreign, key=lambda c: (c.__module__, c.__qualname__)):
        digest.update(f"\0{cls.__module__}.{cls.__qualname__}\0{_class_source(cls)}".encode())
    digest.update(repr(_spec_data(spec)).encode())
    _DEFINITION_DIGESTS[id(spec)] = (spec, digest.digest())
    return _DEFINITION_DIGESTS[id(spec)][1]


@functools.cache
def _metadata_version(name: str) -> str:
    """The installed version of distribution ``name`` from its metadata (the library itself is
    not imported), or ``"absent"``."""
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "absent"


def _numba_version() -> str:
    """The installed numba's version (numba itself is not imported here), or ``"absent"``."""
    return _metadata_version("numba")


def library_versions() -> tuple[tuple[str, str], ...]:
    """The versions of the libraries the generated code depends on: sympy (the derivation, the
    printing), numpy and numba (what the code is written for)."""
    import numpy
    import sympy

    return (("sympy", sympy.__version__), ("numpy", numpy.__version__),
            ("numba", _numba_version()))


def _simple(value) -> bool:
    """Whether ``value`` is a constant whose ``repr`` is its content (a number, a string, None,
    or a tuple of them)."""
    if isinstance(value, tuple):
        return all(_simple(item) for item in value)
    return value is None or isinstance(value, bool | int | float | complex | str | bytes)


def _spec_data(spec) -> tuple:
    """The spec's data that its kernels depend on besides its equations (both keys hold it)."""
    return (spec.name, tuple(spec.state),
            tuple((i.name, i.default, i.bounds, i.result_key) for i in spec.inputs),
            tuple((p.name, p.check, p.symbolic, _default(p)) for p in spec.parameters),
            tuple(spec.controls), spec.noise_input)


def package_key(spec, controls: tuple[str, ...]) -> str | None:
    """The key of the index of a definition of the package's own (see the module's docstring),
    found without sympy; ``None`` for any other definition (keyed by its content only).

    The equations must be a plain module-level function of a module inside the package's folder,
    with no closure and no default arguments, found under its name in its module: its result
    is then a function of the package's sources, the constants its code reads from its module
    (their values enter the key) and sympy's version.
    """
    fn = spec.equations
    if (type(fn) is not types.FunctionType or fn.__closure__ or fn.__defaults__
            or fn.__kwdefaults__ or not fn.__module__.startswith("parkour_gym.")):
        return None
    module = sys.modules.get(fn.__module__)
    file = getattr(module, "__file__", None)
    if (file is None or fn.__globals__ is not vars(module)
            or getattr(module, fn.__qualname__, None) is not fn
            or not Path(file).resolve().is_relative_to(_PACKAGE)):
        return None
    constants = tuple((name, fn.__globals__[name]) for name in fn.__code__.co_names
                      if name in fn.__globals__ and _simple(fn.__globals__[name]))
    versions = tuple((name, _metadata_version(name)) for name in ("sympy", "numpy", "numba"))
    digest = hashlib.sha256(_OWN_DIGEST + _PACKAGE_DIGEST)
    digest.update(repr((FORMAT_VERSION, versions, tuple(controls), fn.__module__,
                        fn.__qualname__, constants, _spec_data(spec))).encode())
    return digest.hexdigest()[:16]


def _index_path(folder: Path, spec, key: str) -> Path:
    return folder / f"parkour_gym_index_{spec.name.replace('-', '_')}_{key}.txt"


def cache_key(spec, controls: tuple[str, ...]) -> str:
    """A digest of everything the generated kernels depend on, by content: the definition as
    built (:func:`definition_digest`), the chosen controls, the code generator
    (:data:`FORMAT_VERSION` and the digest of its own sources) and :func:`library_versions`.
    A different key is a different file name, so anything changed regenerates."""
    digest = hashlib.sha256(_OWN_DIGEST)
    digest.update(repr((FORMAT_VERSION, library_versions(), tuple(controls))).encode())
    digest.update(definition_digest(spec))
    return digest.hexdigest()[:16]


#: ``(id(spec), controls) -> (spec, module name)`` of this process (the spec kept, so that its
#: id is not reused).
_MODULE_NAMES: dict[tuple, tuple] = {}


def _module_name(spec, controls: tuple[str, ...]) -> str:
    """The kernel module's name, ``parkour_gym_kernels_<name>_<cache_key>``: read from the index
    of a definition of the package's own where the index is there and checked, else computed
    (sympy) and, for such a definition, written to its index."""
    entry = _MODULE_NAMES.get((id(spec), controls))
    if entry is not None and entry[0] is spec:
        return entry[1]
    prefix = f"parkour_gym_kernels_{spec.name.replace('-', '_')}_"
    key = package_key(spec, controls)
    folder = _usable_folder() if key is not None else None
    name = None
    if folder is not None:
        found = _read_checked(_index_path(folder, spec, key))
        if found is not None:
            name = found[0].partition(b"\n")[2].decode("ascii", "replace").strip()
            tail = name[len(prefix):]
            if not (name.startswith(prefix) and len(tail) == 16
                    and all(c in "0123456789abcdef" for c in tail)):
                name = None
    if name is None:
        name = prefix + cache_key(spec, controls)
        if folder is not None:
            with contextlib.suppress(OSError):  # only a speed-up: the key is computed next time
                _write_atomic(_index_path(folder, spec, key), stamped(name + "\n"))
    _MODULE_NAMES[(id(spec), controls)] = (spec, name)
    return name


def stamped(source: str) -> bytes:
    """``source`` as written to the cache: a first line with the sha256 of the rest."""
    body = source.encode()
    return STAMP_PREFIX + hashlib.sha256(body).hexdigest().encode() + b"\n" + body


def checked(data: bytes) -> str | None:
    """The sha256 recorded in the first line of ``data`` if the rest of ``data`` matches it,
    else None (changed after generation, truncated, empty, garbage, unstamped)."""
    head, newline, body = data.partition(b"\n")
    if not newline or not head.startswith(STAMP_PREFIX):
        return None
    recorded = head[len(STAMP_PREFIX):].decode("ascii", "replace")
    return recorded if recorded == hashlib.sha256(body).hexdigest() else None


def _read_checked(path: Path) -> tuple[bytes, str] | None:
    """The bytes of ``path`` and their recorded digest if it is a file to trust
    (:func:`_file_refusal`) and they pass :func:`checked`."""
    if _file_refusal(path) is not None:
        return None
    try:
        data = path.read_bytes()
    except OSError:
        return None
    digest = checked(data)
    return (data, digest) if digest else None


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder (fsync, then
    ``os.replace``: readers see the old file or the whole new one); the temporary file is
    removed on any error, which is raised."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        try:
            _write_all(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)  # concurrent generators write the same bytes
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _sources(spec, controls: tuple[str, ...]) -> tuple[bytes, bytes]:
    """The stamped sources of the numpy and the compiled module, generated once a process."""
    name = _module_name(spec, controls)
    if name not in _SOURCES:
        from parkour_gym.codegen.sources import generate_sources

        with progress(f"{spec.name}: sympy derives and prints its kernels (the first use of this "
                      "definition)"):
            _SOURCES[name] = tuple(stamped(source) for source in generate_sources(spec, controls))
    return _SOURCES[name]


def _code(data: bytes, digest: str, filename: str, folder: Path | None):
    """``data`` compiled (as ``filename``), its bytecode kept in ``folder/__pycache__``."""
    if folder is None:
        return compile(data, filename, "exec", dont_inherit=True)
    key = hashlib.sha256(f"{digest}\0{filename}\0{sys.version}".encode()).hexdigest()[:16]
    path = folder / "__pycache__" / f"{Path(filename).stem}.{key}.{sys.implementation.cache_tag}.code"
    with contextlib.suppress(OSError, ValueError, EOFError, TypeError):
        if _file_refusal(path) is not None:
            raise OSError(path)
        cached = path.read_bytes()
        payload = cached[32:]
        if len(cached) > 32 and cached[:32] == hashlib.sha256(payload).digest():
            return marshal.loads(payload)
    code = compile(data, filename, "exec", dont_inherit=True)
    payload = marshal.dumps(code)
    with contextlib.suppress(OSError):  # only a speed-up: a full disk compiles next time too
        _write_atomic(path, hashlib.sha256(payload).digest() + payload)
    return code


def _exec(name: str, code, filename: str):
    module = types.ModuleType(name)
    module.__file__ = filename
    sys.modules[name] = module  # before running it: numba's cache finds the module by name
    try:
        exec(code, module.__dict__)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _load(spec, controls: tuple[str, ...], name: str, which: int, generate: bool = True):
    """Import module ``name`` (``which`` 0: the numpy kernels, 1: the compiled ones) from the
    cache if its file passes the check, else generate it (both files) and import the generated
    bytes, from the cache folder or, where it cannot be written, from memory. A folder holding
    a file of the module that is not to be trusted (:func:`_untrusted`) is not used. Not
    ``generate``: ``None`` on a miss."""
    folder = _trusted_folder(name)
    path = folder / f"{name}.py" if folder is not None else None
    found = _read_checked(path) if path is not None else None
    if found is not None:
        data, digest = found
    elif not generate:
        return None
    else:
        sources = _sources(spec, controls)
        data = sources[which]
        digest = checked(data)
        if folder is not None:
            base = _module_name(spec, controls)
            targets = (folder / f"{base}_compiled.py", folder / f"{base}.py")
            if not _written(folder, [(target, source) for target, source
                                     in zip(targets, sources[::-1], strict=True)
                                     if target == path or _read_checked(target) is None]):
                folder = path = None
    return _import(name, data, digest, folder if path is not None else None, compiled=which == 1)


def _written(folder: Path, files: list[tuple[Path, bytes]]) -> bool:
    """Write each ``(path, data)`` atomically; ``False`` (warned about once) where the folder
    cannot be written, so the caller imports from memory."""
    try:
        for path, data in files:
            _write_atomic(path, data)
    except OSError as err:
        _warn_once(f"parkour-gym: the kernel cache {folder} cannot be written "
                   f"({err.strerror or err}); using kernels compiled in memory")
        return False
    return True


def _import(name: str, data: bytes, digest: str, folder: Path | None, *, compiled: bool):
    """Run the checked bytes ``data`` as module ``name``: from ``folder/<name>.py`` (where they
    were written) or, with ``folder`` None, from memory (numba then without its cache)."""
    if compiled:
        _watch_numba()
    if folder is None:
        filename = f"<parkour-gym kernels {name}>"
        if compiled:  # numba caches only functions with a source file
            data = data.replace(b"cache=True", b"cache=False")
        return _exec(name, compile(data, filename, "exec", dont_inherit=True), filename)
    path = folder / f"{name}.py"
    if compiled:
        _NUMBA_MODULES.append((folder, name))
    return _exec(name, _code(data, digest, str(path), folder), str(path))


def load_generated(name: str, source) -> types.ModuleType:
    """Module ``name`` generated by ``source()`` (a function returning its text) beside the
    kernels, under the same checks: imported from the cache folder if its file there passes the
    check, else generated, written (stamped, atomically) and imported; from memory where the
    folder cannot be written. ``name`` must key everything the text depends on (a digest of
    it): a file under that name is taken as it is. Raises what compiling it raises."""
    if name in sys.modules:
        return sys.modules[name]
    folder = _trusted_folder(name)
    found = _read_checked(folder / f"{name}.py") if folder is not None else None
    if found is None:
        data = stamped(source())
        digest = checked(data)
        if folder is not None and not _written(folder, [(folder / f"{name}.py", data)]):
            folder = None
    else:
        data, digest = found
    return _import(name, data, digest, folder, compiled=True)


def load_kernels(spec, controls: tuple[str, ...], generate: bool = True):
    """The generated numpy kernel module of ``spec`` with ``controls``, generating it on a miss
    (not ``generate``: ``None`` on a miss)."""
    name = _module_name(spec, controls)
    if name in sys.modules:
        return sys.modules[name]
    return _load(spec, controls, name, 0, generate)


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
    try:
        defer_blas_check()
        module = _load(spec, controls, name, 1)
        module.warm_up()
        _tighten()
    except Exception as err:  # numba's typing and lowering errors have no common base
        sys.modules.pop(name, None)
        COMPILE_FAILURES[name] = f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}"
        _warn_line(f"{spec.name}: the compiled kernels failed ({COMPILE_FAILURES[name]}); "
                   "using the numpy kernels")
        return None
    return module
