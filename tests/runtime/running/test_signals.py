import os
import signal

import pytest

from dmn_runtime.running.signals import STOP_SIGNALS, exit_on_signals, signals_kept, signals_stop


@pytest.fixture
def handlers():
    """The stop signals' handlers before the test, given back after it."""
    before = {number: signal.getsignal(number) for number in STOP_SIGNALS}
    yield before
    for number, handler in before.items():
        signal.signal(number, handler)


def test_the_stop_signals_are_ctrl_c_kill_and_a_hang_up():
    assert STOP_SIGNALS == (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


@pytest.mark.parametrize("number", STOP_SIGNALS, ids=lambda number: signal.Signals(number).name)
def test_the_first_signal_asks_the_run_to_stop_and_gives_the_handlers_back(handlers, number):
    heard = []
    with signals_stop(heard.append):
        os.kill(os.getpid(), number)  # delivered to the main thread before kill returns
        assert heard == [signal.Signals(number).name]
        assert {sig: signal.getsignal(sig) for sig in handlers} == handlers  # a second signal acts at once
    assert {sig: signal.getsignal(sig) for sig in handlers} == handlers


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGHUP], ids=["SIGTERM", "SIGHUP"])
def test_sigterm_and_sighup_unwind_as_system_exit_so_that_cleanups_run(handlers, number):
    cleaned = []
    exit_on_signals()
    with pytest.raises(SystemExit) as stopped:
        try:
            os.kill(os.getpid(), number)
        finally:
            cleaned.append(True)
    assert (stopped.value.code, cleaned) == (128 + number, [True])


def test_a_hang_up_the_process_ignores_stays_ignored(handlers):
    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # as nohup starts a command
    exit_on_signals()
    heard = []
    with signals_stop(heard.append):
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGHUP)
    assert heard == [] and signal.getsignal(signal.SIGHUP) is signal.SIG_IGN


def test_handlers_a_library_installs_are_replaced_by_the_ones_before_it(handlers):
    exit_on_signals()
    ours = {number: signal.getsignal(number) for number in STOP_SIGNALS}
    with signals_kept():
        for number in STOP_SIGNALS:
            signal.signal(number, signal.SIG_DFL)  # as ray.init takes SIGTERM
    assert {number: signal.getsignal(number) for number in STOP_SIGNALS} == ours
