"""The one queue between two threads that a stop ends: the pipeline's stages and the live grabbers hand their
items over through it, and no thread waits on it past a stop."""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Callable, Iterator

POLL_SECONDS = 0.1  # how often a wait looks whether it was stopped (a signal handler may set what it reads)


def never() -> bool:
    return False


class Channel:
    """Items from one thread to another, at most ``depth`` waiting; with ``latest`` only the newest waits, and each
    item it supersedes unread counts in ``dropped``. ``end`` says no item follows. Every wait ends once its
    ``stopped()`` is true, polled each POLL_SECONDS and at each hand-over."""

    def __init__(self, depth: int, *, latest: bool = False):
        self.dropped = 0
        self._depth, self._latest = depth, latest
        self._items: deque = deque()
        self._condition = threading.Condition()
        self._ended = False

    def put(self, item: object, stopped: Callable[[], bool] = never) -> bool:
        """Hand ``item`` over once there is room (``latest``: at once) -> True; False, and the item not taken,
        where ``stopped()`` came first."""
        with self._condition:
            while not stopped():
                if self._latest:
                    self.dropped += len(self._items)
                    self._items.clear()
                if len(self._items) < self._depth:
                    self._items.append(item)
                    self._condition.notify_all()
                    return True
                self._condition.wait(POLL_SECONDS)
            return False

    def end(self) -> None:
        """No item follows the ones handed over: ``get`` gives None once they are taken."""
        with self._condition:
            self._ended = True
            self._condition.notify_all()

    def wake(self) -> None:
        """Let every waiting thread look at its ``stopped()`` now rather than at its next poll."""
        with self._condition:
            self._condition.notify_all()

    def get(self, stopped: Callable[[], bool] = never, timeout: float | None = None) -> tuple[bool, object]:
        """The next item -> (True, item); (False, None) after the end or once ``stopped()``; TimeoutError where
        none came within ``timeout`` s."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._condition:
            while not stopped():
                if self._items:
                    item = self._items.popleft()
                    self._condition.notify_all()
                    return True, item
                if self._ended:
                    break
                remaining = POLL_SECONDS if deadline is None else deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError
                self._condition.wait(min(POLL_SECONDS, remaining))
            return False, None

    def items(self, stopped: Callable[[], bool] = never) -> Iterator:
        """The items handed over, up to the end or until ``stopped()``."""
        while True:
            got, item = self.get(stopped)
            if not got:
                return
            yield item

    def clear(self) -> int:
        """Remove the items still waiting -> how many there were."""
        with self._condition:
            count = len(self._items)
            self._items.clear()
            self._condition.notify_all()
            return count
