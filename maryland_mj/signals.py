"""The one path from SIGINT / SIGTERM to exit 130 / 143, for in-process and pool runs alike.

`handled()` (entered by the command line) installs one handler for both signals. It
records the signal, then raises `KeyboardInterrupt` (SIGINT) or `Terminated` (SIGTERM) in
the main thread, so that every ``finally`` and temporary file cleans up on the way out —
the first time only: a second signal while the command is already stopping is recorded,
not raised, so it cannot break the clean-up.

Two places must not be interrupted at an arbitrary bytecode: code holding
`concurrent.futures`' locks (waiting on a process pool; a lock left held there hangs the
interpreter's exit) and the clean-up itself. They run inside `deferred()`, where the
handler only records the signal, and call `raise_pending()` at points of their choosing.
A raise that lands where Python ignores exceptions (a finaliser, a weakref callback such
as the import system's) is not lost either: it is dropped quietly (no "Exception
ignored" traceback) and raised again a moment later, outside it (`_swallowed`); and
`exit_code` decides the exit status from the signals received, not from which exception
reached the top. `bench.outputs.publish` raises a signal received before it moves any
result in, so no command writes results after one.

Code that catches everything a run may raise (a user's controller may raise anything)
must re-raise `STOP` first.
"""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
from collections.abc import Iterator

__all__ = [
    "EXIT_CODES",
    "STOP",
    "Terminated",
    "deferred",
    "exit_code",
    "handled",
    "raise_pending",
    "received",
]


class Terminated(BaseException):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt (a BaseException: not a run failure)."""


STOP = (KeyboardInterrupt, Terminated)
"""What a signal raises: never to be caught as a failed run."""

EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}
"""Exit status per signal, as a shell reports a process the signal killed (128 + n)."""

_MESSAGES = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}

_received: list[int] = []
_state = {"deferring": 0, "raised": False}


def _exception(signum: int) -> BaseException:
    return KeyboardInterrupt() if signum == signal.SIGINT else Terminated()


def _handler(signum: int, frame) -> None:
    _received.append(signum)
    if _state["deferring"] or _state["raised"]:
        return
    _state["raised"] = True
    raise _exception(signum)


AGAIN_S = 0.002
"""How soon a signal's exception that a finaliser swallowed is raised again (s)."""

_AGAIN = signal.SIGALRM if hasattr(signal, "setitimer") else None
"""The timer signal that raises it again (none where there is no interval timer)."""


def _swallowed(unraisable, previous) -> None:
    """`sys.unraisablehook` within `handled()`: a signal's exception that landed where
    Python ignores exceptions is dropped without a traceback and raised again when the
    timer fires `AGAIN_S` later, by then outside the finaliser (one still running then
    swallows it again, and the timer is set again); any other unraisable exception goes
    to the `previous` hook."""
    if isinstance(unraisable.exc_value, STOP) and _received:
        _state["raised"] = False
        if _AGAIN is not None:
            signal.setitimer(signal.ITIMER_REAL, AGAIN_S)
        return
    previous(unraisable)


def _again(signum: int, frame) -> None:
    """The timer's handler: raise the signal received, unless the command is already
    stopping (raised) or holding it (`deferred`: tried again later)."""
    if not _received or _state["raised"]:
        return
    if _state["deferring"]:
        signal.setitimer(signal.ITIMER_REAL, AGAIN_S)
        return
    raise_pending()


def received() -> int | None:
    """The first signal received since `handled()` was entered (None: none)."""
    return _received[0] if _received else None


def raise_pending() -> None:
    """Raise the exception of a signal received (held by `deferred`, or swallowed)."""
    if _received:
        _state["raised"] = True
        raise _exception(_received[0])


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Within: a signal is recorded, never raised by the handler (see `raise_pending`)."""
    _state["deferring"] += 1
    try:
        yield
    finally:
        _state["deferring"] -= 1


@contextlib.contextmanager
def handled() -> Iterator[None]:
    """Install the handler for SIGINT and SIGTERM (main thread only), and the unraisable
    hook and timer that raise again a signal a finaliser swallowed; restore on exit."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _reset()
    previous = {s: signal.signal(s, _handler) for s in EXIT_CODES}
    if _AGAIN is not None:
        previous[_AGAIN] = signal.signal(_AGAIN, _again)
    hook, sys.unraisablehook = (
        sys.unraisablehook,
        functools.partial(_swallowed, previous=sys.unraisablehook),
    )
    try:
        yield
    finally:
        if _AGAIN is not None:
            signal.setitimer(signal.ITIMER_REAL, 0)  # a raise not yet made is not made
        for s, handler in previous.items():
            signal.signal(s, handler)
        sys.unraisablehook = hook
        _reset()  # what this command received is no concern of the next


def _reset() -> None:
    _received.clear()
    _state.update(deferring=0, raised=False)


def exit_code(code: int, stop: BaseException | None = None) -> tuple[int, str | None]:
    """(exit status, message) of a command that returned `code` or was stopped by `stop`.

    130 / 143 and "interrupted" / "terminated" once a signal was received, whatever the
    command returned (or for a `STOP` exception raised without one); else (`code`, None).
    """
    first = received()
    if first is None and stop is not None:
        first = signal.SIGINT if isinstance(stop, KeyboardInterrupt) else signal.SIGTERM
    if first is None:
        return code, None
    return EXIT_CODES[signal.Signals(first)], _MESSAGES[signal.Signals(first)]
