"""The disk cache of what the package computes deterministically (the reference hand, the built-in shape model).

An entry's name carries a hash of every source file of the backend, so any change of the code makes new
entries (old ones are never trusted). The folder is ``ANATOMIC_HAND_CACHE`` when set (``off`` turns the
cache off), else the platform's cache folder: ``$XDG_CACHE_HOME/anatomic_hand`` (``~/.cache``) on Linux,
``~/Library/Caches/anatomic_hand`` on macOS, ``%LOCALAPPDATA%\\anatomic_hand\\Cache`` on Windows (the rules of
platformdirs, written out here so the Blender extension needs no extra wheel). A damaged entry is rebuilt; a
folder that cannot be written only costs a rebuild next time.
"""
from __future__ import annotations

import functools
import hashlib
import os
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]       # the extension / pip package's root
# Entries the extension zip and the wheel carry, made at build time (``make extension``, ``pip wheel``;
# :func:`..builtin.ship`), so that nothing deterministic is built on a user's first use. Read only.
SHIPPED = PACKAGE / "backend" / "data"


def folder() -> Path | None:
    """Where entries live, or None when the cache is off."""
    env = os.environ.get("ANATOMIC_HAND_CACHE")
    if env == "off":
        return None
    if env:
        return Path(env)
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
        return base / "anatomic_hand" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "anatomic_hand"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "anatomic_hand"


@functools.lru_cache(maxsize=1)
def code_key() -> str:
    """16 hex digits of a hash over every Python source of the backend (what the cached results come from)."""
    h = hashlib.sha256()
    for path in sorted(PACKAGE.glob("backend/**/*.py")):
        h.update(str(path.relative_to(PACKAGE)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def entry(place: Path, name: str) -> Path:
    """The file of entry ``name`` for this code in the folder ``place``."""
    return place / f"{name}-{code_key()}.npz"


def cached(name: str, build, read, write):
    """``read(path)`` of the entry ``name`` for this code, shipped with the package or in the cache folder, or
    ``build()`` it and ``write(path, value)`` into the cache folder; a reader's exception (a damaged or
    foreign file) means a rebuild."""
    place = folder()
    if place is None:
        return build()
    for path in (entry(SHIPPED, name), entry(place, name)):
        if path.is_file():
            try:
                return read(path)
            except Exception:  # noqa: BLE001 - whatever a damaged entry raises, it is rebuilt, never trusted
                pass
    path = entry(place, name)
    value = build()
    try:
        write(path, value)
    except OSError:
        pass
    return value
