"""`make eval`, issue 20's yardstick: registration on a hand of another family beside our own.

The shared MakeHuman hand (backend/foreign.py: posed by its own skeleton and skin weights in random ordinary
poses, scanned: re-meshed, 0.2 mm noise, holes, the forearm cut), truth its own 21 landmarks carried by its own
skinning; next to it, as many scans of our own family (``synth --pose random``). Both are fitted with the three
initialisation landmarks (``fit-batch``), and the rest pose of each family once more, so that what the pose adds
is visible. Prints, per family: fingertip error (mean and largest over the scans), the other landmarks' error,
the surface error of the registered skin against the noise-free true surface, the seconds per fit; writes
OUT/summary.json.

usage: python tools/eval_foreign.py [--count 6] [--workers 2] [--out eval_foreign] [--seed 2026]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from commands import run

ROOT = Path(__file__).resolve().parents[1]
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman_hand"
TIPS = tuple(f"tip{d}" for d in range(1, 6))


def summarise(scans: Path, fits: Path) -> dict:
    """The figures of one family's fits (module docstring), the rest-pose scan apart."""
    from anatomic_hand.backend.evaluation import evaluate

    rows = {}
    for truth in sorted(scans.glob("*.truth.json")):
        fit_dir = fits / truth.name.replace(".truth.json", "")
        if (fit_dir / "report.json").is_file():
            e = evaluate(fit_dir, truth)
            lm = e["landmark_error_mm"]["per_item"]
            rows[fit_dir.name] = {
                "tips_mm": {k: round(lm[k], 3) for k in TIPS if k in lm},
                "others_mm": float(np.mean([v for k, v in lm.items() if k not in TIPS and k != "elbow_pit"])),
                "landmarks_mm": e["landmark_error_mm"]["mean"],
                "surface_mm": e.get("surface_error_mm", {}).get("mean", float("nan")),
                "seconds": json.loads((fit_dir / "report.json").read_text()).get("seconds", float("nan")),
            }
    posed = [r for name, r in rows.items() if "rest" not in name]
    rest = [r for name, r in rows.items() if "rest" in name]
    failed = json.loads((fits / "failures.json").read_text()) if (fits / "failures.json").is_file() else []

    def stats(group):
        if not group:
            return {}
        tips = [t for r in group for t in r["tips_mm"].values()]
        return {"scans": len(group), "tips_mean_mm": float(np.mean(tips)), "tips_max_mm": float(np.max(tips)),
                "others_mm": float(np.mean([r["others_mm"] for r in group])),
                "landmarks_mm": float(np.mean([r["landmarks_mm"] for r in group])),
                "surface_mm": float(np.nanmean([r["surface_mm"] for r in group])),
                "seconds": float(np.nanmean([r["seconds"] for r in group]))}

    return {"posed": stats(posed), "rest": stats(rest), "per_scan": rows,
            "failed": [{"scan": Path(f["scan"]).name, "reason": f["reason"]} for f in failed]}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=6, help="posed scans per family (and one rest pose each)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="eval_foreign")
    ap.add_argument("--seed", type=int, default=2026)
    args = ap.parse_args(argv)
    out = Path(args.out)
    from anatomic_hand.backend import foreign

    hand = foreign.makehuman(MAKEHUMAN)
    if hand is None:
        print(f"the shared MakeHuman hand is absent ({MAKEHUMAN}); it comes with the shared/ folder")
        return 1
    families = {}
    scans = out / "makehuman_scans"
    if not scans.is_dir():
        foreign.write_scans(hand, scans, args.count, np.random.default_rng(args.seed))
    families["makehuman (foreign)"] = scans
    own = out / "own_scans"
    if not own.is_dir():
        run("synth", "--count", args.count, "--out", own, "--seed", args.seed, "--noise-mm", 0.2, "--holes",
            "--pose", "random")
        run("synth", "--count", 1, "--out", out / "own_rest", "--seed", args.seed + 1, "--noise-mm", 0.2, "--holes",
            "--pose", "rest")
        for path in (out / "own_rest").glob("scan_000.*"):
            path.rename(own / path.name.replace("scan_000", "rest_pose"))
    families["own family (synth)"] = own
    summary = {}
    for name, folder in families.items():
        fits = out / (folder.name.replace("_scans", "") + "_fits")
        if not fits.is_dir():
            run("fit-batch", folder, "--out", fits, "--workers", args.workers)
        summary[name] = summarise(folder, fits)
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"{'family':22s} {'fitted':>6s} {'tips mean':>9s} {'tips max':>8s} {'others':>7s} {'surface':>8s} "
          f"{'s/fit':>6s}   rest pose: tips / others")
    nan = float("nan")
    for name, s in summary.items():
        p, r = s["posed"], s["rest"]
        tried = p.get("scans", 0) + sum("rest" not in f["scan"] for f in s["failed"])
        print(f"{name:22s} {p.get('scans', 0):>3d}/{tried:<2d} {p.get('tips_mean_mm', nan):9.2f} "
              f"{p.get('tips_max_mm', nan):8.2f} {p.get('others_mm', nan):7.2f} {p.get('surface_mm', nan):8.3f} "
              f"{p.get('seconds', nan):6.1f}   {r.get('tips_mean_mm', nan):.2f} / {r.get('others_mm', nan):.2f} mm")
        for f in s["failed"]:
            print(f"  not fitted: {f['scan']}: {f['reason']}")
    print("targets (issue 20, foreign family): tips mean <= 3 mm and none beyond 8 mm; the pose adds at most 1 mm "
          "to the rest pose's landmark error; surface <= 0.25 mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
