"""The reference folder layout (``anatomic-hand reference --out``, also what ``warp --out`` writes), read back
into a :class:`~.anatomy.reference.Reference` so every command takes a warped hand as it takes the reference.

Files: ``skin.ply``, ``skin_low.ply``, ``embedding.npz``, ``bones/<bone>.ply``, ``skeleton.json`` (with each
bone's ``mass_kg``), ``landmarks.json``, ``feature_points.json``, ``weights.npz``, ``muscles.json`` (the
geometric muscles' grids on ``skin_low.ply``), and for a personal hand ``presets.json`` (its presets fitted to
its skin, :func:`read_presets`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import io, naming, schema
from .anatomy.reference import Reference
from .anatomy.skeleton import BASE_NAMES
from .anatomy.tables import FEATURE_POINTS, LANDMARKS
from .errors import AnatomicHandError
from .skeleton import Skeleton

REQUIRED = ("skin.ply", "skin_low.ply", "embedding.npz", "skeleton.json", "landmarks.json", "feature_points.json",
            "weights.npz")


_READ: dict = {}       # resolved folder -> (its files' sizes and mtimes, (reference, grids)), the newest last
_READ_MOST = 4         # folders kept read (a reference holds tens of MB)


def resolve_reference(folder=None, side=None) -> tuple[Reference, tuple | None]:
    """The one way every command and the add-on name a hand's reference: ``(reference, muscle grids or
    None)``. Without ``folder``, the built-in reference of ``side`` (right when ``None``); with it, the
    reference layout there (``reference --out``, ``warp --out``), read again only when its files change. A
    ``side`` that contradicts the folder's hand is refused."""
    from .anatomy.reference import reference

    if folder is None:
        return reference(side or "right"), None
    path = Path(folder).resolve()
    stamp = tuple((str(f.relative_to(path)), f.stat().st_size, f.stat().st_mtime_ns)
                  for f in sorted(path.rglob("*")) if f.is_file()) if path.is_dir() else ()
    known = _READ.pop(path, None)
    if known is None or known[0] != stamp:
        ref, grids = read_reference(folder)
        known = (stamp, (ref, grids or None))
    _READ[path] = known
    while len(_READ) > _READ_MOST:
        _READ.pop(next(iter(_READ)))
    ref, grids = known[1]
    if side is not None and side != ref.side:
        raise AnatomicHandError(f"{folder} holds a {ref.side} hand, not a {side} one: ask for {ref.side} or leave "
                                f"the side out")
    return ref, grids


PRESETS_FILE = "presets.json"      # a personal hand's presets fitted to its skin (optional: else as designed)
MUSCLES_FILE = "muscles.json"
# the files :func:`write_reference` writes by name (and the bone meshes under bones/), which a command that
# writes the layout names to ``outputs.check_folder`` so that it refuses its own input there before any work
WRITTEN = REQUIRED + (MUSCLES_FILE, PRESETS_FILE)


def read_presets(folder):
    """The presets' :class:`~.control_drivers.Tuning` of a reference folder: fitted to a personal hand's skin
    (:data:`PRESETS_FILE`), or as designed when the folder has none (the reference, a folder written before)."""
    from .control_drivers import Tuning

    path = Path(folder) / PRESETS_FILE
    if not path.is_file():
        return Tuning()
    doc = io.read_json(path, "presets file")
    try:
        return Tuning.from_record(doc["tuning"])
    except (KeyError, TypeError, ValueError):
        raise AnatomicHandError(f"{path} is damaged (its 'tuning' is not the presets' tuning); delete it to use the "
                                f"presets as designed, or build the hand again") from None


def write_reference(ref: Reference, out, grids=None, presets=None):
    """Write the layout (atomically per file); ``grids`` default to the reference's geometric muscles;
    ``presets``: ``(Tuning, report)`` of :func:`.preset_fit.fit_tuning` for a personal hand, written as
    :data:`PRESETS_FILE` (:func:`read_presets`)."""
    from .muscles.geometric import reference_grids

    out = Path(out)
    skel = ref.skeleton
    out.mkdir(parents=True, exist_ok=True)
    io.write_ply(out / "skin.ply", ref.skin_vertices, ref.skin_faces)
    io.write_ply(out / "skin_low.ply", ref.low_vertices, ref.low_faces)
    for base, (v, f) in ref.bones.items():
        io.write_ply(out / "bones" / f"{naming.full_name(base, ref.side)}.ply", v, f)
    data = skel.to_dict()
    for b, name in enumerate(skel.names):
        data["bones"][name]["mass_kg"] = round(float(ref.masses_kg[b]), 6)
    io.write_json(out / "skeleton.json", data)
    io.write_json(out / "landmarks.json", io.landmark_file(ref.landmarks))
    io.write_json(out / "feature_points.json", io.landmark_file(ref.feature_points))
    io.write_weights(out / "weights.npz", ref.weights, skel.names)
    io.write_npz(out / "embedding.npz", faces=ref.embedding_faces, coords=ref.embedding_coords)
    if grids is None:
        grids = reference_grids(skel, ref.low_vertices, ref.low_faces)
    io.write_json(out / MUSCLES_FILE, {"mesh": "skin_low.ply", "muscles": {g.id: g.to_dict() for g in grids}})
    if presets is not None:
        tuning, report = presets
        io.write_json(out / PRESETS_FILE, {"written_by": io.written_by("preset fit"), "tuning": tuning.record(),
                                           "presets": report["presets"]})


