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

from . import schema, stops
from .errors import AnatomicHandError, MeshError, UnitsError

UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
WRITTEN_BY = "anatomic-hand"       # the mark of our JSON outputs and .npz archives (:mod:`.outputs`)


def written_by(command: str) -> str:
    """The mark a command's files carry: ``"anatomic-hand weights"``."""
    return f"{WRITTEN_BY} {command}"


def umask() -> int:
    """The process's umask (reading it means setting it, so it is set back at once)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask
# largest extent of a hand (with or without forearm) that we accept, in mm
PLAUSIBLE_EXTENT_MM = (60.0, 1500.0)


def unit_factor(units: str) -> float:
    try:
        return UNIT_TO_MM[units]
    except (KeyError, TypeError):
        raise UnitsError(f"unknown unit {units!r}; use one of {', '.join(UNIT_TO_MM)}") from None


# the words a file's "units" may start with (the shared MakeHuman skeleton says "millimetre, same frame as ...")
UNIT_WORDS = {"mm": "mm", "millimetre": "mm", "millimetres": "mm", "millimeter": "mm", "millimeters": "mm",
              "cm": "cm", "centimetre": "cm", "centimetres": "cm", "centimeter": "cm", "centimeters": "cm",
              "m": "m", "metre": "m", "metres": "m", "meter": "m", "meters": "m"}


def file_units(data: dict, where, default: str) -> float:
    """Millimetres per unit of a document whose own ``units`` (when present) wins over ``default``."""
    import re

    if data.get("units") is None:
        return unit_factor(default)
    units = data["units"]
    # a unit word, optionally after a positive number ("1000 mm": what anatomic-hand rig writes for a mesh
    # in metres it scaled by 1000)
    m = re.match(r"\s*(\d+(?:\.\d*)?(?:[eE][-+]?\d+)?)?\s*([A-Za-z]+)", units) if isinstance(units, str) else None
    word = m.group(2).lower() if m else None
    times = float(m.group(1)) if m and m.group(1) else 1.0
    if word not in UNIT_WORDS or not 0 < times < 1e9:
        where["units"].fail(f"unknown unit {units!r}; use one of {', '.join(UNIT_TO_MM)}")
    return times * UNIT_TO_MM[UNIT_WORDS[word]]


def check_hand_size(vertices_mm, what="mesh"):
    extent = float(np.ptp(np.asarray(vertices_mm), axis=0).max())
    lo, hi = PLAUSIBLE_EXTENT_MM
    if not lo <= extent <= hi:
        raise UnitsError(f"the {what} is {extent:.4g} mm across, which is not a plausible hand "
                         f"({lo:.0f}-{hi:.0f} mm); pass the right --units (mm, cm or m)")


@contextmanager
def atomic_path(path, fresh=False):
    """Yield a temporary path next to ``path``; rename it onto ``path`` only if the block succeeds. With
    ``fresh`` the temporary name does not exist yet (a writer that keeps a backup of what it overwrites, as
    Blender does, then keeps none); the block must create it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = None
    try:
        with stops.held():               # a stop here cannot leave a temporary file the cleanup does not know
            fd, tmp = tempfile.mkstemp(prefix=f".{path.name[:80]}.", suffix=".tmp" + path.suffix, dir=path.parent)
            os.close(fd)
        if fresh:
            os.unlink(tmp)
        yield Path(tmp)
        if not os.path.isfile(tmp):
            raise AnatomicHandError(f"nothing was written to {path}")
        os.chmod(tmp, 0o666 & ~umask())      # mkstemp makes private files; the result gets the usual mode
        stops.raise_if_stopped()
        os.replace(tmp, path)
    finally:
        with stops.held(raise_after=False):
            if tmp is not None and os.path.exists(tmp):
                os.unlink(tmp)


def write_json(path, data):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1))


def _existing_file(path, what, error=AnatomicHandError) -> Path:
    path = Path(path)
    if path.is_dir():
        raise error(f"{what} {path} is a folder, not a file")
    if not path.is_file():
        raise error(f"{what} {path} does not exist")
    return path


MAX_JSON_BYTES = 200 * 2 ** 20     # no input document of ours comes near this


