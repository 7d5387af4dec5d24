"""A Workbench sheet of a shape model's presets as designed and as the model's presets fit them
(``preset_fit.for_model``): a model of survey people (``population.population``, 10 people of seed 11, the
family of tests/test_presets.py's survey model), its mean hand and its first mode at +-3 SD in columns; rows:
the Fist as designed and tuned, seen from the palm (OUT.png), and the Pinch as designed and tuned, seen from the
radial side (OUT_pinch.png). Prints each hand's tuning and contact figures.

usage: OPENBLAS_NUM_THREADS=1 PYTHONPATH=tools .venv/bin/python tools/model_presets_sheet.py OUT.png
"""
import sys
from dataclasses import replace

import bpy
import numpy as np

from anatomic_hand.backend import control_drivers as CD
from anatomic_hand.backend import population, preset_fit, rig, shape_model
from anatomic_hand.backend.anatomy.reference import reference

WIDTH, HEIGHT = 1200, 900
GAP_M = (0.15, 0.17)        # the hands' spacing across (columns) and down (rows), metres
SHAPES = (("mean", None), ("mode 1 +3 SD", [3.0]), ("mode 1 -3 SD", [-3.0]))


def main(argv):
    if len(argv) != 1:
        print(__doc__)
        return 2
    from bake_sheet import add_hand, hand_only, render_from_palm     # this folder's sheet of bakes

    ref = reference("right")
    model = shape_model.build(population.population(ref, 10, 11), ref.skin_faces, ref.skeleton.names, quality=False)
    presets, _ = preset_fit.for_model(model, ref, modes=1)
    used, faces = hand_only(ref)
    hands = []
    for label, z in SHAPES:
        heads, tails, _ = model.skeleton(z)
        hands.append((label, preset_fit.Hand(replace(ref.skeleton, heads=heads, tails=tails), model.instance(z),
                                             ref.skin_faces, ref.weights), presets.at(z)))
        print(f"{label}: tuning {hands[-1][2].record()}")
    out = str(argv[0])
    for name, path, along, across in (("fist", out, (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)),
                                      ("pinch", out.removesuffix(".png") + "_pinch.png", (-1.0, 0.0, 0.0),
                                       (0.0, -1.0, 0.0))):
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        points = []
        values = preset_fit.MEASURED[name]
        for col, (label, hand, tuning) in enumerate(hands):
            for row, t in enumerate((CD.Tuning(), tuning)):
                print(f"  {label}, {name} {('designed', 'tuned')[row]}: {preset_fit.figures(hand.measure(values, t))}")
                shift = col * GAP_M[0] * np.array(across) + np.array([0.0, 0.0, -row * GAP_M[1]])
                at = rig.to_blender(hand.posed(values, t)[used]) + shift
                add_hand(scene, f"{label}_{row}", at, faces)
                points.append(at)
        render_from_palm(scene, np.concatenate(points), path, WIDTH, HEIGHT, along=along)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
