"""The photo warp judged on synthetic photographs (docs/photo.md): a hand of our own family (a synthetic person
of the population) and one of another family (the shared MakeHuman hand laid flat by its own skeleton and
weights), each photographed orthographically from the back at 0.25 mm per pixel with a 200 mm ruler and
clicked by the definitions of backend/photo.py with 2 px click noise.

usage: python tools/eval_photo.py [--subsets 8] [--seed 2026] [--out eval/photo.json] [--picture PNG]
       [--warp-picture PNG] [--picture-only]

Prints, per hand and plane, with the clicks alone, with the outline found in the photo's pixels given in the
points file, and with the photograph itself as a PNG file (``anatomic-hand warp points.json --photo hand.png``
on the files under ``photo_files/`` beside ``--out``): the mean distance of the warped hand's outline from the
true one (mm, the hand beyond the wrist line) and each fingertip's error (mm, in the photo's plane), with all
26 points and the worst of the 16-point subsets tried (the designed ones of photo.SUBSETS_16 and ``--subsets``
random ones). ``--picture`` draws the reference and the MakeHuman hand with their 26 points
(docs/feature_points.png), ``--warp-picture`` the MakeHuman photograph as the PNG ``--photo`` reads with the
outline found in it, and its true outline against the warped hand's with the clicks alone and with the photo
(docs/photo_foreign.png).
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


MODES = ("clicks", "outline", "photo")      # the clicks alone; with the outline in the points file; with the PNG
PHOTO_SHADE = 0.3


def photo_files(hand, seed, folder):
    """The synthetic photograph as a user's files in ``folder``: points.json (the 26 clicks) and hand.png (the
    picture: the silhouette in a skin colour shaded toward its outline, a ruler bar, sensor noise). Returns
    ``(doc, truth, png path)``."""
    from anatomic_hand.backend import image, photo

    v, f, joints = hand
    doc, truth = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=seed)
    (folder / "points.json").write_text(json.dumps(doc))
    image.write_png(folder / "hand.png", photo.photo_image(doc, truth, rng=seed, shade=PHOTO_SHADE), row_filter=4)
    return doc, truth, folder / "hand.png"


def run_command(doc, truth, png, plane, folder):
    """``anatomic-hand warp points.json --photo hand.png`` (in this process) and the figures of what it wrote."""
    import contextlib
    import io as textio

    from anatomic_hand import cli
    from anatomic_hand.backend import photo
    from anatomic_hand.backend.errors import AnatomicHandError
    from anatomic_hand.backend.reference_files import read_reference

    out, err = textio.StringIO(), textio.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = cli.main(["warp", str(folder / "points.json"), "--photo", str(png), "--plane", plane, "--out",
                       str(folder / f"me_{plane}"), "--overwrite"])
    if rc != 0:
        raise AnatomicHandError(err.getvalue().strip())
    rep = json.loads((folder / f"me_{plane}" / "warp_report.json").read_text())
    warped, _ = read_reference(folder / f"me_{plane}")
    A, b = photo.photo_map({k: np.array(p) for k, p in rep["targets"].items()}, doc)
    return {**photo.evaluate(warped.skin_vertices, warped.skin_faces, warped.feature_points, A, b, truth),
            "report": rep, "command": out.getvalue().strip()}


def evaluate_hand(hand, seed, count, folder, planes=("fit", "palm")):
    """Rows of figures for one hand: per plane, input (:data:`MODES`), subset. The 26 points with the photo
    run the command line on the files of :func:`photo_files`; the subsets the same warp in this process."""
    from anatomic_hand.backend import image, photo
    from anatomic_hand.backend.errors import AnatomicHandError

    folder.mkdir(parents=True, exist_ok=True)
    doc, truth, png = photo_files(hand, seed, folder)
    pixels = image.read_image(png)
    outline = photo.outline_from_image(photo.photo_image(doc, truth, rng=seed))[::4].tolist()
    rows = []
    for name, keep in subsets(list(doc["points"]), count, seed).items():
        for plane in planes:
            for mode in MODES:
                d = {**doc, "points": {k: doc["points"][k] for k in keep}}
                if mode == "outline":
                    d["outline"] = outline
                try:
                    if mode == "photo" and name == "26":
                        r = run_command(doc, truth, png, plane, folder)
                    else:
                        r = photo.judge(d, truth, pixels=pixels if mode == "photo" else None, plane=plane)
                    rows.append({"subset": name, "plane": plane, "mode": mode, "outline_mm": r["outline_mm"],
                                 "tip_mm": r["tip_mm"], "relaxed": r["report"]["relaxed_points"]})
                except AnatomicHandError as e:
                    rows.append({"subset": name, "plane": plane, "mode": mode, "refused": str(e)})
    return doc, truth, rows


def summary(rows):
    """Per plane and outline: the 26-point figures and the worst over the 16-point subsets."""
    out = {}
    for plane in ("fit", "palm"):
        for mode in MODES:
            sel = [r for r in rows if r["plane"] == plane and r["mode"] == mode]
            if not sel:
                continue
            full = next(r for r in sel if r["subset"] == "26")
            sixteen = [r for r in sel if r["subset"] != "26"]
            refused = [r["subset"] for r in sel if "refused" in r]
            ok = [r for r in sixteen if "refused" not in r]
            worst = max(ok, key=lambda r: r["outline_mm"]) if ok else None
            out[f"{plane}, {mode}"] = {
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
    """The MakeHuman photograph as the PNG the command reads, with the outline found in it and the clicks; the
    true outline against the warped hand's with the clicks alone and with the photo, 26 points, palm plane
    (docs/photo_foreign.png)."""
    import tempfile

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from anatomic_hand.backend import image, photo, warp

    with tempfile.TemporaryDirectory() as tmp:
        doc, truth, png = photo_files(hand, seed, Path(tmp))
        pixels = image.read_image(png)
    clicked = warp.parse_points(doc)
    found = warp.with_photo_outline(clicked, pixels, "hand.png").outline
    mpp = clicked.mm_per_pixel
    fig, axes = plt.subplots(1, 3, figsize=(17, 7.2))
    ax = axes[0]
    h, w = pixels.shape[:2]
    shown = photo.photo_image(doc, truth, noise=0.0, shade=PHOTO_SHADE)     # its sensor noise left out of the figure
    ax.imshow(shown, extent=(0, w, h, 0))
    ax.plot(*np.vstack([found, found[:1]]).T, "c-", lw=0.9, label="the outline found in hand.png")
    pts = np.array(list(doc["points"].values()))
    ax.plot(pts[:, 0], pts[:, 1], "b.", ms=4, label="the clicks")
    ax.set_title("hand.png (what --photo reads; shown without its noise)\nand the outline found in it", fontsize=10)
    ax.legend(loc="lower right", fontsize=8)
    for ax, (title, pp) in zip(axes[1:], (("the clicks alone", clicked), ("the clicks and --photo hand.png",
                                                                          warp.with_photo_outline(clicked, pixels)))):
        res = warp.from_photo(pp, plane="palm")
        A, b = photo.photo_map(res.targets, doc)
        placed = res.reference.skin_vertices @ A.T + b
        frame = photo.frame_around(truth.points2d, placed)
        true_sil = photo.silhouette(truth.points2d, truth.faces, frame=frame)
        warped = photo.silhouette(placed, res.reference.skin_faces, frame=frame)
        e = photo.evaluate(res.reference.skin_vertices, res.reference.skin_faces, res.reference.feature_points, A, b,
                           truth)
        t, wc = true_sil.contour(), warped.contour()
        ax.plot(t[:, 0], t[:, 1], "k-", lw=1.0, label="the photographed hand")
        ax.plot(wc[:, 0], wc[:, 1], "r-", lw=0.8, label="the warped reference")
        clicks = pts * [mpp, -mpp]
        ax.plot(clicks[:, 0], clicks[:, 1], "b.", ms=4, label="the clicks")
        c = truth.clicks["wrist_radial"] + truth.clicks["wrist_ulnar"]
        ax.set_xlim(0.5 * c[0] - 95, 0.5 * c[0] + 95)
        ax.set_ylim(0.5 * c[1] - 35, 0.5 * c[1] + 200)
        ax.set_aspect("equal")
        tips = " ".join(f"{x:.1f}" for x in e["tip_mm"].values())
        ax.set_title(f"{title}:\noutline {e['outline_mm']:.2f} mm on average, tips {tips} mm", fontsize=10)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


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
        folder = Path(args.out).parent / "photo_files" / title.split()[0]
        doc, truth, rows = evaluate_hand(hand, args.seed, args.subsets, folder)
        unwarped = photo.judge_unwarped(doc, truth, ref)
        s = summary(rows)
        print_summary(title, unwarped, s)
        result[title] = {"unwarped": unwarped, "summary": s, "rows": rows}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1, default=float))
    print(f"\nwritten to {args.out}")


if __name__ == "__main__":
    main()
