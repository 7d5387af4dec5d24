"""`make eval-model`: the shape model's figures - the built-in model's quality, pose leakage through real fits,
and (when `make eval` has run) a model of fitted scans against the model of their true shapes.

usage: python tools/eval_model.py [--poses 5] [--workers 2] [--out eval_model] [--fits eval/articulated_elastic]

Pose leakage: one synthetic person scanned in several random poses (central 60% of every range, as `make
eval`) with the same coverage (the arm cut past the elbow), each scan fitted and pose-normalised; the
variance of those normalised shapes as a fraction of the population's (the built-in model's total
variance), and the same over the hand alone where every scan saw it. Writes OUT/summary.json.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from commands import run


ARM_CUT_MM = 320.0


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--poses", type=int, default=5)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="eval_model")
    ap.add_argument("--seed", type=int, default=77)
    ap.add_argument("--fits", default="eval/articulated_elastic", help="fit folders of `make eval`, if there")
    args = ap.parse_args(argv)
    from anatomic_hand.backend import builtin, io, shape_model, synth
    from anatomic_hand.backend.anatomy.reference import reference

    out = Path(args.out)
    ref = reference("right")
    population = builtin.model("right")
    q = population.quality
    summary = {"builtin": {"n_training": len(population.scores),
                           "compactness_1_4": population.compactness()[:4].tolist(),
                           "generalisation_mm_1_5_10": [q["generalisation_mm"][m] for m in (1, 5, 10)],
                           "specificity_surface_mm": dict(zip(q["specificity_mm"]["modes"],
                                                              q["specificity_mm"]["surface_mm"]))}}
    # one person, several poses
    rng = np.random.default_rng(args.seed)
    person = synth.make_subject(ref, rng, pose="rest")
    scans = out / "poses"
    if not scans.is_dir():
        for k in range(args.poses):
            subject = synth.repose(ref, person, synth.sample_hand_pose(ref, rng, scales=person.pose.scales,
                                                                       global_scale=person.pose.global_scale))
            # the same scanner set-up for every pose (the arm scanned past the elbow), so that only the
            # pose changes between the scans; noise and holes are drawn anew
            scan = synth.simulate_scan(ref, subject, rng, noise_mm=0.2, holes=True, cut_mm=ARM_CUT_MM)
            io.write_synthetic_scan(scans / f"pose_{k:02d}", scan, synth.truth_dict(ref, subject, scan), subject)
    run("fit-batch", scans, "--out", out / "fits", "--workers", args.workers)
    fitted_dirs = sorted(d for d in (out / "fits").iterdir() if (d / "normalised.ply").is_file())
    shapes = [io.read_fit_shape(d)[0].vertices for d in fitted_dirs]
    truth = synth.population(ref, 1, 0)[0]        # any exact normalisation has zero leakage by construction
    leak = shape_model.pose_leakage(population, shapes)
    # the hand alone, where every scan saw it (the forearm beyond a scan's cut is extrapolated)
    from anatomic_hand.backend.registration.articulated import hand_vertices

    seen = np.stack([np.load(d / "observed.npz")["observed"] for d in fitted_dirs]).all(axis=0)
    hand_leak = shape_model.pose_leakage(population, shapes, hand_vertices(ref) & seen)
    summary["pose_leakage"] = {"poses": len(shapes), "fraction_of_population_variance": leak,
                               "hand_seen_in_every_scan": hand_leak,
                               "exact_normalisation": shape_model.pose_leakage(population, [truth.vertices] * 2)}
    fits = Path(args.fits)
    if fits.is_dir() and any((d / "normalised_skeleton.npz").is_file() for d in fits.iterdir()):
        run("model", fits, "--out", out / "fitted_model.npz")
        fitted = io.read_model(out / "fitted_model.npz")
        summary["fitted_model"] = {"n_training": len(fitted.scores),
                                   "compactness_1_4": fitted.compactness()[:4].tolist(),
                                   "generalisation_mm_1_5": [fitted.quality["generalisation_mm"][m] for m in (1, 5)]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    b = summary["builtin"]
    print(f"built-in model ({b['n_training']} synthetic hands): first mode {100 * b['compactness_1_4'][0]:.1f}%, "
          f"first four {100 * b['compactness_1_4'][3]:.1f}% (paper 1: >90%, >97%); generalisation with 1/5/10 modes "
          + "/".join(f"{x:.2f}" for x in b["generalisation_mm_1_5_10"]) + " mm")
    print(f"pose leakage: {len(shapes)} poses of one person vary by {100 * leak:.2f}% of the population's variance "
          f"(target < 1%); the hand alone, where every scan saw it: {100 * hand_leak:.2f}% of the population's")
    if "fitted_model" in summary:
        f = summary["fitted_model"]
        print(f"model of {f['n_training']} fitted scans: first mode {100 * f['compactness_1_4'][0]:.1f}%, first four "
              f"{100 * f['compactness_1_4'][3]:.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
