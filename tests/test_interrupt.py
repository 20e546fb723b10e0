"""A signal whose exception is lost inside library code still stops the run (runs/interrupt)."""
import os
import signal
import weakref

import pytest

from railcosim.runs.interrupt import DeferredInterrupt, Terminated, terminate_as_interrupt


class _Obj:
    pass


def _lose_a_signal(sig) -> None:
    """Deliver ``sig`` inside a weakref callback: Python reports the raise as unraisable and
    goes on (as importlib's module-lock callback did in a worker)."""
    def callback(_ref):
        os.kill(os.getpid(), sig)
        for _ in range(1000):  # bytecodes: the handler runs here, its raise is swallowed
            pass
    obj = _Obj()
    ref = weakref.ref(obj, callback)
    del obj
    assert ref() is None


@pytest.mark.parametrize("sig, raised", [(signal.SIGTERM, Terminated),
                                         (signal.SIGINT, KeyboardInterrupt)])
def test_a_lost_signal_is_acted_on_by_the_next_deferred_block(capfd, sig, raised):
    with terminate_as_interrupt():
        _lose_a_signal(sig)  # no exception reaches here
        with DeferredInterrupt() as signals:
            assert signals.pending == sig
            with pytest.raises(raised):
                signals.deliver()
    assert "Exception ignored" not in capfd.readouterr().err


def test_outside_the_command_line_block_nothing_is_carried_over():
    with terminate_as_interrupt():
        _lose_a_signal(signal.SIGTERM)
    with DeferredInterrupt() as signals:
        assert signals.pending is None