def read_json(path, what="file"):
    """A JSON document; NaN, Infinity and a key given twice in one object (which value was meant?) are
    refused."""
    path = _existing_file(path, what)
    try:
        if path.stat().st_size > MAX_JSON_BYTES:
            raise AnatomicHandError(f"{what} {path} is {path.stat().st_size / 2 ** 20:.0f} MB, too large for one")
        return json.loads(path.read_text(), parse_constant=_no_constant, object_pairs_hook=_no_duplicates)
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as e:
        raise AnatomicHandError(f"{what} {path} is not valid JSON: {e}") from None
    except OSError as e:
        raise AnatomicHandError(f"cannot read {what} {path}: {e.strerror}") from None


def _no_constant(name):
    raise json.JSONDecodeError(f"{name} is not a JSON number", name, 0)


def _no_duplicates(pairs):
    out = {}
    for k, v in pairs:
        if k in out:
            raise json.JSONDecodeError(f"the key {k!r} is given twice in one object", k, 0)
        out[k] = v
    return out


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

    path = _existing_file(path, "mesh file", MeshError)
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


MIN_BONE_MM = 0.1      # a bone shorter than this has no direction to weight along


def read_skeleton_segments(path, units="mm"):
    """A user skeleton file ``{"units", "bones": {name: {"parent", "head", "tail"}}}`` (the schema of
    shared/data/makehuman_hand) as ``(names, parent indices (-1: root), heads_mm, tails_mm)``. The file's own
    ``units`` wins over ``units``; one root, no cycles, no bone its own parent, none of zero length."""
    data = read_json(path, "skeleton file")
    where = schema.Where(Path(path).name)
    schema.mapping(data, where, ["bones"])
    bones = schema.mapping(data["bones"], where["bones"])
    if not bones:
        where["bones"].fail("holds no bone")
    factor = file_units(data, where, units)
    names, parents, heads, tails = [], [], [], []
    for name, bone in bones.items():
        w = where["bones"][name]
        schema.mapping(bone, w, ["head", "tail"])
        h, t = schema.vector(bone["head"], w["head"]) * factor, schema.vector(bone["tail"], w["tail"]) * factor
        if np.linalg.norm(t - h) < MIN_BONE_MM:
            w.fail(f"head and tail coincide (the bone is {np.linalg.norm(t - h):.3g} mm long)")
        names.append(name)
        parents.append(bone.get("parent"))
        heads.append(h)
        tails.append(t)
    parent_idx = schema.tree(names, parents, where["bones"])
    return names, parent_idx, np.array(heads), np.array(tails)


def sparse_arrays(matrix, prefix="") -> dict:
    """The arrays of a sparse matrix in CSR form, named as ``scipy.sparse.save_npz`` names them (``data``,
    ``indices``, ``indptr``, ``shape``), each after ``prefix``: the one layout for sparse matrices in files."""
    W = sp.csr_matrix(matrix)
    return {prefix + "data": W.data, prefix + "indices": W.indices, prefix + "indptr": W.indptr,
            prefix + "shape": np.array(W.shape)}


def sparse_matrix(arrays, prefix="") -> sp.csr_matrix:
    """Inverse of :func:`sparse_arrays` (``arrays``: an npz archive or a dict)."""
    return sp.csr_matrix((arrays[prefix + "data"], arrays[prefix + "indices"], arrays[prefix + "indptr"]),
                         shape=tuple(int(x) for x in arrays[prefix + "shape"]))


def write_weights(path, weights, bone_names):
    """``weights.npz``: CSR arrays ``data``, ``indices``, ``indptr``, ``shape`` (:func:`sparse_arrays`) and
    ``bones`` (column names); one row per mesh vertex in the mesh's order. :func:`read_weights` returns a CSR
    matrix."""
    write_npz(path, mark="weights", **sparse_arrays(weights), bones=np.array(list(bone_names)), format="csr")


def read_weights(path):
    """``(CSR weights (n, B), bone names)`` of a ``weights.npz``, checked: consistent CSR arrays, finite
    weights in [0, 1], one name per column."""
    z = read_npz(path, "weights file", ("data", "indices", "indptr", "shape", "bones"))
    try:
        shape = tuple(int(x) for x in z["shape"])
        data, indices, indptr = (np.asarray(z[k]) for k in ("data", "indices", "indptr"))
        bones = [str(b) for b in np.atleast_1d(z["bones"])]
        ok = (len(shape) == 2 and data.ndim == indices.ndim == indptr.ndim == 1 and len(data) == len(indices)
              and indptr.shape == (shape[0] + 1,) and len(bones) == shape[1] and np.issubdtype(data.dtype, np.number)
              and np.issubdtype(indices.dtype, np.integer) and np.issubdtype(indptr.dtype, np.integer))
        ok = ok and indptr[0] == 0 and indptr[-1] == len(data) and (np.diff(indptr) >= 0).all()
        ok = ok and (len(indices) == 0 or (indices.min() >= 0 and indices.max() < shape[1]))
        ok = ok and np.isfinite(data).all() and (data >= -1e-9).all() and (data <= 1 + 1e-9).all()
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise AnatomicHandError(f"weights file {path} is damaged (its sparse arrays do not fit together, or a "
                                f"weight lies outside [0, 1]); write it again with anatomic-hand weights")
    return sparse_matrix({"data": data.astype(float), "indices": indices, "indptr": indptr, "shape": shape}), bones


