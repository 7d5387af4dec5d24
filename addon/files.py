"""The files a hand keeps outside its .blend, kept beside it: the muscle bakes' point caches (a Mesh Cache
modifier's file) and a personal hand's reference folder (``REFERENCE_PROP``) live in ``anatomic_hand_cache``
beside the .blend, or in the temporary folder while the file is unsaved. Saving copies them beside the file
being saved (a Save As into another folder copies them again, so each file keeps its own), and a stored path
that no longer resolves (the project folder moved, the temporary folder cleaned) is looked up by its name in
``anatomic_hand_cache`` beside the .blend."""
from __future__ import annotations

import os
import shutil
import tempfile
import uuid
from pathlib import Path

import bpy
from bpy.app.handlers import persistent

from .record import CACHE_FOLDER, REFERENCE_PROP

CACHE_MODIFIER = "Muscle Skin Cache"   # the bake's Mesh Cache modifier on the skin


def cache_folder() -> Path:
    """``anatomic_hand_cache`` beside the .blend (the temporary folder while the file is unsaved)."""
    if bpy.data.filepath:
        return Path(bpy.path.abspath("//")) / CACHE_FOLDER
    return Path(tempfile.gettempdir()) / CACHE_FOLDER


def _library_of(ob):
    """The library an object's data comes from (a linked object's, or a library override's reference's), or
    None for a local one: its ``//`` paths are relative to that library's file."""
    if ob is None:
        return None
    if ob.library is not None:
        return ob.library
    override = ob.override_library
    return override.reference.library if override is not None and override.reference is not None else None


def resolved(stored: str, owner=None) -> Path:
    """A stored path (absolute, or ``//`` relative to the .blend it was saved in: the library's file for an
    object ``owner`` linked or overridden from one) as an absolute one; where nothing exists there, the same
    name in ``anatomic_hand_cache`` beside that file when that exists."""
    library = _library_of(owner)
    path = Path(bpy.path.abspath(stored, library=library))
    base = bpy.path.abspath("//", library=library) if (library is not None or bpy.data.filepath) else ""
    if not path.exists() and base:
        near = Path(base) / CACHE_FOLDER / path.name
        if near.exists():
            return near
    return path


def _hand_files():
    """``(object, kind, stored path)`` of every local object's external file: ``"reference"`` (an armature's
    reference folder) or ``"cache"`` (a skin's bake)."""
    for ob in bpy.data.objects:
        if ob.library is not None or ob.override_library is not None:
            continue                      # the library's own file keeps them (:func:`resolved` reads them there)
        if ob.type == "ARMATURE" and ob.get(REFERENCE_PROP):
            yield ob, "reference", str(ob[REFERENCE_PROP])
        for mod in ob.modifiers:
            if mod.type == "MESH_CACHE" and mod.name == CACHE_MODIFIER and mod.filepath:
                yield ob, "cache", mod.filepath


def _store(ob, kind, path: Path, relative_to: Path | None):
    """Point ``ob``'s file of ``kind`` at ``path``: relative (``//``) to the folder ``relative_to``, else
    absolute."""
    text = str(path)
    if relative_to is not None:
        try:
            text = "//" + os.path.relpath(path, relative_to).replace(os.sep, "/")
        except ValueError:                # Windows: another drive has no relative path; absolute then
            pass
    _store_text(ob, kind, text)


def _store_text(ob, kind, text: str):
    if kind == "reference":
        ob[REFERENCE_PROP] = text
    else:
        ob.modifiers[CACHE_MODIFIER].filepath = text


# what save_pre changed, put back by save_post when the save was a copy (the file in memory stays where it was)
_BEFORE: list = []


@persistent
def keep_beside(filepath, *_):
    """``save_pre``: every hand's external files copied into ``anatomic_hand_cache`` beside ``filepath`` (the
    file being saved) unless they are there already. The reference folder's path is stored relative to the
    new file (a custom property, which Blender does not remap). The cache's (a modifier's path) relative to
    the file as it is now, which Save As, with its *Remap Relative* option on (the default), rebases onto the
    new file's folder, so the saved file is portable (absolute while the file is unsaved: :func:`relative_after`
    makes it relative). With that option off the saved path still leads from the old folder; the handlers
    cannot see the option, and :func:`find_moved` finds the cache beside the file when it is opened (tested)."""
    _BEFORE.clear()
    if not filepath:                      # the startup file (File > Defaults > Save Startup File): nothing to keep
        return
    target = Path(filepath).parent / CACHE_FOLDER
    now = Path(bpy.path.abspath("//")) if bpy.data.filepath else None
    for ob, kind, stored in list(_hand_files()):
        _BEFORE.append((ob.name, kind, stored))
        src = resolved(stored)
        if not src.exists():
            continue                      # nothing to keep (the user's own problem, reported where it is used)
        dst = target / src.name
        if src.resolve() != dst.resolve():
            if dst.exists() and (src.is_dir() or dst.stat().st_size != src.stat().st_size):
                # another folder or file of that name is there (two hands' "out" folders, a warp run again into
                # the same folder): this one gets a name of its own
                dst = target / f"{src.stem}_{uuid.uuid4().hex[:8]}{src.suffix}"
            if not dst.exists():
                target.mkdir(parents=True, exist_ok=True)
                if src.is_dir():
                    shutil.copytree(src, dst)
                else:
                    shutil.copy2(src, dst)
        _store(ob, kind, dst, Path(filepath).parent if kind == "reference" else now)


@persistent
def relative_after(filepath, *_):
    """``save_post``: after a copy (Save Copy: the file in memory is not the one written) the paths as they were;
    else a cache path left absolute by the first save of an unsaved file, relative now."""
    before, _BEFORE[:] = list(_BEFORE), []
    if not filepath:
        return
    if not bpy.data.filepath or Path(bpy.data.filepath).resolve() != Path(filepath).resolve():
        for name, kind, stored in before:
            ob = bpy.data.objects.get(name)
            if ob is not None:
                _store_text(ob, kind, stored)
        return
    here = Path(filepath).parent
    for ob, kind, stored in list(_hand_files()):
        path = Path(bpy.path.abspath(stored))
        if kind == "cache" and not stored.startswith("//") and path.parent == here / CACHE_FOLDER:
            _store(ob, kind, path, here)


@persistent
def find_moved(*_):
    """``load_post``: a bake whose cache is not where its path says, but in ``anatomic_hand_cache`` beside the
    .blend (the project folder moved), points there again."""
    for ob, kind, stored in list(_hand_files()):
        if kind == "cache" and not Path(bpy.path.abspath(stored)).exists():
            found = resolved(stored)
            if found.exists():
                _store(ob, kind, found, Path(bpy.path.abspath("//")))


_HANDLERS = ((bpy.app.handlers.save_pre, keep_beside), (bpy.app.handlers.save_post, relative_after),
             (bpy.app.handlers.load_post, find_moved))


def register():
    for handlers, fn in _HANDLERS:
        if fn not in handlers:
            handlers.append(fn)


def unregister():
    for handlers, fn in _HANDLERS:
        if fn in handlers:
            handlers.remove(fn)
