import os
import signal

import pytest

from dmn_runtime.running.signals import exit_on_sigterm, signals_stop


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_the_first_signal_asks_the_run_to_stop_and_gives_the_handlers_back(number):
    before = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    heard = []
    with signals_stop(heard.append):
        os.kill(os.getpid(), number)  # delivered to the main thread before kill returns
        assert heard == [signal.Signals(number).name]
        assert {sig: signal.getsignal(sig) for sig in before} == before  # a second signal acts at once
    assert {sig: signal.getsignal(sig) for sig in before} == before


def test_sigterm_unwinds_as_system_exit_so_that_cleanups_run():
    previous = signal.getsignal(signal.SIGTERM)
    cleaned = []
    try:
        exit_on_sigterm()
        with pytest.raises(SystemExit) as stopped:
            try:
                os.kill(os.getpid(), signal.SIGTERM)
            finally:
                cleaned.append(True)
        assert (stopped.value.code, cleaned) == (128 + signal.SIGTERM, [True])
    finally:
        signal.signal(signal.SIGTERM, previous)