def read_landmarks(path, units="mm") -> dict:
    """A landmark file (ANATOMY.md schema) as name -> (3,) in mm; its own ``units`` wins over ``units``."""
    data = read_json(path, "landmark file")
    where = schema.Where(Path(path).name)
    schema.mapping(data, where, ["landmarks"])
    lms = schema.mapping(data["landmarks"], where["landmarks"])
    factor = file_units(data, where, units)
    return {k: schema.vector(v, where["landmarks"][k]) * factor for k, v in lms.items()}


def write_synthetic_scan(stem: Path, scan, truth: dict, subject):
    """``stem.ply``, ``stem.landmarks.json``, ``stem.truth.json`` (``truth``, from :func:`.synth.truth_dict`)
    and ``stem.truth.ply`` (the noise-free surface) of a simulated scan."""
    stem = Path(stem)
    write_ply(stem.with_suffix(".ply"), scan.vertices, scan.faces)
    write_json(Path(f"{stem}.landmarks.json"), landmark_file(scan.landmarks))
    write_json(Path(f"{stem}.truth.json"), truth)
    write_ply(Path(f"{stem}.truth.ply"), subject.posed_vertices, subject.faces)


def landmark_file(points: dict, units="mm") -> dict:
    """The landmark-file schema of ANATOMY.md."""
    return {"units": units, "landmarks": {k: np.round(np.asarray(v, float), 6).tolist() for k, v in points.items()}}


