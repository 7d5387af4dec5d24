"""Errors of a fit against a synthetic truth (``anatomic-hand evaluate``, ``make eval``, the demo)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import geometry, io, schema
from .errors import AnatomicHandError


def evaluate(fit_dir, truth_path):
    """Landmark, joint-centre and surface errors of a fit against a synthetic truth.

    Landmarks and joints the scan cannot show (the elbow pit and elbow when the elbow was cut off) are
    reported apart; the surface error is the distance of the registered vertices the scan saw to the
    noise-free true surface (``*.truth.ply`` beside the truth file), when that file is there.
    """
    fit_dir = Path(fit_dir)
    if not (fit_dir / "landmarks.json").is_file() or not (fit_dir / "joints.json").is_file():
        raise AnatomicHandError(f"{fit_dir} is not a fit folder (anatomic-hand fit --out); it lacks landmarks.json "
                                f"or joints.json")
    truth = io.read_json(truth_path, "truth file")
    tw = schema.Where(Path(truth_path).name)
    schema.mapping(truth, tw, ["landmarks", "joints"])
    lms = _points_of(io.read_json(fit_dir / "landmarks.json", "fit landmarks"), "landmarks",
                     schema.Where(fit_dir / "landmarks.json"))
    joints = _points_of(io.read_json(fit_dir / "joints.json", "fit joints"), "joints",
                        schema.Where(fit_dir / "joints.json"))
    t_lms, t_joints = _points_of(truth, "landmarks", tw), _points_of(truth, "joints", tw)
    scan_info = truth.get("scan", {})
    seen_elbow = scan_info.get("has_elbow", True) if isinstance(scan_info, dict) else True
    lm_err = {k: float(np.linalg.norm(lms[k] - v)) for k, v in t_lms.items() if k in lms}
    jt_err = {k: float(np.linalg.norm(joints[k] - v)) for k, v in t_joints.items() if k in joints}
    if not lm_err or not jt_err:
        raise AnatomicHandError(f"{truth_path} shares no landmark or no joint with the fit in {fit_dir}: is it the "
                                f"truth of this scan?")
    hidden = set() if seen_elbow else {"elbow_pit", "elbow"}

    def summary(err):
        seen = [v for k, v in err.items() if k not in hidden] or list(err.values())
        return {"mean": float(np.mean(seen)), "mean_all": float(np.mean(list(err.values()))), "per_item": err,
                "not_in_scan": sorted(hidden & set(err))}

    out = {"landmark_error_mm": summary(lm_err), "joint_error_mm": summary(jt_err)}
    name = Path(truth_path).name
    truth_mesh = Path(truth_path).with_name(name[:-len(".truth.json")] + ".truth.ply") \
        if name.endswith(".truth.json") else None
    if truth_mesh is not None and truth_mesh.is_file() and (fit_dir / "observed.npz").is_file():
        tv, tf = io.read_mesh(truth_mesh)
        rv, _ = io.read_mesh(fit_dir / "registered.ply")
        observed = io.read_npz(fit_dir / "observed.npz", "fit's observed vertices", ("observed",))["observed"]
        if observed.shape != (len(rv),) or observed.dtype != bool or not observed.any():
            raise AnatomicHandError(f"{fit_dir}/observed.npz does not match registered.ply")
        _, d, _, _ = geometry.MeshQuery(tv, tf).closest(rv[observed])
        out["surface_error_mm"] = {"mean": float(d.mean()), "median": float(np.median(d)),
                                   "p95": float(np.percentile(d, 95)), "observed_vertices": int(observed.sum())}
    return out


def _points_of(doc, key, where) -> dict:
    """The ``{name: [x, y, z]}`` mapping under ``key`` of a landmark, joint or truth document, checked."""
    schema.mapping(doc, where, [key])
    return {k: schema.vector(v, where[key][k]) for k, v in schema.mapping(doc[key], where[key]).items()}
