"""Rig a family of hands without landmarks (issue 20): the reference family (a synthetic person, whose joints
are known) and the shared MakeHuman hand (posed by its own weights and skeleton; its joints are the artist's),
each as it is, as a fist, spread and clawed, cut at the wrist (capped and open), turned and mirrored, wearing
loose shells, dense (220k vertices) and coarse; and shapes that are no hand, which must be refused.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_rigging.py [--only TEXT ...] [--out FILE.json]

Prints one line per member: vertices; whether the hand was found (else the refusal); the side found (and the
true one); the share of the fitted hand within 3 mm of the mesh; joint centres outside the (closed) skin;
fingertip bones in their own digit (the distal bone's tail nearest that digit's skin); the mean and largest
joint-centre error against the truth (mm); the seconds (rigging.fit_skeleton, one core). The family is built
by tests/shapes.py, which the rigging tests share.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman_hand"


def family(ref):
    """``(name, builder)`` of every member, cheapest first within each group (builders run lazily)."""
    import shapes as s

    mh = lambda pose: s.makehuman_hand(MAKEHUMAN, pose)  # noqa: E731
    rf = lambda pose: s.reference_hand(ref, pose)        # noqa: E731
    out = []
    for pose in s.FAMILY_POSES:
        out.append(lambda pose=pose: rf(pose))
        out.append(lambda pose=pose: mh(pose))
    out += [
        lambda: s.cut_at_wrist(rf("fist"), capped=True),
        lambda: s.cut_at_wrist(rf("claw"), capped=False),
        lambda: s.cut_at_wrist(rf("spread"), capped=True),
        lambda: s.cut_at_wrist(mh("fist"), capped=True),
        lambda: s.cut_at_wrist(mh("claw"), capped=True),
        lambda: s.cut_at_wrist(mh("spread"), capped=False),
        lambda: s.cut_at_wrist(mh("rest"), capped=False),
        lambda: s.turned(s.mirrored(rf("rest")), seed=3),
        lambda: s.turned(s.mirrored(s.cut_at_wrist(rf("fist"), capped=False)), seed=4),
        lambda: s.turned(s.mirrored(mh("claw")), seed=5),
        lambda: s.turned(s.mirrored(s.cut_at_wrist(mh("spread"), capped=True)), seed=6),
        lambda: s.with_loose_shells(rf("fist")),
        lambda: s.with_loose_shells(s.mirrored(mh("rest"))),
        lambda: s.coarse(s.cut_at_wrist(mh("spread"), capped=True)),
        lambda: s.cut_at_wrist(mh("spread"), capped=True, proximal_mm=-25.0),
        lambda: s.cut_at_wrist(rf("fist"), capped=False, proximal_mm=-25.0),
        lambda: s.subdivided(rf("claw"), 2),
    ]
    return out


def non_hands():
    """Shapes that are no hand: ``(name, vertices, faces)``."""
    import shapes
    import trimesh

    out = [("cube", trimesh.creation.box((200.0, 150.0, 60.0))), ("sphere", trimesh.creation.icosphere(4, 90.0)),
           ("capsule (two ends)", trimesh.creation.capsule(250.0, 30.0)),
           ("torus", trimesh.creation.torus(80.0, 25.0))]
    star = trimesh.util.concatenate([trimesh.creation.capsule(120.0, 9.0).apply_transform(
        trimesh.transformations.rotation_matrix(a, [0, 0, 1]) @ trimesh.transformations.rotation_matrix(
            np.pi / 2, [0, 1, 0])) for a in np.linspace(0, np.pi, 3, endpoint=False)])
    out.append(("three crossed rods (six ends, loose)", star))
    rod = [("rod, 200 x 16 mm (two thin ends)", *shapes.rod(200.0, 8.0))]
    return [(name, np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)) for name, m in out] + rod


def evaluate(hand, log=None) -> dict:
    """Rig one member and measure it against its truth."""
    from scipy.spatial import cKDTree

    from anatomic_hand.backend import geometry, naming, rigging

    t0 = time.process_time()
    try:
        r = rigging.fit_skeleton(hand.vertices, hand.faces, log=log)
    except ValueError as e:
        return {"name": hand.name, "vertices": len(hand.vertices), "found": False, "reason": str(e),
                "seconds": round(time.process_time() - t0, 1)}
    seconds = time.process_time() - t0
    skel = r.skeleton
    joints = [b for b, base in enumerate(skel.base_names)
              if skel.deform[b] and naming.collection_of(base) != "Arm" and base != naming.WRIST]
    inside = geometry.points_inside(skel.heads[joints], *hand.closed)
    on = np.flatnonzero(hand.digit > 0)
    tree = cKDTree(hand.vertices[on])
    tips = [d for d in naming.DIGITS if hand.digit[on[tree.query(skel.tails[skel.bone(naming.distal(d))])[1]]] == d]
    err = [float(np.linalg.norm(skel.heads[skel.bone(k)] - p)) for k, p in hand.joints.items() if not k.startswith("_")]
    return {"name": hand.name, "vertices": len(hand.vertices), "found": True, "side": r.side, "true_side": hand.side,
            "side_from_shape": r.report.get("side_from_shape"), "side_sureness": r.report.get("side_sureness"),
            "wrist_end": r.report.get("wrist_end"), "hand_match_fraction": round(r.report["hand_match_fraction"], 3),
            "wrist_levels_fitted": r.report.get("wrist_levels_fitted"),
            "joints_outside_skin": [skel.names[b] for b, ok in zip(joints, inside) if not ok],
            "fingertip_bones_in_their_digit": len(tips), "joint_error_mm": round(float(np.mean(err)), 2),
            "joint_error_max_mm": round(float(np.max(err)), 2), "fit_warnings": r.report["fit_warnings"],
            "seconds": round(seconds, 1)}


def line(row) -> str:
    if not row["found"]:
        return f"{row['name']:58s} {row['vertices']:7d}  refused: {row['reason']}"
    side = row["side"] + ("" if row["side"] == row["true_side"] else f" (WRONG, {row['true_side']})")
    return (f"{row['name']:58s} {row['vertices']:7d}  {side:6s} {row['wrist_end']:10s} "
            f"{100 * row['hand_match_fraction']:4.0f}%  {len(row['joints_outside_skin']):2d}  "
            f"{row['fingertip_bones_in_their_digit']}/5  {row['joint_error_mm']:5.1f} {row['joint_error_max_mm']:5.1f}"
            f"  {row['seconds']:5.1f}")


def main(argv=None):
    from anatomic_hand.backend import rigging
    from anatomic_hand.backend.anatomy.reference import reference

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="*", default=None, help="members whose name holds one of these texts")
    p.add_argument("--out", default=None, help="write the rows as JSON here too")
    args = p.parse_args(argv)
    ref = reference("right")
    reference("left")
    rigging.reference_proportions("right")
    rigging.reference_proportions("left")
    print(f"{'member':58s} {'verts':>7s}  side   wrist end  match out tips  err   max  cpu s")
    rows = []
    for build in family(ref):
        hand = build()
        if args.only and not any(t in hand.name for t in args.only):
            continue
        rows.append(evaluate(hand))
        print(line(rows[-1]), flush=True)
    for name, v, f in non_hands():
        if args.only and not any(t in name for t in args.only):
            continue
        from anatomic_hand.backend.errors import MeshError

        t0 = time.process_time()
        try:
            rigging.fit_skeleton(v, f)
            verdict = "NOT REFUSED"
        except MeshError as e:
            verdict = f"refused: {e}"
        rows.append({"name": name, "vertices": len(v), "found": verdict == "NOT REFUSED", "reason": verdict,
                     "seconds": round(time.process_time() - t0, 1)})
        print(f"{name:58s} {len(v):7d}  {verdict}", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
