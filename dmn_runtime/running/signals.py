"""Signals: the one place a run hears SIGINT and SIGTERM. A command's SIGTERM unwinds like Ctrl-C, so every
temporary output is cleaned up; a long run (live input, training) ends after the item in progress on the first
signal and still reports, and a second signal acts at once."""
from __future__ import annotations

import contextlib
import signal
import sys
from typing import Callable, Iterator


def _terminate(signum, frame) -> None:
    # SystemExit unwinds the stack, so every temporary output's cleanup (finally blocks) still runs.
    sys.exit(128 + signum)


def exit_on_sigterm() -> None:
    """From now on SIGTERM raises SystemExit(128 + 15) in the main thread, as Ctrl-C raises KeyboardInterrupt."""
    signal.signal(signal.SIGTERM, _terminate)


@contextlib.contextmanager
def signals_stop(stop: Callable[[str], None]) -> Iterator[None]:
    """Within: the first SIGINT (Ctrl-C) or SIGTERM calls ``stop`` with its name, so that a live run ends after
    the pairs already read and still reports, and gives both signals their handlers back: a second one acts at
    once."""
    previous = {number: signal.getsignal(number) for number in (signal.SIGINT, signal.SIGTERM)}

    def restore() -> None:
        for number, handler in previous.items():
            signal.signal(number, handler)

    def handler(signum, frame) -> None:
        restore()
        stop(signal.Signals(signum).name)

    for number in previous:
        signal.signal(number, handler)
    try:
        yield
    finally:
        restore()
