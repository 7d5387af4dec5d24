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
