"""Signals as exceptions, so that ``finally`` blocks (atomic writes, run folders) clean up on SIGTERM too."""

from __future__ import annotations

import contextlib
import signal
import threading
from typing import Callable, Iterator

from redsdf.errors import Interrupted


@contextlib.contextmanager
def signals_raise(signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM),
                  exception: Callable[[int], BaseException] = Interrupted) -> Iterator[list[int]]:
    """Within this block, the first of ``signals`` to arrive raises ``exception(signum)`` and later ones
    are ignored until the block ends (cleanup runs once); the previous handlers come back at the
    end. The block gets the list of the signals that arrived, so a caller can still stop when a
    library swallowed the exception (a bare ``except:`` around an import). Outside the main thread
    (where Python cannot set handlers) the block runs unchanged."""
    arrived: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield arrived
        return

    def handler(signum: int, frame: object) -> None:
        for s in signals:
            signal.signal(s, signal.SIG_IGN)
        arrived.append(signum)
        raise exception(signum)

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield arrived
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
