"""Checks of parsed JSON documents at the door, with the place of every fault in the message.

Each check takes the value and where it sits, written as the file and a path into it, and returns the value
converted (numbers as floats, points as arrays) or raises :class:`~.errors.InputError`::

    landmarks.json: landmarks.tip3[1]: expected a number, got "here"

Booleans are not numbers here (JSON's ``true`` is no coordinate), nor are strings that look like numbers.
"""
from __future__ import annotations

import math

import numpy as np

from .errors import InputError


class Where:
    """A place in a document: the file's name and the path of keys and indices to the value."""

    def __init__(self, file, path: str = ""):
        self.file, self.path = str(file), path

    def __getitem__(self, key) -> "Where":
        if isinstance(key, int):
            return Where(self.file, f"{self.path}[{key}]")
        return Where(self.file, f"{self.path}.{key}" if self.path else str(key))

    def fail(self, message):
        raise InputError(f"{self.file}: {self.path}: {message}" if self.path else f"{self.file}: {message}")


def _shown(value) -> str:
    text = repr(value) if not isinstance(value, str) else f'"{value}"'
    return text if len(text) <= 40 else text[:37] + "..."


def mapping(value, where: Where, keys=None) -> dict:
    """A JSON object (``keys``: those it must have)."""
    if not isinstance(value, dict):
        where.fail(f"expected an object {{...}}, got {_shown(value)}")
    for k in keys or ():
        if k not in value:
            where.fail(f"lacks {k!r}")
    return value


def listing(value, where: Where, min_len=0) -> list:
    if not isinstance(value, (list, tuple)):
        where.fail(f"expected a list [...], got {_shown(value)}")
    if len(value) < min_len:
        where.fail(f"expected at least {min_len} entries, got {len(value)}")
    return value


def number(value, where: Where, lo=None, hi=None, integer=False) -> float:
    """A finite JSON number within ``[lo, hi]`` (whole with ``integer``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        where.fail(f"expected a number, got {_shown(value)}")
    if not math.isfinite(value):
        where.fail(f"expected a finite number, got {value!r}")
    if integer and value != int(value):
        where.fail(f"expected a whole number, got {value!r}")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        bounds = f"between {lo:g} and {hi:g}" if lo is not None and hi is not None else (
            f"at least {lo:g}" if lo is not None else f"at most {hi:g}")
        where.fail(f"expected a number {bounds}, got {value!r}")
    return float(value)


MAX_COORDINATE = 1e9      # a point farther out than this (in any unit) is a typo, and squares overflow


def vector(value, where: Where, n=3) -> np.ndarray:
    """A list of ``n`` finite numbers (of magnitude at most :data:`MAX_COORDINATE`) as an ``(n,)`` array."""
    listing(value, where)
    if len(value) != n:
        where.fail(f"expected {n} numbers, got {len(value)}")
    return np.array([number(x, where[i], -MAX_COORDINATE, MAX_COORDINATE) for i, x in enumerate(value)])


def string(value, where: Where, choices=None) -> str:
    if not isinstance(value, str):
        where.fail(f"expected a string, got {_shown(value)}")
    if choices is not None and value not in choices:
        where.fail(f"expected one of {', '.join(map(str, choices))}, got {_shown(value)}")
    return value


def tree(names, parents, where: Where) -> np.ndarray:
    """Parent indices (-1 at the root) of a tree given as each node's parent name: exactly one root (parent
    null, or a name outside the file, as where a skeleton was cut from a larger one), no node its own
    ancestor."""
    pos = {n: i for i, n in enumerate(names)}
    idx, outside = [], {}
    for n, p in zip(names, parents):
        if p is not None and not isinstance(p, str):
            where[n]["parent"].fail(f"expected a bone name or null, got {_shown(p)}")
        if p == n:
            where[n]["parent"].fail("a bone cannot be its own parent")
        if p is not None and p not in pos:
            outside[n] = p
        idx.append(pos.get(p, -1))
    roots = [n for n, i in zip(names, idx) if i < 0]
    if len(roots) != 1:
        named = "; ".join(f"{n}'s parent {p!r} is not in the file" for n, p in list(outside.items())[:3])
        where.fail(f"expected exactly one root bone, found {len(roots)}"
                   + (f" ({', '.join(roots[:4])})" if roots else "") + (f": {named}" if named else ""))
    for start in range(len(names)):
        seen, b = set(), start
        while b >= 0:
            if b in seen:
                where[names[start]]["parent"].fail("the parents form a cycle")
            seen.add(b)
            b = idx[b]
    return np.array(idx, dtype=np.int64)
