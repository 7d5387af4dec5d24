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

