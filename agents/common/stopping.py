"""How the long commands stop on SIGINT and SIGTERM: one home for the convention.

A command that works in units (``parkour-compare``'s evaluation units, ``parkour-eval``'s
batches, ``parkour-dataset``'s episodes, ``parkour-tune``'s trials) runs its work inside
:func:`stop_on_signals`. The first SIGINT or SIGTERM stops it: the finished units are kept (each
was written atomically), the unit under way is not written, and the command exits with 128 + the
signal (130 for SIGINT, 143 for SIGTERM) after one line saying what was kept. A second signal is
ignored until the exit, so that nothing interrupts it.

With ``at_once`` (the default) the first signal raises :class:`Stopped` wherever the main thread
is. That raise can land inside a callback that compiled code makes into Python (numba unpickles
a cached kernel's constants that way), and such code turns the exception into another one
(``SystemError: ... returned a result with an exception set``) or swallows it. So the signal is
also recorded: :func:`stop_on_signals` reads any exception that ends its block after a signal as
that stop, a block that ends normally after a signal still stops, and :func:`check_stop`, which a
command calls before it writes a unit, keeps a unit whose work a swallowed stop cut short from
ever being written. Without ``at_once`` the signal is only recorded and the command stops at its
next :func:`check_stop` (``parkour-tune``, whose trials run in child processes).

A training (:func:`agents.training.train.train`) installs its own handlers while it runs: it saves its run
and raises :class:`agents.training.train.TrainingInterrupted`.
"""
from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

#: The signals that stop a command.
SIGNALS = (signal.SIGINT, signal.SIGTERM)

#: The first signal received inside :func:`stop_on_signals`' block, else ``None``.
_RECEIVED: dict[str, int | None] = {"signum": None}


class Stopped(BaseException):  # (not an Exception: nothing on the way may swallow it)
    """SIGINT or SIGTERM stopped the command; ``signum`` is the signal's number and ``str()`` its
    name (``"SIGTERM"``)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def stop_signal() -> int | None:
    """The signal received inside the running :func:`stop_on_signals` block, else ``None``."""
    return _RECEIVED["signum"]


def check_stop() -> None:
    """Raise :class:`Stopped` if a signal came: call it before writing a unit of work."""
    if _RECEIVED["signum"] is not None:
        raise Stopped(_RECEIVED["signum"])


def ignore_signals() -> None:
    """Ignore SIGINT and SIGTERM from now on (a stopping command's exit is never interrupted)."""
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


@contextlib.contextmanager
def stop_on_signals(at_once: bool = True) -> Iterator[None]:
    """Run the block so that SIGINT and SIGTERM stop it with :class:`Stopped` (see the module).

    Args:
        at_once: raise at the first signal, wherever the main thread is; else only record it,
            for :func:`check_stop` to raise at the command's next safe point.

    Raises:
        Stopped: after a signal, in place of whatever exception ended the block (chained to it),
            or when the block ended normally. Off the main thread (where Python delivers no
            signal) the block runs unchanged. After a stop the signals stay ignored; otherwise
            the previous handlers are restored. Blocks do not nest.
    """
    _RECEIVED["signum"] = None
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        if _RECEIVED["signum"] is None:
            _RECEIVED["signum"] = signum
            if at_once:
                ignore_signals()
                raise Stopped(signum)

    previous = {sig: signal.signal(sig, handler) for sig in SIGNALS}
    try:
        yield
    except Stopped:
        raise
    except BaseException as exc:
        if _RECEIVED["signum"] is None:
            raise
        raise Stopped(_RECEIVED["signum"]) from exc
    else:
        check_stop()
    finally:
        if _RECEIVED["signum"] is None:
            for sig, old in previous.items():
                signal.signal(sig, old)
        else:
            ignore_signals()
        _RECEIVED["signum"] = None
