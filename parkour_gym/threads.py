"""The thread counts the project chooses for its small linear algebra and its torch workers.

The planners' matrices are small (a stage of the Riccati recursion is ``(n+1+m)``-square; the
dense methods' are ``N m``-square), and a BLAS that starts as many threads as cores for each
of them spends its time starting threads, and fights every other process on the machine: the
comparison's workers, sweeps, ``SubprocVecEnv``. So :func:`planners.plan` runs with
:func:`blas_threads` BLAS threads (``threadpoolctl``), one by default; and every training and
evaluation the project starts sets torch's intra-op threads to :func:`torch_threads`, one by
default (RL Zoo's PPO on this 2-core machine ran 38 steps/s with torch's two threads against
190 with one, issue 20). The JAX backend's seeds are the other way round: one XLA CPU device
per core (:func:`use_jax_cpu_devices`), the seeds split among them, because XLA runs one
device's program of many small kernels on about one core whatever its thread pool (32 seeds
of PPO on climb: 0.54 s per update on one device, 0.31 s on two). Each is overridden by an
environment variable, read at each call:

* ``PARKOUR_GYM_BLAS_THREADS``: a positive integer, or ``0`` for the library's own default
  (no limit set);
* ``PARKOUR_GYM_TORCH_THREADS``: a positive integer, or ``0`` for torch's default;
* ``PARKOUR_GYM_JAX_CPU_DEVICES``: a positive integer, or ``0`` for the cores this process may
  use (the default).
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading

BLAS_VARIABLE = "PARKOUR_GYM_BLAS_THREADS"
TORCH_VARIABLE = "PARKOUR_GYM_TORCH_THREADS"
JAX_DEVICES_VARIABLE = "PARKOUR_GYM_JAX_CPU_DEVICES"


def _count(variable: str, default: str = "1") -> int | None:
    """The variable's thread count (``default`` when unset; ``None`` for 0: the library's).

    Raises:
        ValueError: naming the variable and its value when it is not an integer >= 0.
    """
    text = os.environ.get(variable, default).strip()
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise ValueError(f"{variable} must be an integer >= 0 (0: the library's default), got "
                         f"{text!r}")
    return value or None


def blas_threads() -> int | None:
    """BLAS threads of the planners' linear algebra (``None``: the BLAS library's default)."""
    return _count(BLAS_VARIABLE)


def torch_threads() -> int | None:
    """torch intra-op threads of the project's training and evaluation (``None``: torch's)."""
    return _count(TORCH_VARIABLE)


def jax_cpu_devices() -> int:
    """The XLA CPU devices the JAX backend asks for (default: the cores this process may use)."""
    return _count(JAX_DEVICES_VARIABLE, "0") or len(os.sched_getaffinity(0))


def use_jax_cpu_devices() -> int:
    """Ask JAX for :func:`jax_cpu_devices` CPU devices, if its backends are not started yet
    (after that the count is fixed for the process); returns the devices JAX has on its default
    platform (a GPU's count there)."""
    import jax

    try:
        jax.config.update("jax_num_cpu_devices", jax_cpu_devices())
    except RuntimeError:  # JAX already ran something in this process: keep its devices
        pass
    return jax.local_device_count()


@functools.cache
def _blas_libraries() -> tuple:
    """threadpoolctl's controllers of the BLAS libraries loaded when first asked (what its
    ``ThreadpoolController().limit(user_api="blas")`` would set)."""
    from threadpoolctl import ThreadpoolController

    return tuple(ThreadpoolController().select(user_api="blas").lib_controllers)


#: How deep the calling thread is in :func:`limited_blas` blocks.
_DEPTH = threading.local()


@contextlib.contextmanager
def limited_blas():
    """Run the block with :func:`blas_threads` BLAS threads (no change for ``None``), restoring
    each library's count after it. As threadpoolctl's ``limit``, but a library already at the
    count is left alone, and a block inside another (a receding-horizon decision's re-solves
    inside the decision's block) keeps the outer block's count and changes nothing: a decision
    enters this at every re-solve, where threadpoolctl's set-and-restore took about 30 us and
    reading the counts 4 us."""
    depth = getattr(_DEPTH, "value", 0)
    count = None if depth else blas_threads()
    changed = [] if count is None else [(lib, before) for lib in _blas_libraries()
                                        if (before := lib.get_num_threads()) != count]
    for lib, _ in changed:
        lib.set_num_threads(count)
    _DEPTH.value = depth + 1
    try:
        yield
    finally:
        _DEPTH.value = depth
        for lib, before in changed:
            lib.set_num_threads(before)


def set_torch_threads() -> None:
    """Set torch's intra-op threads to :func:`torch_threads` (no change for ``None``)."""
    count = torch_threads()
    if count is not None:
        import torch

        torch.set_num_threads(count)
