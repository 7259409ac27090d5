"""numba's BLAS check, deferred from its registries to the first kernel that needs it.

numba loads its registries once per process, before its first kernel (a cached one too), and
one of them, ``numba.np.arraymath``, asks at import whether SciPy's BLAS is there
(``_HAVE_BLAS = _check_blas()``, an ``import scipy.linalg.cython_blas``): about 0.13 s of CPU
of a cached ``-v2`` ``gym.make`` + ``reset`` + ``step`` (issue 36), for an answer that only the
typing of ``np.dot`` and ``np.vdot`` reads and that no kernel of the env's step uses.
:func:`defer_blas_check` imports that module with ``scipy.linalg`` unavailable, then puts a
:class:`DeferredBlasCheck` in the flag's place: the same answer, asked the first time a kernel
is typed that reads it. ``numba.np.linalg`` (``np.linalg.*``) imports SciPy's BLAS and LAPACK
itself when a kernel that uses them is typed, as it always does.
"""

from __future__ import annotations

import sys

#: The module that imports SciPy's BLAS at its own import, and the flag it keeps.
ARRAYMATH, FLAG = "numba.np.arraymath", "_HAVE_BLAS"
#: The package whose import the check makes (``scipy.linalg.cython_blas`` imports it first).
BLOCKED = "scipy.linalg"


class DeferredBlasCheck:
    """The truth value of ``numba.np.arraymath._HAVE_BLAS``, found (``_check_blas()``, its own
    check) the first time it is read and kept."""

    def __init__(self, check):
        self._check, self._value = check, None

    def __bool__(self) -> bool:
        if self._value is None:
            self._value = bool(self._check())
        return self._value


def _known_form() -> bool:
    """Whether the installed ``numba.np.arraymath`` keeps the flag as this module expects: set
    once by ``_HAVE_BLAS = _check_blas()`` and read only as ``not _HAVE_BLAS`` (a truth value,
    which :class:`DeferredBlasCheck` gives). Another numba's module is imported as it is, its
    check not deferred, so no answer is ever blocked by mistake (numba 0.68.1 has that form)."""
    import importlib.util

    spec = importlib.util.find_spec(ARRAYMATH)
    if spec is None or spec.origin is None:
        return False
    try:
        with open(spec.origin, encoding="utf-8") as source:
            text = source.read()
    except OSError:
        return False
    uses = text.count(FLAG)
    return (text.count(f"{FLAG} = _check_blas()") == 1
            and text.count(f"not {FLAG}") == uses - 1 and uses >= 2)


def defer_blas_check() -> None:
    """Import ``numba.np.arraymath`` without its BLAS check, the check deferred
    (:class:`DeferredBlasCheck`). Nothing is done where it is imported already or SciPy's
    ``linalg`` is (the check then costs nothing), or where that numba has no such flag."""
    if ARRAYMATH in sys.modules or BLOCKED in sys.modules or not _known_form():
        return
    import numba.core.entrypoints

    numba.core.entrypoints.init_all()  # numba's extensions import with SciPy as it is
    sys.modules[BLOCKED] = None  # ``import scipy.linalg...`` raises ImportError meanwhile
    try:
        import numba.np.arraymath as arraymath
    finally:
        del sys.modules[BLOCKED]
    if isinstance(getattr(arraymath, FLAG, None), bool):
        setattr(arraymath, FLAG, DeferredBlasCheck(arraymath._check_blas))
