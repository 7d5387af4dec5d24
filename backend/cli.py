"""The ``anatomic-hand`` command line. Errors print one line (no traceback) and exit with status 2."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from .errors import AnatomicHandError


def cmd_reference(args):
    from .anatomy.reference import reference

    t0 = time.perf_counter()
    ref = reference(args.side)
    out = Path(args.out)
    write_reference(ref, out)
    print(f"reference ({args.side}) written to {out} in {time.perf_counter() - t0:.1f} s: "
          f"{len(ref.skin_vertices)} skin vertices, {len(ref.low_faces)} mechanical triangles, "
          f"{len(ref.bones)} bone meshes")


def write_reference(ref, out: Path):
    """The reference folder layout that every other command and the add-on read."""
    from . import io, naming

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
    with io.atomic_path(out / "embedding.npz") as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, faces=ref.embedding_faces, coords=ref.embedding_coords)


def cmd_weights(args):
    from . import io
    from .weights import heat_weights

    t0 = time.perf_counter()
    v, f = io.read_mesh(args.mesh, args.units)
    names, _parents, heads, tails = io.read_skeleton_segments(args.skeleton, args.units)
    W = heat_weights(v, f, heads, tails)
    io.write_weights(args.out, W, names)
    print(f"weights for {len(v)} vertices x {len(names)} bones written to {args.out} "
          f"in {time.perf_counter() - t0:.2f} s")


def cmd_synth(args):
    from . import io, synth
    from .anatomy.reference import reference

    ref = reference(args.side)
    rng = np.random.default_rng(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for k in range(args.count):
        subject = synth.make_subject(ref, rng, pose=args.pose)
        scan = synth.simulate_scan(ref, subject, rng, noise_mm=args.noise_mm, holes=args.holes)
        stem = out / f"scan_{k:03d}"
        io.write_ply(stem.with_suffix(".ply"), scan.vertices, scan.faces)
        io.write_json(Path(f"{stem}.landmarks.json"), io.landmark_file(scan.landmarks))
        io.write_json(Path(f"{stem}.truth.json"), synth.truth_dict(ref, subject))
        print(f"{stem}.ply: {len(scan.vertices)} vertices, elbow {'in' if scan.has_elbow else 'not in'} the scan")


def read_landmarks(path, units="mm"):
    from . import io

    data = io.read_json(path, "landmark file")
    lms = data.get("landmarks") if isinstance(data, dict) else None
    if not isinstance(lms, dict):
        raise AnatomicHandError(f"{path}: expected {{'units': ..., 'landmarks': {{name: [x, y, z]}}}}")
    factor = io.unit_factor(data.get("units", units) if data.get("units") in io.UNIT_TO_MM else units)
    out = {}
    for k, v in lms.items():
        a = np.asarray(v, float)
        if a.shape != (3,) or not np.isfinite(a).all():
            raise AnatomicHandError(f"{path}: landmark {k!r} is not a finite [x, y, z]")
        out[k] = a * factor
    return out


def cmd_fit(args):
    import json
    import shutil
    import tempfile

    from . import io
    from .anatomy.reference import reference
    from .registration import fit

    v, f = io.read_mesh(args.scan, args.units)
    lms = read_landmarks(args.landmarks, args.units)
    ref = reference(args.side)
    res = fit(ref, v, f, lms, elastic_stage=not args.no_elastic, articulated_stage=not args.elastic_only)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        faces = ref.skin_faces
        io.write_ply(tmp / "articulated.ply", res.articulated, faces)
        io.write_ply(tmp / "registered.ply", res.registered, faces)
        io.write_ply(tmp / "normalised.ply", res.normalised, faces)
        skel = ref.skeleton
        io.write_json(tmp / "pose.json", {
            "units": "mm", "root_rotation_rotvec": res.pose.root_rotation.tolist(),
            "root_translation": res.pose.root_translation.tolist(), "global_scale": res.pose.global_scale,
            "angles_deg": {n: round(float(np.degrees(a)), 6) for n, a in zip(skel.dof_names, res.pose.angles)},
            "scales": {k: round(float(x), 6) for k, x in res.groups.items()}})
        io.write_json(tmp / "joints.json", {"units": "mm", "joints": {k: np.round(x, 6).tolist()
                                                                      for k, x in res.joints.items()}})
        io.write_json(tmp / "landmarks.json", io.landmark_file(res.landmarks))
        (tmp / "report.json").write_text(json.dumps(res.report, indent=1))
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    d = res.report["distances"]["model_to_scan"]
    print(f"fit written to {out} in {res.report['seconds']:.1f} s; model-to-scan distance mean {d['mean']:.3f} mm")


def evaluate(fit_dir, truth_path):
    from . import io

    truth = io.read_json(truth_path, "truth file")
    lms = io.read_json(Path(fit_dir) / "landmarks.json", "fit landmarks")["landmarks"]
    joints = io.read_json(Path(fit_dir) / "joints.json", "fit joints")["joints"]
    lm_err = {k: float(np.linalg.norm(np.subtract(lms[k], v))) for k, v in truth["landmarks"].items() if k in lms}
    jt_err = {k: float(np.linalg.norm(np.subtract(joints[k], v))) for k, v in truth["joints"].items() if k in joints}
    return {"landmark_error_mm": {"mean": float(np.mean(list(lm_err.values()))), "per_landmark": lm_err},
            "joint_error_mm": {"mean": float(np.mean(list(jt_err.values()))), "per_joint": jt_err}}


def cmd_evaluate(args):
    from . import io

    ev = evaluate(args.fit_dir, args.truth)
    io.write_json(Path(args.fit_dir) / "evaluation.json", ev)
    print(f"landmark error {ev['landmark_error_mm']['mean']:.2f} mm, joint-centre error "
          f"{ev['joint_error_mm']['mean']:.2f} mm (written to {args.fit_dir}/evaluation.json)")


def cmd_demo(args):
    from .anatomy.reference import reference

    out = Path(args.out)
    t0 = time.perf_counter()
    for side in ("right", "left"):
        write_reference(reference(side), out / f"reference_{side}")
    print(f"demo: reference hands (right and left) in {out}/reference_right and {out}/reference_left "
          f"({time.perf_counter() - t0:.1f} s)")
    shared = Path(__file__).resolve().parents[2] / "shared" / "data" / "makehuman_hand"
    if shared.is_dir():
        from . import io
        from .weights import heat_weights

        v, f = io.read_mesh(shared / "right_hand_mm.ply")
        names, _p, heads, tails = io.read_skeleton_segments(shared / "right_arm_skeleton.json")
        W = heat_weights(v, f, heads, tails)
        io.write_weights(out / "makehuman_weights.npz", W, names)
        print(f"demo: heat-diffusion weights of the MakeHuman hand in {out}/makehuman_weights.npz")


def build_parser():
    """The parser of the backend's commands; :mod:`anatomic_hand.cli` adds the Blender ones."""
    p = argparse.ArgumentParser(prog="anatomic-hand", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    p.subcommands = sub

    r = sub.add_parser("reference", help="write the procedural reference hand")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--side", choices=("right", "left"), default="right")
    r.set_defaults(func=cmd_reference)

    w = sub.add_parser("weights", help="heat-diffusion skin weights for a mesh and a skeleton")
    w.add_argument("mesh", help="mesh file (ply, obj, stl, off)")
    w.add_argument("skeleton", help="skeleton JSON: {units, bones: {name: {parent, head, tail}}}")
    w.add_argument("--out", required=True, help="weights.npz to write")
    w.add_argument("--units", choices=("mm", "cm", "m"), default="mm", help="units of mesh and skeleton")
    w.set_defaults(func=cmd_weights)

    s = sub.add_parser("synth", help="synthetic scans with ground truth")
    s.add_argument("--count", type=int, default=1)
    s.add_argument("--out", required=True)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--noise-mm", type=float, default=0.2)
    s.add_argument("--holes", action="store_true")
    s.add_argument("--pose", choices=("rest", "random"), default="rest")
    s.add_argument("--side", choices=("right", "left"), default="right")
    s.set_defaults(func=cmd_synth)

    f = sub.add_parser("fit", help="register the reference onto a scan")
    f.add_argument("scan")
    f.add_argument("--landmarks", required=True)
    f.add_argument("--out", required=True)
    f.add_argument("--units", choices=("mm", "cm", "m"), default="mm")
    f.add_argument("--side", choices=("right", "left"), default="right")
    stage = f.add_mutually_exclusive_group()
    stage.add_argument("--elastic-only", action="store_true", help="skip the articulated stage (the baseline)")
    stage.add_argument("--no-elastic", action="store_true", help="stop after the articulated stage")
    f.set_defaults(func=cmd_fit)

    e = sub.add_parser("evaluate", help="landmark and joint-centre errors of a fit against ground truth")
    e.add_argument("fit_dir")
    e.add_argument("truth")
    e.set_defaults(func=cmd_evaluate)

    d = sub.add_parser("demo", help="run the built-in demo")
    d.add_argument("--out", default="demo")
    d.set_defaults(func=cmd_demo)
    return p


def main(argv=None, parser=None):
    args = (parser or build_parser()).parse_args(argv)
    try:
        args.func(args)
    except AnatomicHandError as e:
        print(f"anatomic-hand {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