def read_reference(folder) -> tuple[Reference, tuple]:
    """``(Reference, muscle grids)`` of a reference folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise AnatomicHandError(f"reference folder {folder} " + ("is a file, not a folder: give the folder that "
                                                                 "`reference --out` or `warp --out` wrote"
                                                                 if folder.exists() else "does not exist"))
    missing = [f for f in REQUIRED if not (folder / f).is_file()]
    if missing:
        raise AnatomicHandError(f"{folder} is not a reference folder (missing {', '.join(missing)}); make one with "
                                f"anatomic-hand reference --out or anatomic-hand warp --out")
    sk = io.read_json(folder / "skeleton.json", "skeleton file")
    where = schema.Where(folder / "skeleton.json")
    bones = schema.mapping(schema.mapping(sk, where, ["bones"])["bones"], where["bones"])
    missing = sorted(set(BASE_NAMES) - {naming.split_name(n)[0] for n in bones})
    if missing or len(bones) != len(BASE_NAMES):
        where["bones"].fail("expected the reference's bones (" + (f"missing {', '.join(missing[:4])}" if missing
                                                                  else "extra names") + ")")
    skel = Skeleton.from_dict(sk, where)
    sv, sf = io.read_mesh(folder / "skin.ply")
    lv, lf = io.read_mesh(folder / "skin_low.ply")
    emb = io.read_npz(folder / "embedding.npz", "skin embedding", ("faces", "coords"))
    W, names = io.read_weights(folder / "weights.npz")
    if tuple(names) != skel.names or W.shape[0] != len(sv):
        raise AnatomicHandError(f"{folder}: weights.npz does not match skin.ply and skeleton.json")
    ef, ec = emb["faces"], emb["coords"]
    if not (ef.shape == (len(sv),) and ec.shape == (len(sv), 3) and np.issubdtype(ef.dtype, np.integer)
            and np.isfinite(ec).all() and (len(ef) == 0 or (ef.min() >= 0 and ef.max() < len(lf)))):
        raise AnatomicHandError(f"{folder}: embedding.npz does not match skin.ply and skin_low.ply")
    bones = {}
    for name in skel.names:
        p = folder / "bones" / f"{name}.ply"
        if p.is_file():
            bones[naming.split_name(name)[0]] = io.read_mesh(p, check_size=False)
    lms = io.read_landmarks(folder / "landmarks.json")
    fps = io.read_landmarks(folder / "feature_points.json")
    for file, have, need in (("landmarks.json", lms, LANDMARKS), ("feature_points.json", fps, FEATURE_POINTS)):
        lacking = [n for n in need if n not in have]
        if lacking:
            raise AnatomicHandError(f"{folder}/{file} lacks {', '.join(lacking[:4])}")
    from scipy.spatial import cKDTree

    _, lm_vid = cKDTree(sv).query(np.array(list(lms.values())))
    masses = np.array([schema.number(sk["bones"][n].get("mass_kg", 0.0), where["bones"][n]["mass_kg"], 0.0, 100.0)
                       for n in skel.names])
    ref = Reference(side=skel.side, skeleton=skel, skin_vertices=sv, skin_faces=sf, low_vertices=lv, low_faces=lf,
                    embedding_faces=ef, embedding_coords=ec, bones=bones, weights=W.tocsr(),
                    landmarks=lms, landmark_vertices={k: int(i) for k, i in zip(lms, lm_vid)}, feature_points=fps,
                    masses_kg=masses)
    grids = ()
    if (folder / MUSCLES_FILE).is_file():
        grids = io.read_muscle_grids(folder / MUSCLES_FILE, len(lv), skel.base_names + skel.names)
    return ref, grids
