"""A Workbench sheet of survey people solved onto the reference without the palm's thickness (top row, the
solve before session 23) and with it (bottom row): of 40 people drawn from the survey's distribution (seed 5),
the three whose fingers came out thinnest and the three widest without it. Prints each person's factors.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/thickness_sheet.py OUT.png
"""
import sys

import bpy
import numpy as np

from anatomic_hand.backend import population as P
from anatomic_hand.backend import rig, synth
from anatomic_hand.backend.anatomy.reference import reference

WIDTH, HEIGHT = 1200, 740
GAP_M = (0.13, 0.25)        # the hands' spacing across (columns) and down (rows), metres


def solve(ref, person, with_thickness):
    """``(rest vertices, SubjectScales)`` of ``person``, with or without ``palm:thick`` among the solved
    factors (the same surface variation and drawn groups either way)."""
    saved = dict(P.SOLVED)
    if not with_thickness:
        P.SOLVED.pop("palm:thick")
    try:
        solver = P.ScaleSolver(ref)          # its Jacobian is taken over the factors solved
        rng = np.random.default_rng(1)
        rest = ref.skin_vertices + synth.surface_variation(ref, rng)
        scales = P.subject_scales(ref, person, rng, rest=rest, solver=solver)
        return solver.rest_shape(rest, scales.groups, scales.global_scale).vertices, scales
    finally:
        P.SOLVED.clear()
        P.SOLVED.update(saved)


def main(argv):
    if len(argv) != 1:
        print(__doc__)
        return 2
    from bake_sheet import add_hand, hand_only, render_from_palm     # this folder's sheet of bakes

    ref = reference("right")
    used, faces = hand_only(ref)
    before = [(person, *solve(ref, person, False)) for person in P.draw_survey(40, np.random.default_rng(5))]
    before.sort(key=lambda r: r[2].factors["digits:perp"])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    points = []
    for col, (person, v0, s0) in enumerate(before[:3] + before[-3:]):
        v1, s1 = solve(ref, person, True)
        f0, f1 = s0.factors, s1.factors
        print(f"{col}: {person.sex}, breadth {person.values['handbreadth']:.0f} mm, circumference "
              f"{person.values['handcircumference']:.0f} mm; without the thickness digits:perp "
              f"{f0['digits:perp']:.2f}, palm:perp {f0['palm:perp']:.2f}; with it digits:perp {f1['digits:perp']:.2f}, "
              f"palm:perp {f1['palm:perp']:.2f}, palm:thick {f1['palm:thick']:.2f}")
        for row, v in enumerate((v0, v1)):
            at = rig.to_blender(v[used]) + np.array([col * GAP_M[0], 0.0, -row * GAP_M[1]])
            add_hand(scene, f"person{col}_{row}", at, faces)
            points.append(at)
    render_from_palm(scene, np.concatenate(points), argv[0], WIDTH, HEIGHT)
    print(f"wrote {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
