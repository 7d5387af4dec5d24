"""Files: meshes (PLY/OBJ/STL/OFF through trimesh), landmark, skeleton and weight files.

Every writer goes to a temporary name in the target folder and renames, so a failure never leaves a
half-written file. Readers validate and raise :class:`~.errors.AnatomicHandError` subclasses with messages
a user can act on.
"""
from __future__ import annotations

import json
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from .errors import AnatomicHandError, MeshError, SkeletonError, UnitsError

UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
# largest extent of a hand (with or without forearm) that we accept, in mm
PLAUSIBLE_EXTENT_MM = (60.0, 1500.0)


def unit_factor(units: str) -> float:
    try:
        return UNIT_TO_MM[units]
    except KeyError:
        raise UnitsError(f"unknown unit {units!r}; use one of {', '.join(UNIT_TO_MM)}") from None


def check_hand_size(vertices_mm, what="mesh"):
    extent = float(np.ptp(np.asarray(vertices_mm), axis=0).max())
    lo, hi = PLAUSIBLE_EXTENT_MM
    if not lo <= extent <= hi:
        raise UnitsError(f"the {what} is {extent:.4g} mm across, which is not a plausible hand "
                         f"({lo:.0f}-{hi:.0f} mm); pass the right --units (mm, cm or m)")


@contextmanager
def atomic_path(path):
    """Yield a temporary path next to ``path``; rename it onto ``path`` only if the block succeeds."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)        # mkstemp makes private files; the result gets the usual mode
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


@contextmanager
def atomic_folder(path):
    """Yield a temporary folder beside ``path``; it replaces ``path`` only if the block succeeds (a failed
    command leaves neither a half-written folder nor a stray temporary one)."""
    import shutil

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        tmp.rename(path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)


def write_json(path, data):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1))


def read_json(path, what="file"):
    path = Path(path)
    if not path.is_file():
        raise AnatomicHandError(f"{what} {path} does not exist")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise AnatomicHandError(f"{what} {path} is not valid JSON: {e}") from None


def write_ply(path, vertices, faces):
    """Binary little-endian PLY with float32 vertices and int32 triangles."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    with atomic_path(path) as tmp:
        tmp.write_bytes(trimesh.exchange.ply.export_ply(mesh, encoding="binary"))


def read_mesh(path, units="mm", check_size=True):
    """Read a triangle mesh; returns ``(vertices_mm (n, 3), faces (m, 3))`` in the file's vertex order.

    Quads and polygons are triangulated; nothing is merged or reordered.
    """
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise MeshError(f"mesh file {path} does not exist")
    factor = unit_factor(units)
    try:
        loaded = trimesh.load(path, process=False, force="mesh")
    except Exception as e:  # trimesh raises many types for unreadable files
        raise MeshError(f"cannot read {path} as a mesh: {e}") from None
    v = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), float)
    f = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), np.int64)
    if len(v) == 0 or len(f) == 0:
        raise MeshError(f"{path} holds no triangles")
    if not np.isfinite(v).all():
        raise MeshError(f"{path} has NaN or infinite coordinates")
    v = v * factor
    if check_size:
        check_hand_size(v, f"mesh in {path.name}")
    return v, f


def read_skeleton_segments(path, units="mm"):
    """A user skeleton file ``{"units", "bones": {name: {"parent", "head", "tail"}}}`` (the schema of
    shared/data/makehuman_hand) as ``(names, parents, heads_mm, tails_mm)``."""
    data = read_json(path, "skeleton file")
    bones = data.get("bones") if isinstance(data, dict) else None
    if not isinstance(bones, dict) or not bones:
        raise SkeletonError(f"{path}: expected an object with a non-empty 'bones' mapping")
    factor = unit_factor(units)
    names, parents, heads, tails = [], [], [], []
    for name, bone in bones.items():
        try:
            h, t = np.asarray(bone["head"], float), np.asarray(bone["tail"], float)
        except (KeyError, TypeError, ValueError):
            raise SkeletonError(f"{path}: bone {name!r} needs 'head' and 'tail' as [x, y, z]") from None
        if h.shape != (3,) or t.shape != (3,) or not (np.isfinite(h).all() and np.isfinite(t).all()):
            raise SkeletonError(f"{path}: bone {name!r} has a malformed head or tail")
        names.append(name)
        parents.append(bone.get("parent"))
        heads.append(h * factor)
        tails.append(t * factor)
    return names, parents, np.array(heads), np.array(tails)


def write_weights(path, weights, bone_names):
    """``weights.npz``: CSR arrays ``data``, ``indices``, ``indptr``, ``shape`` and ``bones`` (column names);
    one row per mesh vertex in the mesh's order. :func:`read_weights` returns a CSR matrix."""
    W = sp.csr_matrix(weights)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, data=W.data, indices=W.indices, indptr=W.indptr, shape=np.array(W.shape),
                                bones=np.array(list(bone_names)), format="csr")


def read_weights(path):
    z = np.load(path)
    W = sp.csr_matrix((z["data"], z["indices"], z["indptr"]), shape=tuple(z["shape"]))
    return W, [str(b) for b in z["bones"]]


