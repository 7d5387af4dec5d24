"""Where the commands put their results: the one writer of output folders and output files.

The rules, which the README's "What the tool refuses" repeats for users:

- An output is checked at the door (:func:`check_folder`, :func:`check_file`), before any work: a file where
  a folder is wanted (or the reverse), a device such as ``/dev/null``, a parent that cannot be created or
  written, and an existing output that anatomic-hand did not write are refused.
- Everything is written under a temporary name (a hidden ``.NAME.*.partial`` folder, a hidden file beside
  the target) and moved into place only when complete, so a failure or Ctrl-C leaves nothing behind: no
  partial folder, no stray temporary, no parent folder made for nothing.
- An existing folder is written into only when the same command wrote it (its :data:`MARKER` names the
  command and the files) or with ``overwrite``. With the same command's marker, its files are replaced and
  the ones the previous run listed and this one no longer writes are removed; with ``overwrite`` only the
  files this run writes are replaced. Nothing else is touched, a folder the tool did not create is never
  deleted, a file is never written through a symbolic link, and a command never replaces its own input.
- An existing file is replaced only when the same command wrote it (:func:`file_is_ours`) or with
  ``overwrite``.
- Ctrl-C, SIGTERM and SIGHUP end a command (:mod:`.stops`): no output is moved into place once one has
  arrived (a batch folder's marker, which lists what was finished, excepted), and a folder's files are
  replaced all or none; the temporary folder of a run that was killed outright is removed by the next run
  into the same place.
- New folders and files get the mode the user's umask gives.
"""
from __future__ import annotations

import glob
import json
import os
import shutil
import tempfile
import zipfile
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

from . import stops
from .errors import OutputError
from .io import WRITTEN_BY, atomic_path, umask, written_by

MARKER = ".anatomic-hand.json"     # in every output folder: who wrote it and which files


def _existing_ancestor(path: Path) -> Path:
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_parent(path: Path):
    """The folder that will hold ``path`` exists or can be made, and can be written."""
    anc = _existing_ancestor(path.parent)
    if not anc.is_dir():
        raise OutputError(f"cannot create {path}: {anc} is not a folder")
    _check_writable(anc, f"cannot create {path}")


def _check_writable(folder: Path, what: str):
    """Make and remove a temporary folder in ``folder``: permissions alone do not tell (root, read-only mounts)."""
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".anatomic-hand-probe.", dir=folder))
    except OSError as e:
        raise OutputError(f"{what}: {folder} is not writable ({e.strerror})") from None


MIN_FREE_MARGIN = 1.2          # an output must fit the free disk with this margin


def check_space(path, need_bytes: int, what: str):
    """Refuse, at the door, an output of about ``need_bytes`` that would not fit the free disk where it goes."""
    anc = _existing_ancestor(Path(os.path.abspath(path)))
    free = shutil.disk_usage(anc).free
    if need_bytes * MIN_FREE_MARGIN > free:
        raise OutputError(f"{what} would take about {_size(need_bytes)}, but {anc} has {_size(free)} free")


def _size(n_bytes) -> str:
    return f"{n_bytes / 2 ** 30:.1f} GB" if n_bytes >= 2 ** 30 else f"{n_bytes / 2 ** 20:.0f} MB"


def _make_parents(folder: Path) -> list:
    """Create ``folder`` and its missing parents; the ones made, deepest first (to remove after a failure)."""
    made = []
    p = folder
    while not p.exists():
        made.append(p)
        p = p.parent
    for p in reversed(made):
        p.mkdir()
    return made


def _remove_if_empty(folders):
    for p in folders:
        try:
            p.rmdir()
        except OSError:
            break


