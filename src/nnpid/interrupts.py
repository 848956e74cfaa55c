"""SIGINT and SIGTERM as exceptions, so every cleanup (``with``/``finally``) runs before exit.

SIGINT raises KeyboardInterrupt (exit status 130), SIGTERM raises :class:`Terminated` (143):
128 + the signal number, as shells report a process ended by that signal. Once one has been
raised, further SIGINT/SIGTERM are ignored until the handlers are restored, so a second Ctrl-C
cannot cut the cleanup short (SIGKILL still can; the bench store survives that too).

Python swallows an exception raised where it cannot propagate (a ``__del__``, a weakref or GC
callback: "Exception ignored in …"). A signal that lands there is not lost: it is remembered,
the "ignored" message is not printed, and :func:`raise_if_interrupted` raises it again at the
next safe point (the work's progress loop, and before any output is moved into place).
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType


class Terminated(BaseException):
    """SIGTERM arrived (a BaseException like KeyboardInterrupt: ``except Exception`` passes it)."""


_caught: list[int] = []  # the signal raised within signals_as_exceptions, if one was
_depth: list[None] = []  # the signals_as_exceptions blocks entered (the outermost clears _caught)


def _raise(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _caught.append(signum)
    raise _exception(signum)


def _exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def raise_if_interrupted() -> None:
    """Raise again a signal's exception that Python swallowed (see the module's docstring)."""
    if _caught:
        raise _exception(_caught[0])


def _quiet(hook: object) -> object:
    """sys.unraisablehook without the message for a signal's swallowed exception."""

    def unraisable(info: sys.UnraisableHookArgs) -> None:
        if not isinstance(info.exc_value, KeyboardInterrupt | Terminated):
            hook(info)  # type: ignore[operator]

    return unraisable


@contextmanager
def signals_as_exceptions() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise; the previous handlers are restored after.

    Does nothing outside the main thread (only it may set signal handlers).
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if not _depth:
        _caught.clear()
    _depth.append(None)
    hook = sys.unraisablehook
    sys.unraisablehook = _quiet(hook)  # type: ignore[assignment]
    before = {s: signal.signal(s, _raise) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
        sys.unraisablehook = hook
        _depth.pop()
        if not _depth:
            _caught.clear()


def exit_status(exc: BaseException) -> int:
    """128 + the number of the signal that raised `exc` (KeyboardInterrupt or Terminated)."""
    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)
