"""agents.common.stopping: a signal stops the block with Stopped even when the raise lands inside code
that turns it into another exception or swallows it (as numba's dispatcher does with a raise in
its lazy unpickling callback: ``SystemError: ... returned a result with an exception set``)."""
import signal

import pytest

from agents.common.stopping import Stopped, check_stop, stop_on_signals, stop_signal


@pytest.fixture(autouse=True)
def handlers():
    """Restore this process's SIGINT and SIGTERM handlers (a stop leaves them ignored)."""
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, old in previous.items():
        signal.signal(sig, old)


def wrapping_call(fn):
    """What numba's dispatcher does with an exception raised in a Python callback."""
    try:
        fn()
    except BaseException as exc:
        raise SystemError("CPUDispatcher(<function f>) returned a result with an exception set") from exc


def swallowing_call(fn):
    try:
        fn()
    except BaseException:
        pass


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_raised_inside_a_wrapping_callback_still_stops_the_block(sig):
    with pytest.raises(Stopped) as stopped:
        with stop_on_signals():
            wrapping_call(lambda: signal.raise_signal(sig))
    assert stopped.value.signum == sig and str(stopped.value) == sig.name
    assert isinstance(stopped.value.__cause__, SystemError)
    for each in (signal.SIGINT, signal.SIGTERM):  # a second signal never interrupts the exit
        assert signal.getsignal(each) == signal.SIG_IGN
    assert stop_signal() is None  # (the record belongs to the block)


def test_a_swallowed_stop_raises_at_the_next_check_and_at_the_end_of_the_block():
    # (asserting inside the block would prove nothing: after a stop any exception becomes Stopped)
    seen = []
    with pytest.raises(Stopped):
        with stop_on_signals():
            swallowing_call(lambda: signal.raise_signal(signal.SIGTERM))
            seen.append(stop_signal())
            try:
                check_stop()  # (before a unit is written)
            except Stopped as stopped:
                seen.append(stopped.signum)
            seen.append("the end of the block")
    assert seen == [signal.SIGTERM, signal.SIGTERM, "the end of the block"]
    with pytest.raises(Stopped):
        with stop_on_signals():
            swallowing_call(lambda: signal.raise_signal(signal.SIGINT))


def test_without_a_signal_the_block_is_unchanged_and_the_handlers_come_back():
    mine = lambda signum, frame: None  # noqa: E731
    signal.signal(signal.SIGTERM, mine)
    with pytest.raises(ValueError, match="its own"):
        with stop_on_signals():
            check_stop()
            raise ValueError("its own error")
    with stop_on_signals():
        pass
    assert signal.getsignal(signal.SIGTERM) is mine


def test_without_at_once_a_signal_is_only_noted_until_the_next_check():
    seen = []
    with pytest.raises(Stopped) as stopped:
        with stop_on_signals(at_once=False):
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGTERM)  # (a second one changes nothing)
            seen.append(stop_signal())
            check_stop()
            seen.append("after the check")
    assert seen == [signal.SIGINT] and stopped.value.signum == signal.SIGINT
    assert stopped.value.__cause__ is None  # (raised by the check itself)
