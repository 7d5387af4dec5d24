"""Hands from measurements against the survey (docs/measure.md, issue 21): survey people left out of the
shape model, each predicted from a few of their columns (backend/from_measurements.py), the rest measured on
the predicted hand and compared with the person's own.

usage: OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_measurements.py [--people 200] [--seed 21]
       [--given handlength handbreadth] [--shape-model builtin|PATH] [--side right] [--out FILE.json]

The people are drawn at random from shared/data/ansur2_hand/ansur2_hand.csv (population.ansur_people). The
built-in model is trained on synth's synthetic hands (a model of people drawn from the survey's distribution,
population.draw_survey, would not be trained on the survey's own people either), so every one of them is left
out. The baseline predicts each column as the survey's
mean times the person's hand length over the survey's mean hand length. Prints one line per predicted column:
the model's RMS and mean error, the baseline's RMS (mm).
"""
from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def main(argv=None):
    from anatomic_hand.backend import from_measurements as fm
    from anatomic_hand.backend import population

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--people", type=int, default=200)
    p.add_argument("--seed", type=int, default=21)
    p.add_argument("--given", nargs="+", default=["handlength", "handbreadth"], choices=fm.COLUMNS)
    p.add_argument("--shape-model", dest="shape_model", default="builtin")
    p.add_argument("--side", default="right", choices=("right", "left"))
    p.add_argument("--out", default=None, help="write the figures as JSON here too")
    args = p.parse_args(argv)

    t0 = time.perf_counter()
    survey = population.ansur_people()
    rng = np.random.default_rng(args.seed)
    people = [survey[k] for k in rng.choice(len(survey), min(args.people, len(survey)), replace=False)]
    mm = fm.MeasuredModel(fm.load_model(args.shape_model, args.side))
    res = fm.leave_out(mm, people, given=args.given, survey=survey,
                       log=lambda text: print(text, file=sys.stderr, flush=True))
    command = "OPENBLAS_NUM_THREADS=1 .venv/bin/python tools/eval_measurements.py " + " ".join(
        sys.argv[1:] if argv is None else argv)
    print(f"{command}\n{res.people} survey people predicted from {', '.join(res.given)} "
          f"({res.refused} refused), {args.shape_model} model of {mm.model.n_modes} modes, "
          f"{time.perf_counter() - t0:.0f} s")
    print(f"{'column':28s} {'model RMS':>10s} {'model bias':>11s} {'baseline RMS':>13s}")
    for c in res.predicted:
        print(f"{c:28s} {res.rms_mm[c]:10.1f} {res.bias_mm[c]:+11.1f} {res.baseline_rms_mm[c]:13.1f}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"command": command, "people": res.people, "refused": res.refused, "given": list(res.given),
                       "n_modes": mm.model.n_modes, "rms_mm": res.rms_mm, "bias_mm": res.bias_mm,
                       "baseline_rms_mm": res.baseline_rms_mm}, fh, indent=1)


if __name__ == "__main__":
    main()
