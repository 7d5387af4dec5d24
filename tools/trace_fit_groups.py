"""Trace a rig's fit group by group: where each joint is after each group of the hierarchy, against the truth.

For finding which part of the articulated fit leads a hand astray (session 21: the MakeHuman hand spread, from
a start 0.3 palm lengths distal of the wrist estimate, lost its ring finger into the middle finger's skin in
the ring finger's own group, after the palm had drifted in the first groups). The hand is the MakeHuman hand
posed by its own weights (``tests/shapes.py``) or a synthetic person of our own family; the start is the one
``rigging.fit_skeleton`` picks, or its wrist level moved by ``--wrist-offset`` palm lengths (positive: distal).
Prints, after the start and after each group, the chosen joints' distances from the truth (mm) and the share of
the fitted hand within 3 mm of the mesh.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/trace_fit_groups.py [--hand makehuman] [--pose spread]
       [--wrist-offset 0.3] [--joints proximal3 proximal4 proximal5 middle4]
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman_hand"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hand", choices=("makehuman", "reference"), default="makehuman")
    ap.add_argument("--pose", choices=("rest", "fist", "spread", "claw"), default="spread")
    ap.add_argument("--wrist-offset", type=float, default=None, help="the start's wrist level moved by this many "
                    "palm lengths (positive: distal); default: the start fit_skeleton picks")
    ap.add_argument("--joints", nargs="+", default=["proximal3", "proximal4", "proximal5", "middle4"])
    args = ap.parse_args(argv)

    import shapes
    from anatomic_hand.backend import hand_features, kinematics, rigging, skinning
    from anatomic_hand.backend.anatomy.reference import reference
    from anatomic_hand.backend.registration import articulated
    from anatomic_hand.backend.registration.correspond import ScanIndex
    from anatomic_hand.backend.registration.fit import hand_match_fraction, initial_state

    ref = reference("right")
    skel = ref.skeleton
    hand = (shapes.makehuman_hand(MAKEHUMAN, args.pose) if args.hand == "makehuman"
            else shapes.reference_hand(ref, args.pose))
    keep, faces = rigging.largest_component(hand.vertices, hand.faces)
    index = ScanIndex.build(hand.vertices[keep], faces)
    found, starts, *_ = rigging._geometry_starts(index.vertices, faces, index, ("right",), None)
    start = starts[0]
    if args.wrist_offset is not None:
        props = rigging.reference_proportions("right")
        level = hand_features.wrist_level(found, props) + args.wrist_offset * hand_features.palm_length(found, props)
        start = replace(start, landmarks=rigging.start_landmarks(ref, found, props, level))
    state = initial_state(ref, index, start.landmarks, faces)

    def line(label, state):
        fk = kinematics.forward(skel, state.pose(skel))
        posed = skinning.pose_vertices(fk, ref.binding, ref.skin_vertices)
        errs = "  ".join(f"{j} {np.linalg.norm(fk.heads[skel.bone(j)] - hand.joints[j]):5.1f}" for j in args.joints)
        print(f"{label:10s} {errs}  on the mesh {100 * hand_match_fraction(ref, index, posed, to_surface=True):3.0f}%",
              flush=True)

    line("start", state)
    # the fit rigging.fit_skeleton runs from a start of the geometry, one group at a time
    groups = articulated.without_elbow(articulated.hierarchy(rigging.GEOMETRY_DIGIT_STARTS))
    for k, group in enumerate(groups):
        state, _ = articulated.fit_articulated(ref, index, state, outer_iterations=rigging.GEOMETRY_REFRESHES,
                                               has_elbow=False, landmarks=start.terms,
                                               digit_starts=rigging.GEOMETRY_DIGIT_STARTS, groups_from=k,
                                               groups_run=k + 1)
        line(group.name, state)

if __name__ == "__main__":
    main()
