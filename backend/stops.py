"""Stopping a command by a signal without leaving anything partial.

Ctrl-C (SIGINT), SIGTERM and SIGHUP end a command (:func:`install`): the signal's handler records it and
raises (``KeyboardInterrupt`` for SIGINT, :class:`Stopped` for the others) wherever the main thread is, so
every output's cleanup runs on the way out.

Two things can still go wrong with an exception raised from a signal handler, and both are covered here:

- **It can be swallowed.** Code that catches every exception around a call can eat it: numpy's C wrapper of
  ``npy_ctypes_check`` clears any error (reached from trimesh's PLY writer about once in 120 stops, measured),
  and trimesh catches ``BaseException`` around its optional imports. So the stop is recorded before it is
  raised, and every writer calls :func:`raise_if_stopped` before it moves an output into place: a stopped
  command publishes nothing even when its exception was lost, and ``cli.main`` ends with the stop's status
  (also when the lost stop broke what it interrupted: an import of trimesh cut short leaves the module
  without ``trimesh.exchange``, and the error that follows is reported as the stop).
  ``tools/stop_probe.py`` stops a PLY writer at random moments and counts what is left.
- **It can land in the middle of a step that must not be split** (a temporary file created but its name not
  yet known to the cleanup; a folder's files half replaced). Inside :func:`held` a stop is only recorded, and
  raised when the block ends. Python runs signal handlers in the main thread only, so this holds whatever
  threads (numpy's BLAS) the process has, which blocking the signal in one thread (``pthread_sigmask``)
  does not.
"""
from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is so that every output's cleanup runs (what Ctrl-C does
    with ``KeyboardInterrupt``)."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


_received: list[int] = []      # the stop signals of the main thread's running command, in order
_holding = 0                   # how many held() blocks the main thread is in


def _in_main_thread() -> bool:
    """Signals reach the main thread's handlers only, so the record is the main thread's command's: a
    command run by another thread neither reads it nor clears it (nor defers it)."""
    return threading.current_thread() is threading.main_thread()


def _stop(signum, _frame):
    _received.append(signum)
    if not _holding:
        _raise(signum)


def _raise(signum):
    raise KeyboardInterrupt() if signum == signal.SIGINT else Stopped(signum)


def install() -> dict | None:
    """Stop the command on SIGINT, SIGTERM and SIGHUP, with no stop on record yet; returns the handlers it
    replaced (for :func:`restore`). A signal the process was started with ignored stays ignored (``nohup``
    ignores SIGHUP; a non-interactive shell starts a background job with SIGINT ignored), and one whose
    handler Python does not know (set by C code, as Blender's) is left alone. Called from another thread than
    the main one (a command run in-process by a caller's worker thread) it installs nothing and returns None:
    only the main thread may set handlers, the signals are the caller's to handle, and such a command is
    not stopped by them (the main thread's record of stops is left alone)."""
    if not _in_main_thread():
        return None
    _received.clear()
    before = {}
    for sig in SIGNALS:
        current = signal.getsignal(sig)
        if current not in (signal.SIG_IGN, None):
            before[sig] = signal.signal(sig, _stop)
    return before


def restore(before: dict | None):
    """Put back the handlers :func:`install` replaced and forget the stops (for a command run in-process;
    ``None``, what another thread's install returned: nothing to do)."""
    if before is None:
        return
    for sig, handler in before.items():
        signal.signal(sig, handler)
    _received.clear()


def received() -> int | None:
    """The first stop signal the running command received, or None (always None in another thread than
    the main one)."""
    return _received[0] if _received and _in_main_thread() else None


def raise_if_stopped():
    """Raise a stop that was received, if any (its exception may have been swallowed on its way up); inside
    :func:`held` the block's end does it. Only in the main thread (:func:`install`)."""
    if _received and not _holding and _in_main_thread():
        _raise(_received[0])


@contextmanager
def held(raise_after=True):
    """A block no stop interrupts: a signal arriving in it is recorded and raised when the block ends
    normally (a block that raises passes its own exception on; the stop stays on record for the next
    check). ``raise_after=False`` for cleanup that runs while an exception may be on its way out (a
    ``finally``): the stop is left to the next check. In another thread than the main one no stop reaches
    the block, and it defers none of the main thread's."""
    global _holding
    if not _in_main_thread():
        yield
        return
    _holding += 1
    try:
        yield
    finally:
        _holding -= 1
    if raise_after:
        raise_if_stopped()
