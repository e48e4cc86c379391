"""One wait loop for every test: poll a condition until it holds or a wall-clock deadline passes."""
from __future__ import annotations

import time
from typing import Callable, TypeVar

T = TypeVar("T")

POLL = 0.01
"""Default wall time between two looks at the condition [s]."""


class WaitTimeout(AssertionError):
    """The condition did not hold within the timeout (an AssertionError: a failed test, not an error)."""


def wait_until(condition: Callable[[], T], timeout: float, what: str = "the condition", *,
               poll: float = POLL, step: Callable[[], object] | None = None,
               details: Callable[[], str] | None = None) -> T:
    """The first truthy value of ``condition()``, looked at every ``poll`` wall seconds for at most ``timeout``.

    ``step`` (instead of the sleep) does the work between two looks, e.g. one executor callback. On a
    timeout raises WaitTimeout naming ``what`` and, when given, the text of ``details()`` (a log's tail).
    """
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            text = f"timed out after {timeout:g} s waiting for {what}"
            raise WaitTimeout(f"{text}\n{details()}" if details is not None else text)
        if step is None:
            time.sleep(poll)
        else:
            step()