def write_npz(path, *, mark=None, **arrays):
    """A compressed ``.npz`` written atomically, marked as ours: ``written_by`` holds "anatomic-hand" and the
    command (``mark``) whose file it is, where it is one command's output (:func:`.outputs.file_is_ours`)."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, written_by=np.array(written_by(mark) if mark else WRITTEN_BY), **arrays)


def read_npz(path, what, required):
    """The arrays of an ``.npz`` file (never unpickled), with those in ``required`` present."""
    import zipfile

    path = _existing_file(path, what)
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != b"PK\x03\x04":
        raise AnatomicHandError(f"{what} {path} is not an .npz file (numpy's zip archive of arrays)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile) as e:
        reason = "it holds Python objects, which are never loaded" if "pickle" in str(e) else str(e)
        raise AnatomicHandError(f"{what} {path} is damaged or not of this kind: {reason}") from None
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
    z = read_npz(fit_dir / "normalised_skeleton.npz", "fit skeleton", ("bones", "heads", "tails", "affine"))
    shape = RestShape(vertices=v, heads=z["heads"].astype(float), tails=z["tails"].astype(float),
                      affine=z["affine"].astype(float))
    return shape, [str(b) for b in z["bones"]]


MODEL_ARRAYS = ("mean", "modes", "variances", "faces", "skeleton_mean", "skeleton_modes", "scores")


def write_model(path, model):
    """``model.npz``: the arrays of a :class:`~.shape_model.ShapeModel` plus its metadata as JSON."""
    meta = {"format": "anatomic-hand shape model", "version": 1, "units": "mm", "side": model.side,
            "bone_names": list(model.bone_names), "total_variance": model.total_variance,
            "sources": list(model.sources), "quality": model.quality, "presets": model.presets}
    write_npz(path, mark="model", meta=np.array(json.dumps(meta)),
              **{k: getattr(model, k) for k in MODEL_ARRAYS})


def read_model(path):
    from .shape_model import ShapeModel

    z = read_npz(path, "shape model", MODEL_ARRAYS + ("meta",))
    try:
        meta = json.loads(str(z["meta"]))
        ok = isinstance(meta, dict) and meta.get("format") == "anatomic-hand shape model"
    except ValueError:
        ok = False
    if not ok:
        raise AnatomicHandError(f"{path} is not an anatomic-hand shape model (make one with anatomic-hand model)")
    arrays = {k: z[k] for k in MODEL_ARRAYS}
    _check_model_arrays(path, meta, arrays)
    from .preset_fit import ModelPresets          # above this module (it rigs and measures hands)

    try:
        ModelPresets.from_record(meta.get("presets"))
    except ValueError as e:
        raise AnatomicHandError(f"{path}: its presets are damaged ({e}); make the model again with anatomic-hand "
                                f"model") from None
    return ShapeModel(side=meta["side"], bone_names=tuple(meta["bone_names"]),
                      total_variance=float(meta["total_variance"]), sources=tuple(meta["sources"]),
                      quality=meta.get("quality") or {}, presets=meta.get("presets") or {}, **arrays)


def _check_model_arrays(path, meta, a):
    """Shapes that fit together, finite numbers, positive variances: a damaged model is refused here rather
    than turned into NaN hands later."""
    try:
        K, n = a["modes"].shape[:2]
        B = len(meta["bone_names"])
        ok = (meta.get("side") in ("right", "left") and a["mean"].shape == (n, 3) and a["modes"].shape == (K, n, 3)
              and K >= 1 and a["variances"].shape == (K,) and a["faces"].ndim == 2 and a["faces"].shape[1] == 3
              and a["scores"].ndim == 2 and a["scores"].shape[1] == K and a["skeleton_modes"].shape[0] == K
              and a["skeleton_mean"].shape[0] == B and a["skeleton_modes"].shape[1:] == a["skeleton_mean"].shape
              and len(meta["sources"]) >= 0 and float(meta["total_variance"]) > 0)
        ok = ok and all(np.isfinite(a[k]).all() for k in MODEL_ARRAYS if k != "faces")
        ok = ok and (a["variances"] > 0).all() and a["faces"].min() >= 0 and a["faces"].max() < n
    except (KeyError, TypeError, ValueError, IndexError):
        ok = False
    if not ok:
        raise AnatomicHandError(f"shape model {path} is damaged (arrays of the wrong shape, non-finite numbers or "
                                f"no variance); build it again with anatomic-hand model")


def write_pc2(path, frames, start_frame=1.0, sample_rate=1.0):
    """A point cache (``.pc2``, what Blender's Mesh Cache modifier reads): ``frames (F, n, 3)`` float32 in the
    mesh's own coordinates (:class:`PC2Writer` has the format)."""
    data = np.asarray(frames, np.float32)
    if data.ndim != 3 or data.shape[2] != 3 or not np.isfinite(data).all():
        raise AnatomicHandError("a point cache needs finite (frames, points, 3) positions")
    writer = PC2Writer(path, data.shape[1], data.shape[0], start_frame, sample_rate)
    for frame in data:
        writer.add(frame)
    writer.close()


class PC2Writer:
    """A point cache written a frame at a time (a long bake keeps no frames in memory): the header for
    ``count`` frames of ``n_points`` first, each :meth:`add` appends one ``(n_points, 3)`` frame (float32, the
    mesh's own coordinates) to a temporary file beside ``path`` (:func:`atomic_path`), :meth:`close` renames it
    onto ``path`` once all ``count`` are there, :meth:`abort` (or a failed ``close``) removes it, so ``path`` is
    never half written. The format of :func:`write_pc2`: header ``POINTCACHE2\\0``, version 1, point count,
    start frame, sample rate, count."""

    def __init__(self, path, n_points: int, count: int, start_frame=1.0, sample_rate=1.0):
        import struct
        from contextlib import ExitStack

        self.path, self.n_points, self.count, self.written = Path(path), int(n_points), int(count), 0
        self._stack = ExitStack()
        self.tmp = self._stack.enter_context(atomic_path(self.path))
        self._fh = open(self.tmp, "wb")
        self._fh.write(b"POINTCACHE2\0" + struct.pack("<iiffi", 1, self.n_points, float(start_frame),
                                                      float(sample_rate), self.count))

    def add(self, frame):
        data = np.ascontiguousarray(np.asarray(frame, np.float32))
        if data.shape != (self.n_points, 3) or not np.isfinite(data).all():
            self.abort()
            raise AnatomicHandError(f"a point cache frame needs finite ({self.n_points}, 3) positions")
        self._fh.write(data.tobytes())
        self.written += 1

    def close(self) -> Path:
        self._fh.close()
        if self.written != self.count:
            self.abort()
            raise AnatomicHandError(f"the point cache {self.path} got {self.written} of its {self.count} frames")
        self._stack.close()                   # atomic_path's rename onto path
        return self.path

    def abort(self):
        if not self._fh.closed:
            self._fh.close()
        self._stack.__exit__(AnatomicHandError, AnatomicHandError("aborted"), None)    # removes the temporary


def read_pc2(path):
    """``(frames (F, n, 3) float32, start_frame, sample_rate)`` of a ``.pc2`` file."""
    import struct

    raw = _existing_file(path, "point cache").read_bytes()
    if raw[:12] != b"POINTCACHE2\0" or len(raw) < 32:
        raise AnatomicHandError(f"{path} is not a PC2 point cache")
    _, n, start, rate, count = struct.unpack("<iiffi", raw[12:32])
    if n < 0 or count < 0 or len(raw) != 32 + 12 * n * count:
        raise AnatomicHandError(f"point cache {path} is truncated or damaged")
    return np.frombuffer(raw[32:], np.float32).reshape(count, n, 3), start, rate


def read_muscle_grids(path, n_vertices, bone_names):
    """A muscle-grid JSON ``{"muscles": {id: {"grid", "thickness_mm", "skin_distance_mm", "bones"}}}``."""
    from .muscles.geometric import grid_from_dict

    data = read_json(path, "muscle grid file")
    muscles = data.get("muscles") if isinstance(data, dict) else None
    if not isinstance(muscles, dict) or not muscles:
        raise AnatomicHandError(f"{path}: expected {{'muscles': {{id: {{'grid': [[vertex ids]], ...}}}}}}")
    return tuple(grid_from_dict(k, v, n_vertices, bone_names) for k, v in muscles.items())


# ---------------------------------------------------------------------------------------------------------
# The skeleton record a Blender hand carries
# ---------------------------------------------------------------------------------------------------------
SKELETON_RECORD = "anatomic-hand skeleton record 1"


def skeleton_record(skel) -> str:
    """Every field of a :class:`~.skeleton.Skeleton` as JSON text, at full precision (floats round-trip
    exactly): what each hand armature stores in the .blend, so that its controls pose *its* skeleton (the
    built-in reference's, a personal hand's, or the one fitted into an artist's mesh) with nothing else."""
    import dataclasses

    doc = {"format": SKELETON_RECORD}
    for f in dataclasses.fields(skel):
        v = getattr(skel, f.name)
        if isinstance(v, np.ndarray):
            doc[f.name] = {"dtype": v.dtype.str, "shape": list(v.shape), "data": v.ravel().tolist()}
        else:
            doc[f.name] = list(v) if isinstance(v, tuple) else v
    return json.dumps(doc)


def read_skeleton_record(text):
    """Inverse of :func:`skeleton_record`, checked (a record edited by hand is refused, not half used)."""
    import dataclasses

    from .errors import SkeletonError
    from .skeleton import Skeleton

    try:
        doc = json.loads(text)
        if doc.get("format") != SKELETON_RECORD:
            raise ValueError("unknown format")
        values = {}
        for f in dataclasses.fields(Skeleton):
            v = doc[f.name]
            if isinstance(v, dict):
                arr = np.array(v["data"], dtype=np.dtype(v["dtype"])).reshape(v["shape"])
                if arr.dtype.kind == "f" and not np.isfinite(arr).all():
                    raise ValueError(f"{f.name} is not finite")
                values[f.name] = arr
            else:
                values[f.name] = tuple(str(x) for x in v) if isinstance(v, list) else str(v)
        skel = Skeleton(**values)
        B, D = len(skel.base_names), len(skel.dof_labels)
        ok = (skel.parents.shape == (B,) and skel.heads.shape == skel.tails.shape == (B, 3)
              and skel.frames.shape == (B, 3, 3) and skel.deform.shape == (B,) and skel.dof_bone.shape == (D,)
              and skel.dof_axis.shape == (D, 3) and skel.dof_min.shape == skel.dof_max.shape == (D,)
              and (skel.dof_min <= skel.dof_max).all() and len(skel.dof_sources) == D
              and all(-1 <= p < b for b, p in enumerate(skel.parents.tolist()))       # parents first
              and ((0 <= skel.dof_bone) & (skel.dof_bone < B)).all())
        if not ok:
            raise ValueError("inconsistent arrays")
    except (ValueError, TypeError, KeyError, AttributeError) as e:
        raise SkeletonError(f"the hand's stored skeleton is damaged ({e}); add the hand again") from None
    return skel
