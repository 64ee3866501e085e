"""Signals: the one place a run hears SIGINT, SIGTERM and SIGHUP (a closed terminal or ssh session). SIGTERM and
SIGHUP unwind a command like Ctrl-C, so every temporary output and scratch folder is cleaned up; a long run (live
input, training) ends after the item in progress on the first signal and still reports (training saves its
state), and a second signal acts at once. A signal the process was started ignoring (``nohup``'s SIGHUP) stays
ignored. ``signals_kept`` holds these handlers across a library (Ray) that installs its own, and ``raise_stop``
ends as the signal a stop that a library call wrapped in an error of its own (torch.onnx.export, a C extension's
import)."""
from __future__ import annotations

import contextlib
import signal
import sys
from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")

# The signals that end a command: Ctrl-C, kill and a hang-up (where the platform has it).
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))
EXIT_SIGNALS = STOP_SIGNALS[1:]  # those that, outside a long run, exit as SIGINT raises KeyboardInterrupt


def _terminate(signum, frame) -> None:
    # SystemExit unwinds the stack, so every temporary output's cleanup (finally blocks) still runs.
    sys.exit(128 + signum)


def exit_status(name: str) -> int:
    """A stop signal's name, as ``signals_stop`` gives it ('SIGTERM') -> the exit status of the command it ends:
    128 + its number (SIGINT 130, SIGTERM 143, SIGHUP 129), as ``_terminate`` exits."""
    return 128 + signal.Signals[name].value


def _install(handlers: dict[int, object]) -> None:
    """Give each signal its handler back (one installed outside Python, which ``getsignal`` gives as None, cannot
    be)."""
    for number, handler in handlers.items():
        if handler is not None:
            signal.signal(number, handler)


def raise_stop(error: BaseException) -> None:
    """Raise the stop (KeyboardInterrupt, or ``_terminate``'s SystemExit(128 + signum)) that ``error`` was raised
    while handling, at any depth of its causes and contexts, so that a signal heard inside a library call that
    wraps whatever it meets ends the command as the signal, not as that call's failure; return where there is none."""
    codes = {128 + number for number in EXIT_SIGNALS}
    pending, seen = [error], set()
    while pending:
        link = pending.pop()
        if link is None or id(link) in seen:
            continue
        seen.add(id(link))
        if isinstance(link, KeyboardInterrupt) or (isinstance(link, SystemExit) and link.code in codes):
            raise link from None
        pending += [link.__cause__, link.__context__]


def signal_exit_code(name: str) -> int:
    """A stop signal's name ('SIGTERM') -> the exit code of a command it stopped (128 + N: 143)."""
    return 128 + signal.Signals[name].value


def until_stopped(items: Iterable[T], heard: list[str]) -> Iterator[T]:
    """``items`` until a stop signal's name is in ``heard`` (what ``signals_stop(heard.append)`` fills): a run of
    many pairs then ends after the pairs it already took, and still reports. ``heard`` is looked at before each
    next item is asked for, so that a stop heard meanwhile takes none more (a Ray run's first row starts its actors)."""
    iterator = iter(items)
    while not heard:
        try:
            item = next(iterator)
        except StopIteration:
            return
        yield item


def exit_on_signals() -> None:
    """From now on SIGTERM and SIGHUP raise SystemExit(128 + signum) in the main thread, as Ctrl-C raises
    KeyboardInterrupt (an ignored one stays ignored)."""
    for number in EXIT_SIGNALS:
        if signal.getsignal(number) is not signal.SIG_IGN:
            signal.signal(number, _terminate)


@contextlib.contextmanager
def signals_kept() -> Iterator[None]:
    """Within: whatever handlers code installs for the stop signals (``ray.init`` installs its own for SIGTERM,
    in Python and in C) are replaced at the end by the ones there before."""
    previous = {number: signal.getsignal(number) for number in STOP_SIGNALS}
    try:
        yield
    finally:
        _install(previous)  # also where getsignal still says so: a C handler may have replaced Python's


@contextlib.contextmanager
def signals_stop(stop: Callable[[str], None]) -> Iterator[None]:
    """Within: the first SIGINT (Ctrl-C), SIGTERM or SIGHUP calls ``stop`` with its name, so that a live run ends
    after the pairs already read and still reports, and gives every signal its handler back: a second one acts at
    once."""
    previous = {number: signal.getsignal(number) for number in STOP_SIGNALS  # an ignored one stays ignored
                if signal.getsignal(number) is not signal.SIG_IGN}

    def handler(signum, frame) -> None:
        _install(previous)
        stop(signal.Signals(signum).name)

    for number in previous:
        signal.signal(number, handler)
    try:
        yield
    finally:
        _install(previous)
