"""`make eval`: paper 1's experiment on synthetic scans - articulated + elastic against elastic only.

usage: python tools/eval_registration.py [--count 20] [--workers 2] [--out eval]
Prints the mean landmark, joint-centre and surface errors of both methods and the improvement, and writes
eval/summary.json.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from commands import run


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="eval")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    out = Path(args.out)
    scans = out / "scans"
    if not scans.is_dir():
        run("synth", "--count", args.count, "--out", scans, "--seed", args.seed, "--noise-mm", 0.2, "--holes",
            "--pose", "random")
    from anatomic_hand.backend.evaluation import evaluate

    summary = {}
    for name, extra in (("articulated+elastic", []), ("elastic only", ["--elastic-only"])):
        fits = out / name.replace(" ", "_").replace("+", "_")
        run("fit-batch", scans, "--out", fits, "--workers", args.workers, *extra)
        rows = []
        for truth in sorted(scans.glob("*.truth.json")):
            fit_dir = fits / truth.name.replace(".truth.json", "")
            if (fit_dir / "report.json").is_file():
                rows.append(evaluate(fit_dir, truth))
        summary[name] = {
            "scans": len(rows),
            "landmark_mm": float(np.mean([r["landmark_error_mm"]["mean"] for r in rows])),
            "landmark_all_mm": float(np.mean([r["landmark_error_mm"]["mean_all"] for r in rows])),
            "joint_mm": float(np.mean([r["joint_error_mm"]["mean"] for r in rows])),
            "surface_mm": float(np.mean([r["surface_error_mm"]["mean"] for r in rows if "surface_error_mm" in r])),
            "landmark_per_scan_mm": [round(r["landmark_error_mm"]["mean"], 3) for r in rows],
        }
    a, e = summary["articulated+elastic"], summary["elastic only"]
    summary["landmark_improvement"] = 1.0 - a["landmark_mm"] / e["landmark_mm"]
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    for name in ("articulated+elastic", "elastic only"):
        s = summary[name]
        print(f"{name:20s} landmarks {s['landmark_mm']:.2f} mm (all, incl. unseen elbow: {s['landmark_all_mm']:.2f}), "
              f"joints {s['joint_mm']:.2f} mm, surface {s['surface_mm']:.3f} mm over {s['scans']} scans")
    print(f"articulated + elastic is {100 * summary['landmark_improvement']:.0f}% better in landmark error "
          f"(paper 1: 5.7 vs 6.8 mm, 17%)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
