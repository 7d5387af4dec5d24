"""Errors a user can act on. Every public entry point raises one of these (all are ``ValueError``s), and the
command line prints the message without a traceback."""


class AnatomicHandError(ValueError):
    """Base class of the errors this package raises for bad input."""


class MeshError(AnatomicHandError):
    """A mesh that cannot be used (empty, NaN, out-of-range indices, not a hand, wrong units...)."""


class SkeletonError(AnatomicHandError):
    """A skeleton file or array that cannot be used."""


class UnitsError(AnatomicHandError):
    """A size that is implausible for the stated unit."""


class InputError(AnatomicHandError):
    """An input file or option whose content is malformed; the message names the file and the place in it."""


class OutputError(AnatomicHandError):
    """An output that cannot or may not be written (it would replace what anatomic-hand did not write)."""


class Stopped(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised where the program is so that every output's cleanup runs (what Ctrl-C does
    with ``KeyboardInterrupt``)."""

    def __init__(self, signum):
        super().__init__(signum)
        self.signum = signum


# The stop signals this process received (``outputs.stop_on_signals`` records them before it raises).
STOPS_RECEIVED: list[int] = []


def raise_if_stopped():
    """Raise a received stop again. A signal's exception is raised wherever the program is, and code that
    catches every exception around a callback can swallow it on its way up; every writer calls this before
    it moves an output into place, so a stopped command publishes nothing all the same."""
    if STOPS_RECEIVED:
        import signal

        signum = STOPS_RECEIVED[0]
        raise KeyboardInterrupt() if signum == signal.SIGINT else Stopped(signum)
