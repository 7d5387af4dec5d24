"""The presets on personal hands, as designed for the built-in hand and fitted to each hand's skin
(``preset_fit.for_reference``, what ``warp`` and ``from-measurements`` write as presets.json): hands from
survey people's measurements (hand length and breadth, and all six columns where the built-in model has such
a hand) and the shared MakeHuman hand photographed (when ``../shared`` is there). Prints one line a hand and
the counts.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_presets.py [--people 12] [--seed 4]
"""
import argparse
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def hands(count, seed):
    """``(label, personal Reference)``: survey people's hands, then the photographed MakeHuman hand."""
    from anatomic_hand.backend import from_measurements as fm
    from anatomic_hand.backend import photo, population, warp
    from anatomic_hand.backend.errors import AnatomicHandError

    people = population.draw_people(count, np.random.default_rng(seed))
    for k, person in enumerate(people):
        for given in (("handlength", "handbreadth"), population.FITTED_COLUMNS):
            try:
                _, ref = fm.measured_hand({c: person.values[c] for c in given}, "right")
            except AnatomicHandError:          # beyond the built-in model together (a refusal, not a hand)
                continue
            yield f"survey person {k} ({person.sex}) from {len(given)} columns", ref
    makehuman = ROOT.parent / "shared" / "data" / "makehuman_hand"
    if (makehuman / "right_hand_mm.ply").is_file():
        v, f, joints, _ = photo.makehuman_laid_flat(makehuman)
        doc, truth = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=7)
        outline = photo.outline_from_image(photo.photo_image(doc, truth, rng=7))
        clicked = warp.parse_points({**doc, "outline": outline[::4].tolist()})
        yield "MakeHuman hand from a photo", warp.from_photo(clicked).reference


def main(argv=None):
    from anatomic_hand.backend import preset_fit
    from anatomic_hand.backend.control_drivers import Tuning

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--people", type=int, default=12)
    ap.add_argument("--seed", type=int, default=4)
    args = ap.parse_args(argv)
    designed = fitted = n = 0
    for label, ref in hands(args.people, args.seed):
        hand = preset_fit.Hand(ref.skeleton, ref.skin_vertices, ref.skin_faces, ref.weights)
        ok = all(preset_fit.meets(name, hand.measure(values, Tuning())) for name, values in preset_fit.MEASURED.items())
        t0 = time.perf_counter()
        _, report = preset_fit.for_reference(ref)
        short = preset_fit.short_of_limits(report)
        n, designed, fitted = n + 1, designed + ok, fitted + (not short)
        said = "; ".join(f"{name}: {preset_fit.misses(name, report['presets'][name])}" for name in short)
        print(f"{label}: as designed {'meets' if ok else 'misses'}, fitted "
              f"{'meets' if not short else 'misses: ' + said} ({time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"every preset within its limits: as designed {designed} of {n} hands, fitted {fitted} of {n}")


if __name__ == "__main__":
    main()
