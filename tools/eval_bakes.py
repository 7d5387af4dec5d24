"""Muscle bakes measured on three hands: the built-in right hand, a photo-warped hand of our own family
(synth subject 10, its clicks from ``warp.synthetic_photo``) and the shared MakeHuman hand photographed
(``photo.makehuman_laid_flat``, another family; skipped when ``../shared`` is absent).

Per hand, the Fist, Point and Pinch (their solved contractions keyed from rest, as the bake test keys them;
the presets as a hand built in Blender poses them: as designed on the built-in hand, fitted to its skin,
``preset_fit.for_reference``, on a personal hand, as ``warp`` writes them to presets.json) and a grip (the
full deep flexor of the index and adductor pollicis, keyed from rest over 7 frames, 24 frames): the deepest
any digit's skin lies inside another digit or the palm over every frame, the most mechanical-skin triangles
turned over in one frame, the largest spring strain against linear blend skinning's alone, and at the last
frame the Fist's worst fingertip and the Pinch's pads.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_bakes.py [--compression 0.5]
       (--compression: the skin's edge springs' share of their stiffness in compression, skin.COMPRESSION)
"""
import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman_hand"
GRIP = {"flexor_digitorum_profundus_index": 1.0, "adductor_pollicis": 1.0}


def hands():
    """``(label, Reference, personal)`` of the three hands."""
    from anatomic_hand.backend import photo, warp
    from anatomic_hand.backend.anatomy.reference import reference
    from anatomic_hand.backend.cli import demo_photo_points

    ref = reference("right")
    yield "built-in", ref, False
    yield "own photo", warp.from_photo(warp.parse_points(demo_photo_points(ref, seed=10))).reference, True
    if MAKEHUMAN.exists():
        v, f, joints, _ = photo.makehuman_laid_flat(MAKEHUMAN)
        doc, _ = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=7)
        yield "MakeHuman photo", warp.from_photo(warp.parse_points(doc)).reference, True
    else:
        print(f"(the MakeHuman hand is not at {MAKEHUMAN}: skipped)")


def bakes(ref, system, tuning):
    """``(name, keys, frames)``: the three presets' solved contractions (the presets posed with ``tuning``)
    and the grip."""
    from anatomic_hand.backend.control_drivers import PRESET_CONTROLS, control_angles
    from anatomic_hand.backend.muscles import keys, solve

    for name, last in (("fist", 52), ("point", 52), ("pinch", 100)):
        sol = solve.solve(system, control_angles(ref.skeleton, PRESET_CONTROLS[name], tuning))
        yield name, keys.parse_keys(keys.held_from_rest(system.ids, sol.contraction, 13, last), system.ids), None
    pairs = {m: [(1, 0.0), (8, c)] for m, c in GRIP.items()}
    yield "grip", keys.parse_keys(keys.keys_document(24, pairs), system.ids), 24


def main(argv=None):
    from anatomic_hand.backend import contact, preset_fit
    from anatomic_hand.backend.control_drivers import Tuning
    from anatomic_hand.backend.muscles import animate, pseudo, skin

    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--compression", type=float, default=skin.COMPRESSION)
    a = args.parse_args(argv)
    print(f"skin compression {a.compression}")
    for label, ref, personal in hands():
        system = pseudo.build_system(ref.skeleton, ref.masses_kg)
        parts = contact.parts(ref.skeleton, ref.skin_vertices, ref.skin_faces, ref.weights)
        tuning = preset_fit.for_reference(ref)[0] if personal else Tuning()
        for name, k, frames in bakes(ref, system, tuning):
            sim = animate.Simulator(ref, k, frames=frames, compression=a.compression)
            skins = np.array([fr.high for fr in sim])
            deep = animate.interpenetration(ref, sim.frame_numbers, skins, most=len(skins))["deepest_mm"]
            end = contact.measure(parts, skins[-1])
            extra = {"fist": f"  worst fingertip to palm {max(end.tip_palm.values()):5.2f} mm",
                     "pinch": f"  pads {end.pad_gap:5.2f} mm"}.get(name, "")
            print(f"{label:16s} {name:6s} deepest {deep:5.2f} mm  inverted {sim.max_inverted}  strain "
                  f"{sim.max_strain:.3f} (skinning {sim.max_anchor_strain:.3f}){extra}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