def _listed_files(folder: Path, command: str | None = None) -> dict | None:
    """``{relative name: (size, mtime_ns)}`` of the files the marker of ``folder`` says anatomic-hand
    (``command``, when given) wrote, or None when it has no valid marker (of that command). Names that would
    leave the folder are never returned."""
    try:
        doc = json.loads((folder / MARKER).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("written_by") != WRITTEN_BY or not isinstance(doc.get("files"), dict):
        return None
    if command is not None and doc.get("command") != command:
        return None
    safe = {}
    for name, stamp in doc["files"].items():
        rel = PurePosixPath(name)
        if rel.is_absolute() or ".." in rel.parts or not rel.parts or rel.parts[0] == MARKER:
            continue
        safe[str(rel)] = tuple(stamp) if isinstance(stamp, list) and len(stamp) == 2 else None
    return safe


def _stamp(path: Path):
    st = path.stat()
    return (st.st_size, st.st_mtime_ns)


def _unchanged(folder: Path, rel: str, listed: dict) -> bool:
    """Whether ``folder/rel`` is still the file the marker listed (same size and time): a file the user
    edited since counts as the user's."""
    p = folder / rel
    return rel in listed and listed[rel] is not None and p.is_file() and not p.is_symlink() and \
        _stamp(p) == listed[rel]


def folder_is_ours(folder, command: str | None = None) -> bool:
    return _listed_files(Path(folder), command) is not None


def file_is_ours(path, command: str) -> bool:
    """Whether ``path`` is a file ``command`` wrote: a JSON object or an .npz archive carrying
    :func:`written_by`. Other files (.blend, pictures, anything else) count as the user's."""
    import numpy as np

    path = Path(path)
    try:
        if path.suffix.lower() == ".npz":
            with zipfile.ZipFile(path) as z:
                if "written_by.npy" not in z.namelist():
                    return False
            with np.load(path, allow_pickle=False) as data:
                return str(data["written_by"]) == written_by(command)
        if path.suffix.lower() == ".json":
            doc = json.loads(path.read_text())
            return isinstance(doc, dict) and doc.get("written_by") == written_by(command)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        return False
    return False


def check_folder(path, overwrite=False, command: str | None = None, inputs=(), writes=()) -> Path:
    """Refuse, before any work, an output folder ``command`` may not write (see the module docstring), and
    one holding among ``inputs`` a file that this run would replace: one named in ``writes`` (the names the
    command writes, where it knows them) or that its last run there wrote (the folder's own feature points
    given back to ``warp --overwrite``)."""
    path = Path(os.path.abspath(path))
    if path.exists() or path.is_symlink():
        if not path.is_dir():
            raise OutputError(f"{path} exists and is not a folder; name a new folder for the output")
        _check_writable(path, "cannot write into it")
        listed = set(_listed_files(path, command) or {}) | set(writes)
        for src in (Path(i) for i in inputs if i is not None):
            for rel in listed:
                dst = path / rel
                if dst.exists() and src.exists() and os.path.samefile(dst, src):
                    raise OutputError(f"{dst} is an input of {command}; write the output to another folder")
        if not overwrite and not folder_is_ours(path, command):
            held = sorted(p.name for p in path.iterdir() if not _is_partial(p))
            if held:
                more = f" and {len(held) - 3} more" if len(held) > 3 else ""
                whose = "another anatomic-hand command wrote" if folder_is_ours(path) else \
                    "files anatomic-hand did not write"
                raise OutputError(f"{path} already holds {whose} ({', '.join(held[:3])}{more}); "
                                  f"choose a new or empty folder, or pass --overwrite to replace only the files "
                                  f"this command writes")
    else:
        _check_parent(path)
    return path


def check_file(path, suffix, command: str, overwrite=False, inputs=()) -> Path:
    """Refuse, before any work, an output file ``command`` may not write: another suffix than ``suffix``, a
    folder or device of that name, one of the command's ``inputs``, or a file that command did not write
    (unless ``overwrite``)."""
    path = Path(os.path.abspath(path))
    if path.suffix.lower() != suffix:
        raise OutputError(f"{path}: the file to write must end in {suffix}")
    if path.exists() or path.is_symlink():
        if path.is_dir():
            raise OutputError(f"{path} is a folder; name the {suffix} file to write")
        if not path.is_file():
            raise OutputError(f"{path} is not a regular file; name the {suffix} file to write")
        for src in inputs:
            if src is not None and Path(src).exists() and os.path.samefile(src, path):
                raise OutputError(f"{path} is also an input of this command; write the result elsewhere")
        _check_writable(path.parent, f"cannot replace {path}")
        if not overwrite and not file_is_ours(path, command):
            raise OutputError(f"{path} exists and was not written by anatomic-hand {command}; choose another "
                              f"name, or pass --overwrite to replace it")
    else:
        _check_parent(path)
    return path


def _write_marker(folder: Path, command: str, files):
    """The marker listing ``files`` (relative names, present in ``folder``) with their size and time."""
    stamps = {rel: list(_stamp(folder / rel)) for rel in sorted(files) if (folder / rel).is_file()}
    doc = {"written_by": WRITTEN_BY, "command": command, "files": stamps}
    with stops.held(), atomic_path(folder / MARKER) as tmp:   # written whole, even by a stopped batch
        tmp.write_text(json.dumps(doc, indent=1))


def _inside_links(target: Path, rel: str) -> bool:
    """Whether ``target/rel`` or a folder on the way to it below ``target`` is a symbolic link."""
    p = target
    for part in PurePosixPath(rel).parts:
        p = p / part
        if p.is_symlink():
            return True
    return False


def _install(tmp: Path, target: Path, command: str, existing: bool, overwrite=False, inputs=()):
    files = sorted(str(p.relative_to(tmp).as_posix()) for p in tmp.rglob("*") if p.is_file() and p.name != MARKER)
    if not files:
        raise OutputError(f"{command} wrote nothing into {target}")
    stops.raise_if_stopped()
    if not existing:
        _write_marker(tmp, command, files)
        try:
            os.rename(tmp, target)
        except OSError:
            raise OutputError(f"{target} appeared while {command} ran (another run into the same place?); "
                              f"this run's result was not kept") from None
        return
    old = _listed_files(target, command) or {}
    sources = [Path(i) for i in inputs if i is not None and Path(i).exists()]
    theirs = []
    for rel in files:                 # every check before the first file is replaced
        dst = target / rel
        if _inside_links(target, rel):
            raise OutputError(f"{dst} is or lies behind a symbolic link; {command} does not write through links")
        if dst.is_dir():
            raise OutputError(f"cannot replace the folder {dst} with a file")
        if dst.exists() and any(os.path.samefile(dst, src) for src in sources):
            raise OutputError(f"{dst} is an input of {command}; write the output to another folder")
        if dst.exists() and not _unchanged(target, rel, old):
            theirs.append(rel)
    if theirs and not overwrite:
        raise OutputError(f"{target} holds {', '.join(theirs[:3])}, which {command} did not write or which "
                          f"changed since; nothing was replaced (pass --overwrite to replace them)")
    with stops.held():                # a stop cannot leave the folder half old, half new
        for rel in files:
            dst = target / rel
            dst.parent.mkdir(parents=True, exist_ok=True)
            os.replace(tmp / rel, dst)
        for rel in sorted(set(old) - set(files)):
            stale = target / rel
            if not _unchanged(target, rel, old) or any(os.path.samefile(stale, s) for s in sources):
                continue              # edited since, or an input: the user's now
            stale.unlink()
            parent = stale.parent
            while parent != target and parent.is_dir() and not any(parent.iterdir()):
                parent.rmdir()
                parent = parent.parent
        _write_marker(target, command, files)


PARTIAL = ".partial"


def _is_partial(p: Path) -> bool:
    return p.name.startswith(".") and p.name.endswith(PARTIAL) and p.is_dir()


def _host() -> str:
    import socket

    return "".join(c if c.isalnum() else "-" for c in socket.gethostname())[:40] or "host"


def _temp_name(target: Path) -> str:
    """``.NAME.HOST.PID.`` (the name cut short, so that a long name still leaves room); mkdtemp adds a random
    part without dots and :data:`PARTIAL`."""
    return f".{target.name[:80]}.{_host()}.{os.getpid()}."


def _remove_dead_partials(folder: Path, target: Path):
    """Temporary folders of earlier runs into ``target`` on this machine whose process is gone (killed
    outright)."""
    stem, host = f".{target.name[:80]}", _host()
    for p in folder.glob(f"{glob.escape(stem)}.*{PARTIAL}"):
        parts = p.name[:-len(PARTIAL)].rsplit(".", 3)
        if len(parts) != 4 or parts[0] != stem or parts[1] != host or not parts[2].isdigit():
            continue
        if int(parts[2]) != os.getpid() and not _alive(int(parts[2])):
            shutil.rmtree(p, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    return True


@contextmanager
def output_folder(path, command: str, overwrite=False, inputs=()):
    """Yield a temporary folder to write a command's whole output into; it becomes ``path`` (or is merged
    into the existing ``path``, see the module docstring) only when the block succeeds. ``inputs``: the
    command's input files, which it never replaces."""
    target = check_folder(path, overwrite, command, inputs)
    existing = target.is_dir()
    made = [] if existing else _make_parents(target.parent)
    beside = target if existing else target.parent
    _remove_dead_partials(beside, target)
    tmp = Path(tempfile.mkdtemp(prefix=_temp_name(target), suffix=PARTIAL, dir=beside))
    os.chmod(tmp, 0o777 & ~umask())
    done = False
    try:
        yield tmp
        _install(tmp, target, command, existing, overwrite, inputs)
        done = True
    finally:
        with stops.held(raise_after=False):       # a second stop does not cut the cleanup short
            if tmp.exists():
                shutil.rmtree(tmp, ignore_errors=True)
            if not done:
                _remove_if_empty(made)


@contextmanager
def output_file(path, suffix, command: str, overwrite=False, inputs=()):
    """Yield a temporary path to write one output file to; it replaces ``path`` only when the block succeeds
    (the temporary name does not exist yet, so a writer that keeps backups of what it overwrites, such as
    Blender's, leaves none)."""
    target = check_file(path, suffix, command, overwrite, inputs)
    made = _make_parents(target.parent)
    done = False
    try:
        with atomic_path(target, fresh=True) as tmp:
            yield tmp
        done = True
    finally:
        if not done:
            _remove_if_empty(made)


@contextmanager
def marked_folder(path, command: str, overwrite=False):
    """A folder that collects the outputs of several steps (``fit-batch``, ``demo``): checked like an output
    folder, created (with its marker) at once, so a run that is stopped can be resumed; each step writes its
    own part through :func:`output_folder` or :func:`output_file`. The marker lists the files directly in
    the folder that this command wrote (never what was there before)."""
    target = check_folder(path, overwrite, command)
    made = _make_parents(target)
    listed = _listed_files(target, command)
    before = {p.name for p in target.iterdir()}
    if listed is None:
        listed = {}
        if MARKER not in before:
            _write_marker(target, command, [])
    try:
        yield target
    finally:
        with stops.held(raise_after=False):     # what was finished, listed whole, stopped or not
            new = {p.name for p in target.iterdir()
                   if p.is_file() and p.name not in before and not p.name.startswith(".")}
            mine = {rel for rel in listed if "/" not in rel and (target / rel).is_file()}
            if MARKER not in before or folder_is_ours(target, command):
                _write_marker(target, command, mine | new)
            if made and not any(p for p in target.iterdir() if p.name != MARKER):
                (target / MARKER).unlink()
                _remove_if_empty(made)