def read_landmarks(path, units="mm") -> dict:
    """A landmark file (ANATOMY.md schema) as name -> (3,) in mm; its own ``units`` wins over ``units``."""
    data = read_json(path, "landmark file")
    lms = data.get("landmarks") if isinstance(data, dict) else None
    if not isinstance(lms, dict):
        raise AnatomicHandError(f"{path}: expected {{'units': ..., 'landmarks': {{name: [x, y, z]}}}}")
    factor = unit_factor(data.get("units", units) if data.get("units") in UNIT_TO_MM else units)
    out = {}
    for k, v in lms.items():
        a = np.asarray(v, float)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise AnatomicHandError(f"{path}: landmark {k!r} is not a finite [x, y, z]")
        out[k] = a * factor
    return out


def landmark_file(points: dict, units="mm") -> dict:
    """The landmark-file schema of ANATOMY.md."""
    return {"units": units, "landmarks": {k: np.round(np.asarray(v, float), 6).tolist() for k, v in points.items()}}


def write_npz(path, **arrays):
    """A compressed ``.npz`` written atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)


def _read_npz(path, what, required):
    path = Path(path)
    if not path.is_file():
        raise AnatomicHandError(f"{what} {path} does not exist")
    try:
        z = np.load(path, allow_pickle=False)
        data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as e:
        raise AnatomicHandError(f"{what} {path} is not a readable .npz file: {e}") from None
    missing = [k for k in required if k not in data]
    if missing:
        raise AnatomicHandError(f"{what} {path} lacks {', '.join(missing)}: is it the right kind of file?")
    return data


def write_rest_skeleton(path, shape, bone_names):
    """``normalised_skeleton.npz`` of a fit: the pose-normalised skeleton (heads, tails, affine per bone)."""
    write_npz(path, bones=np.array(list(bone_names)), heads=shape.heads, tails=shape.tails, affine=shape.affine,
              units=np.array("mm"))


def read_fit_shape(fit_dir):
    """The pose-normalised shape of a fit folder as ``(RestShape, bone names)``."""
    from .skinning import RestShape

    fit_dir = Path(fit_dir)
    v, _ = read_mesh(fit_dir / "normalised.ply")
    z = _read_npz(fit_dir / "normalised_skeleton.npz", "fit skeleton", ("bones", "heads", "tails", "affine"))
    shape = RestShape(vertices=v, heads=z["heads"].astype(float), tails=z["tails"].astype(float),
                      affine=z["affine"].astype(float))
    return shape, [str(b) for b in z["bones"]]


MODEL_ARRAYS = ("mean", "modes", "variances", "faces", "skeleton_mean", "skeleton_modes", "scores")


def write_model(path, model):
    """``model.npz``: the arrays of a :class:`~.shape_model.ShapeModel` plus its metadata as JSON."""
    meta = {"format": "anatomic-hand shape model", "version": 1, "units": "mm", "side": model.side,
            "bone_names": list(model.bone_names), "total_variance": model.total_variance,
            "sources": list(model.sources), "quality": model.quality}
    write_npz(path, meta=np.array(json.dumps(meta)),
              **{k: getattr(model, k) for k in MODEL_ARRAYS})


def read_model(path):
    from .shape_model import ShapeModel

    z = _read_npz(path, "shape model", MODEL_ARRAYS + ("meta",))
    meta = json.loads(str(z["meta"]))
    if meta.get("format") != "anatomic-hand shape model":
        raise AnatomicHandError(f"{path} is not an anatomic-hand shape model (make one with anatomic-hand model)")
    return ShapeModel(side=meta["side"], bone_names=tuple(meta["bone_names"]),
                      total_variance=float(meta["total_variance"]), sources=tuple(meta["sources"]),
                      quality=meta["quality"], **{k: z[k] for k in MODEL_ARRAYS})


def write_pc2(path, frames, start_frame=1.0, sample_rate=1.0):
    """A point cache (``.pc2``, what Blender's Mesh Cache modifier reads): ``frames (F, n, 3)`` float32 in the
    mesh's own coordinates; header ``POINTCACHE2\\0``, version 1, point count, start frame, sample rate, count."""
    import struct

    data = np.ascontiguousarray(np.asarray(frames, np.float32))
    if data.ndim != 3 or data.shape[2] != 3 or not np.isfinite(data).all():
        raise AnatomicHandError("a point cache needs finite (frames, points, 3) positions")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, data.shape[1], float(start_frame), float(sample_rate),
                                                   data.shape[0]))
            fh.write(data.tobytes())


def read_pc2(path):
    """``(frames (F, n, 3) float32, start_frame, sample_rate)`` of a ``.pc2`` file."""
    import struct

    raw = Path(path).read_bytes()
    if raw[:12] != b"POINTCACHE2\0":
        raise AnatomicHandError(f"{path} is not a PC2 point cache")
    _, n, start, rate, count = struct.unpack("<iiffi", raw[12:32])
    return np.frombuffer(raw[32:], np.float32).reshape(count, n, 3), start, rate


def read_muscle_grids(path, n_vertices, bone_names):
    """A muscle-grid JSON ``{"muscles": {id: {"grid", "thickness_mm", "skin_distance_mm", "bones"}}}``."""
    from .muscles.geometric import grid_from_dict

    data = read_json(path, "muscle grid file")
    muscles = data.get("muscles") if isinstance(data, dict) else None
    if not isinstance(muscles, dict) or not muscles:
        raise AnatomicHandError(f"{path}: expected {{'muscles': {{id: {{'grid': [[vertex ids]], ...}}}}}}")
    return tuple(grid_from_dict(k, v, n_vertices, bone_names) for k, v in muscles.items())
