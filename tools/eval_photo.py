"""The photo warp judged on synthetic photographs (docs/photo.md): a hand of our own family (a synthetic person
of the population) and one of another family (the shared MakeHuman hand laid flat by its own skeleton and
weights), each photographed orthographically from the back at 0.25 mm per pixel with a 200 mm ruler and
clicked by the definitions of backend/photo.py with 2 px click noise.

usage: python tools/eval_photo.py [--subsets 8] [--seed 2026] [--out eval/photo.json] [--picture PNG]
       [--warp-picture PNG] [--picture-only]

Prints, per hand and plane, with the clicks alone and with the outline found in the photo's pixels: the mean
distance of the warped hand's outline from the true one (mm, the hand beyond the wrist line) and each
fingertip's error (mm, in the photo's plane), with all 26 points and the worst of the 16-point subsets tried
(the designed ones of photo.SUBSETS_16 and ``--subsets`` random ones). ``--picture`` draws the reference and the
MakeHuman hand with their 26 points (docs/feature_points.png), ``--warp-picture`` the MakeHuman photograph's
outline against the warped hand's (docs/photo_foreign.png).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MAKEHUMAN = ROOT.parent / "shared" / "data" / "makehuman_hand"

def makehuman_flat():
    """The shared MakeHuman hand laid flat: ``(vertices, faces, joints)``, or None when it is absent."""
    from anatomic_hand.backend import photo

    laid = photo.makehuman_laid_flat(MAKEHUMAN)
    return None if laid is None else laid[:3]


def own_family(ref, seed):
    """A synthetic person of the population: ``(vertices, faces, joints)``."""
    from anatomic_hand.backend import photo, synth

    shape = synth.population(ref, 1, seed)[0]
    return shape.vertices, ref.skin_faces, photo.skeleton_joints(ref.skeleton, shape.heads, shape.tails)


def subsets(names, count, seed):
    from anatomic_hand.backend import photo

    out = {"26": list(names)}
    out.update({k: [n for n in names if n not in drop] for k, drop in photo.SUBSETS_16.items()})
    rng = np.random.default_rng(seed)
    for i in range(count):
        pick = set(rng.choice(names, 16, replace=False).tolist())
        out[f"random {i}"] = [n for n in names if n in pick]
    return out


def evaluate_hand(hand, seed, count, planes=("fit", "palm")):
    """Rows of figures for one hand: per plane, outline or not, subset."""
    from anatomic_hand.backend import photo
    from anatomic_hand.backend.errors import AnatomicHandError

    v, f, joints = hand
    doc, truth = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=seed)
    outline = photo.outline_from_image(photo.photo_image(doc, truth, rng=seed))[::4].tolist()
    rows = []
    for name, keep in subsets(list(doc["points"]), count, seed).items():
        for plane in planes:
            for with_outline in (False, True):
                d = {**doc, "points": {k: doc["points"][k] for k in keep}}
                if with_outline:
                    d["outline"] = outline
                try:
                    r = photo.judge(d, truth, plane=plane)
                    rows.append({"subset": name, "plane": plane, "outline": with_outline,
                                 "outline_mm": r["outline_mm"], "tip_mm": r["tip_mm"],
                                 "relaxed": r["report"]["relaxed_points"]})
                except AnatomicHandError as e:
                    rows.append({"subset": name, "plane": plane, "outline": with_outline, "refused": str(e)})
    return doc, truth, rows


def summary(rows):
    """Per plane and outline: the 26-point figures and the worst over the 16-point subsets."""
    out = {}
    for plane in ("fit", "palm"):
        for with_outline in (False, True):
            sel = [r for r in rows if r["plane"] == plane and r["outline"] == with_outline]
            if not sel:
                continue
            full = next(r for r in sel if r["subset"] == "26")
            sixteen = [r for r in sel if r["subset"] != "26"]
            refused = [r["subset"] for r in sel if "refused" in r]
            ok = [r for r in sixteen if "refused" not in r]
            worst = max(ok, key=lambda r: r["outline_mm"]) if ok else None
            out[f"{plane}{' + outline' if with_outline else ''}"] = {
                "26": None if "refused" in full else {"outline_mm": full["outline_mm"], "tip_mm": full["tip_mm"]},
                "16 worst outline": None if worst is None else {"subset": worst["subset"],
                                                                "outline_mm": worst["outline_mm"],
                                                                "tip_mm": worst["tip_mm"]},
                "16 worst tip_mm": {d: max(r["tip_mm"][d] for r in ok) for d in (1, 2, 3, 4, 5)} if ok else None,
                "refused": refused}
    return out


def print_summary(title, unwarped, s):
    print(f"\n{title} (unwarped reference: outline {unwarped['outline_mm']:.2f} mm)")
    for key, row in s.items():
        parts = []
        if row["26"]:
            parts.append(f"26: outline {row['26']['outline_mm']:.2f} mm, tips "
                         + " ".join(f"{t:.1f}" for t in row["26"]["tip_mm"].values()))
        if row["16 worst outline"]:
            w = row["16 worst outline"]
            parts.append(f"16 worst: outline {w['outline_mm']:.2f} mm ({w['subset']}), worst tips "
                         + " ".join(f"{t:.1f}" for t in row["16 worst tip_mm"].values()))
        if row["refused"]:
            parts.append(f"refused: {', '.join(row['refused'])}")
        print(f"  {key:14s} " + "; ".join(parts))


def _colour(name):
    for prefix, colour in (("tip", "tab:red"), ("mcp", "tab:blue"), ("web", "tab:green"), ("wrist", "tab:purple"),
                           ("ulna", "tab:purple")):
        if name.startswith(prefix):
            return colour
    return "tab:orange"                     # the knuckles of the IP, PIP and DIP joints


def picture(path, ref, mh):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from anatomic_hand.backend import photo

    hands = [("the reference (its source points)", ref.skin_vertices, ref.skin_faces,
              photo.skeleton_joints(ref.skeleton))]
    if mh is not None:
        hands.append(("the MakeHuman hand laid flat (its clicks)",) + tuple(mh))
    fig, axes = plt.subplots(1, len(hands), figsize=(6.2 * len(hands), 8.2))
    for ax, (title, v, f, joints) in zip(np.atleast_1d(axes), hands):
        view = photo.dorsal_view(joints)
        sil = photo.silhouette(view.plane(v), f)
        clicks = photo.clicked_points(sil, joints.mapped(view.plane))
        H, W = sil.mask.shape
        ax.imshow(sil.mask, cmap="Greys", vmin=0, vmax=3.0, extent=(sil.origin[0], sil.origin[0] + W * sil.px,
                                                                   sil.origin[1] - H * sil.px, sil.origin[1]))
        for d, chain in joints.mapped(view.plane).digits.items():
            ax.plot(chain[:-1, 0], chain[:-1, 1], color="0.55", lw=0.8, ls=":")
        for name, p in clicks.items():
            ax.plot(*p, "o", ms=4, color=_colour(name))
            ax.annotate(name, p, xytext=(3, 3), textcoords="offset points", fontsize=6.5)
        w = clicks["wrist_radial"] + clicks["wrist_ulnar"]
        ax.set_xlim(0.5 * w[0] - 95, 0.5 * w[0] + 95)
        ax.set_ylim(0.5 * w[1] - 35, 0.5 * w[1] + 215)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("mm")
    fig.suptitle("The 26 feature points where a person clicks them on a photograph of the back of a flat hand\n"
                 "tips: the outline's end along the digit; knuckles: the middle of the digit at the joint; webs: "
                 "the bottom of the gap; wrist: the outline across the wrist joint", fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)


def warp_picture(path, hand, seed):
    """The MakeHuman photograph's true outline against the warped hand's, with the clicks alone and with the
    photo's outline, 26 points, palm plane (docs/photo_foreign.png)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from anatomic_hand.backend import photo, warp

    v, f, joints = hand
    doc, truth = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=seed)
    outline = photo.outline_from_image(photo.photo_image(doc, truth, rng=seed))[::4].tolist()
    fig, axes = plt.subplots(1, 2, figsize=(12, 7.6))
    for ax, (title, d) in zip(axes, (("the clicks alone", doc), ("the clicks and the photo's outline",
                                                                 {**doc, "outline": outline}))):
        res = warp.from_photo(warp.parse_points(d), plane="palm")
        A, b = photo.photo_map(res.targets, doc)
        placed = res.reference.skin_vertices @ A.T + b
        frame = photo.frame_around(truth.points2d, placed)
        true_sil = photo.silhouette(truth.points2d, truth.faces, frame=frame)
        warped = photo.silhouette(placed, res.reference.skin_faces, frame=frame)
        e = photo.evaluate(res.reference.skin_vertices, res.reference.skin_faces, res.reference.feature_points, A, b,
                           truth)
        t, w = true_sil.contour(), warped.contour()
        ax.plot(t[:, 0], t[:, 1], "k-", lw=1.0, label="the photographed hand")
        ax.plot(w[:, 0], w[:, 1], "r-", lw=0.8, label="the warped reference")
        mpp = warp.parse_points(doc).mm_per_pixel
        clicks = np.array(list(doc["points"].values())) * [mpp, -mpp]
        ax.plot(clicks[:, 0], clicks[:, 1], "b.", ms=4, label="the clicks")
        c = truth.clicks["wrist_radial"] + truth.clicks["wrist_ulnar"]
        ax.set_xlim(0.5 * c[0] - 95, 0.5 * c[0] + 95)
        ax.set_ylim(0.5 * c[1] - 35, 0.5 * c[1] + 200)
        ax.set_aspect("equal")
        ax.set_title(f"{title}: outline {e['outline_mm']:.2f} mm on average", fontsize=10)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--subsets", type=int, default=8, help="random 16-point subsets beside the designed ones")
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--out", default="eval/photo.json")
    ap.add_argument("--picture", default=None, help="draw the feature-point picture to this PNG")
    ap.add_argument("--warp-picture", default=None, help="draw the MakeHuman warp's outlines to this PNG")
    ap.add_argument("--picture-only", action="store_true", help="draw the pictures and stop")
    args = ap.parse_args(argv)
    from anatomic_hand.backend import photo
    from anatomic_hand.backend.anatomy.reference import reference

    ref = reference("right")
    mh = makehuman_flat()
    if args.picture:
        picture(args.picture, ref, mh)
    if args.warp_picture and mh is not None:
        warp_picture(args.warp_picture, mh, args.seed)
    if args.picture_only:
        return
    result = {}
    hands = {"own family": own_family(ref, args.seed)}
    if mh is None:
        print(f"the shared MakeHuman hand is absent ({MAKEHUMAN}): only our own family", file=sys.stderr)
    else:
        hands["foreign family (MakeHuman)"] = mh
    for title, hand in hands.items():
        doc, truth, rows = evaluate_hand(hand, args.seed, args.subsets)
        unwarped = photo.judge_unwarped(doc, truth, ref)
        s = summary(rows)
        print_summary(title, unwarped, s)
        result[title] = {"unwarped": unwarped, "summary": s, "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1, default=float))
    print(f"\nwritten to {args.out}")


if __name__ == "__main__":
    main()
