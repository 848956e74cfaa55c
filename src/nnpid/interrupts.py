"""SIGINT and SIGTERM as exceptions, so every cleanup (``with``/``finally``) runs before exit.

SIGINT raises KeyboardInterrupt (exit status 130), SIGTERM raises :class:`Terminated` (143):
128 + the signal number, as shells report a process ended by that signal. Once one has been
raised, further SIGINT/SIGTERM are ignored until the handlers are restored, so a second Ctrl-C
cannot cut the cleanup short (SIGKILL still can; the bench store survives that too).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


class Terminated(BaseException):
    """SIGTERM arrived (a BaseException like KeyboardInterrupt: ``except Exception`` passes it)."""


def _raise(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise KeyboardInterrupt if signum == signal.SIGINT else Terminated


@contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise; the previous handlers are restored after.

    Does nothing outside the main thread (only it may set signal handlers).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    before = {s: signal.signal(s, _raise) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)


def exit_status(exc: BaseException) -> int:
    """128 + the number of the signal that raised `exc` (KeyboardInterrupt or Terminated)."""
    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)
