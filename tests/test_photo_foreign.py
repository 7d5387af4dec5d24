"""A photograph of a hand we did not make (issue 26): the shared MakeHuman hand laid flat by its own skeleton
and skin weights, photographed orthographically from the back (0.25 mm per pixel, a 200 mm ruler) and clicked
by the definitions of backend/photo.py with 2 px click noise, beside a hand of our own family photographed the
same way. The truth is each hand's own silhouette and fingertips. Figures: docs/photo.md, tools/eval_photo.py.
"""
import json
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import naming, photo, warp
from anatomic_hand.backend.errors import AnatomicHandError
from conftest import MAKEHUMAN

OUTLINE_TARGET_MM = 1.5
TIP_TARGET_MM = 3.0
# ten points left out of the 26: the 16-point subsets a user may click (tools/eval_photo.py holds the same)
SUBSETS_16 = photo.SUBSETS_16


@pytest.fixture(scope="module")
def flat():
    """The MakeHuman hand laid flat by its own rig: ``(vertices, faces, joints, rig)``."""
    laid = photo.makehuman_laid_flat(MAKEHUMAN)
    if laid is None:
        pytest.skip(f"the shared MakeHuman hand is absent ({MAKEHUMAN}); it comes with the shared/ folder")
    return laid


def _photographed(v, f, joints, seed=7):
    doc, truth = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=seed)
    outline = photo.outline_from_image(photo.photo_image(doc, truth, rng=seed))
    return doc, truth, outline


@pytest.fixture(scope="module")
def foreign(flat):
    v, f, joints, _ = flat
    return _photographed(v, f, joints)


@pytest.fixture(scope="module")
def own(ref):
    from anatomic_hand.backend import synth

    shape = synth.population(ref, 1, 10)[0]
    return _photographed(shape.vertices, ref.skin_faces, photo.skeleton_joints(ref.skeleton, shape.heads, shape.tails),
                         seed=8)


def _subset(doc, drop=(), outline=None):
    out = {**doc, "points": {k: p for k, p in doc["points"].items() if k not in drop}}
    if outline is not None:
        out["outline"] = outline[::4].tolist()
    return out


def _meets(result, outline_mm=OUTLINE_TARGET_MM, tip_mm=TIP_TARGET_MM):
    return result["outline_mm"] <= outline_mm and max(result["tip_mm"].values()) <= tip_mm


def _figures(result):
    return f"outline {result['outline_mm']:.2f} mm, tips " + " ".join(f"{t:.1f}" for t in result["tip_mm"].values())


# ---------------------------------------------------------------------------------------------------------
# The definitions
# ---------------------------------------------------------------------------------------------------------
def test_the_reference_points_are_where_a_person_clicks_them(ref):
    joints = photo.skeleton_joints(ref.skeleton)
    view = photo.dorsal_view(joints)
    assert view.normal @ -warp.volar_direction(ref) > 0.999           # the palm plane is the photo's
    sil = photo.silhouette(view.plane(ref.skin_vertices), ref.skin_faces)
    clicks = photo.clicked_points(sil, joints.mapped(view.plane))
    seen = {k: view.plane(p[None])[0] for k, p in ref.feature_points.items()}
    assert max(np.linalg.norm(seen[k] - clicks[k]) for k in clicks) < 0.5
    outline = sil.outline()

    def to_outline(p):
        return np.linalg.norm(outline - p, axis=1).min()

    for k in ("wrist_radial", "wrist_ulnar") + tuple(naming.tip(d) for d in naming.DIGITS) \
            + tuple(naming.web(d) for d in (1, 2, 3, 4)):
        assert to_outline(clicks[k]) < 0.5, k                          # on the outline
    for a, b in photo.WEBS:
        # the bottom of the gap: a step toward the wrist is on the hand, a step away is background
        ca, cb = joints.mapped(view.plane).digits[a], joints.mapped(view.plane).digits[b]
        bis = (ca[1] - ca[0]) / np.linalg.norm(ca[1] - ca[0]) + (cb[1] - cb[0]) / np.linalg.norm(cb[1] - cb[0])
        bis /= np.linalg.norm(bis)
        w = clicks[naming.web(a)]
        assert sil.contains(w - bis)[0] and not sil.contains(w + bis)[0], naming.web(a)
    # the thumb's knuckles are on the thumb as the photo shows it, not on its side
    assert to_outline(clicks["ip1"]) > 6.0


def test_the_foreign_hand_is_laid_flat_by_its_own_rig(flat):
    v_flat, f, joints, (v, heads, tails, parents, chains, wrist) = flat
    n = photo.palm_normal(joints)
    for d, chain in joints.digits.items():
        dirs = np.diff(chain, axis=0)
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        assert np.abs(dirs @ n).max() < 0.02, d                        # parallel to the palm
        assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", dirs[1:], dirs[:-1]), -1, 1))).max() < 0.5, d
    fore = heads[wrist] - heads[parents[wrist]]                       # the forearm's bone, which stays
    assert abs(fore @ n) / np.linalg.norm(fore) < 0.02                 # the wrist straight, the forearm flat
    # the skin followed the bones: edges stretched by the pose by at most a third
    e = f[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    ratio = np.linalg.norm(v_flat[e[:, 0]] - v_flat[e[:, 1]], axis=1) / np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1)
    assert 0.6 < ratio.min() and ratio.max() < 1.5
    # the fingers stand apart in the photo: every web is found
    view = photo.dorsal_view(joints)
    clicks = photo.clicked_points(photo.silhouette(view.plane(v_flat), f), joints.mapped(view.plane))
    assert all(np.isfinite(p).all() for p in clicks.values())


def test_the_outline_is_found_in_the_photos_pixels(foreign):
    doc, truth, outline = foreign
    mpp = 0.25
    frame = photo.frame_around(truth.points2d)
    contour = photo.silhouette(truth.points2d, truth.faces, frame=frame).contour()
    found = outline * [mpp, -mpp]
    inside_image = (found[:, 0] > 2) & (found[:, 0] < doc["image_size"][0] * mpp - 2) \
        & (-found[:, 1] < doc["image_size"][1] * mpp - 2)
    d = np.array([np.linalg.norm(contour - p, axis=1).min() for p in found[inside_image][::3]])
    assert np.median(d) < 0.2 and np.percentile(d, 95) < 0.5              # the ruler bar is not part of it
    with pytest.raises(AnatomicHandError, match="no hand found"):
        photo.outline_from_image(np.full((50, 60, 3), 200, np.uint8))


# ---------------------------------------------------------------------------------------------------------
# The figures
# ---------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("plane", ["fit", "palm"])
def test_a_foreign_hand_with_all_26_points(ref, foreign, own, plane):
    doc, truth, outline = foreign
    unwarped = photo.judge_unwarped(doc, truth, ref)
    clicks_only = photo.judge(_subset(doc), truth, plane=plane)
    with_outline = photo.judge(_subset(doc, outline=outline), truth, plane=plane)
    own_doc, own_truth, _ = own
    own_result = photo.judge(_subset(own_doc), own_truth, plane=plane)
    print(f"\n{plane}: foreign, clicks only: {_figures(clicks_only)}; with the outline: {_figures(with_outline)}; "
          f"unwarped {unwarped['outline_mm']:.2f} mm; own family, clicks only: {_figures(own_result)}")
    assert clicks_only["report"]["relaxed_points"] == {}                 # a consistent hand: nothing relaxed
    assert clicks_only["outline_mm"] < 0.6 * unwarped["outline_mm"]
    assert max(clicks_only["tip_mm"].values()) <= TIP_TARGET_MM          # every tip clicked
    assert _meets(with_outline), _figures(with_outline)
    assert with_outline["report"]["outline_points"] > 100
    assert _meets(own_result), _figures(own_result)


@pytest.mark.slow
@pytest.mark.parametrize("plane", ["fit", "palm"])
def test_a_foreign_hand_with_16_points_and_its_outline(foreign, plane):
    doc, truth, outline = foreign
    names = list(doc["points"])
    drops = dict(SUBSETS_16)
    rng = np.random.default_rng(26)
    for i in range(2):
        drops[f"random {i}"] = tuple(rng.choice(names, 10, replace=False).tolist())
    for label, drop in drops.items():
        r = photo.judge(_subset(doc, drop, outline), truth, plane=plane)
        assert _meets(r), f"{label}: {_figures(r)}"


def test_an_own_family_hand_with_16_points(own):
    doc, truth, _ = own
    for label in ("no knuckle row", "no wrist"):
        r = photo.judge(_subset(doc, SUBSETS_16[label]), truth, plane="palm")
        assert _meets(r), f"{label}: {_figures(r)}"


# ---------------------------------------------------------------------------------------------------------
# Contradictions: named when truly misplaced, relaxed when merely unusual
# ---------------------------------------------------------------------------------------------------------
def _moved(doc, **changes):
    out = json.loads(json.dumps(doc))
    for k, v in changes.items():
        out["points"][k] = v
    return out


def test_misplaced_clicks_are_named(foreign):
    doc, _, _ = foreign
    p = doc["points"]
    for changes, message in (({"dip3": p["dip4"]}, r"dip3 lies on the ring finger, \d+ mm from the line of its own"),
                             ({"tip2": p["tip3"], "tip3": p["tip2"]}, "tip2 and tip3 look swapped"),
                             ({"web23": p["web34"]}, "web23 lies between the middle finger and the ring finger, not "
                                                     "between the index finger and the middle finger"),
                             ({"pip4": [p["pip4"][0] + 160.0, p["pip4"][1]]}, "pip4 lies on the little finger"),
                             ({"wrist_ulnar": [p["wrist_ulnar"][0], p["wrist_ulnar"][1] + 160.0]},
                              "wrist_ulnar lies [0-9]+ mm from where the other points put it")):
        with pytest.raises(AnatomicHandError, match=message):
            warp.from_photo(warp.parse_points(_moved(doc, **changes)))


def test_an_unusual_click_is_relaxed_and_reported_not_refused(foreign):
    doc, truth, _ = foreign
    x, y = doc["points"]["wrist_ulnar"]
    res = warp.from_photo(warp.parse_points(_moved(doc, wrist_ulnar=[x, y + 120.0])))    # 30 mm down the arm
    assert list(res.report["relaxed_points"]) == ["wrist_ulnar"]
    # relaxed: the warp does not pass through the click
    f_click = res.reference.feature_points["wrist_ulnar"]
    assert np.linalg.norm(f_click - res.targets["wrist_ulnar"]) > 5.0


# ---------------------------------------------------------------------------------------------------------
# The outline as input
# ---------------------------------------------------------------------------------------------------------
def test_the_command_takes_an_outline(foreign, tmp_path):
    doc, _, outline = foreign
    (tmp_path / "points.json").write_text(json.dumps(_subset(doc, SUBSETS_16["no fingertips"], outline)))
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "warp", str(tmp_path / "points.json"), "--out",
                        str(tmp_path / "me"), "--plane", "palm"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "me" / "warp_report.json").read_text())
    assert rep["outline_points"] > 100 and set(rep["outline_anchors_found"]) >= {"tip1", "tip3", "web12"}


@pytest.mark.parametrize("outline,message", [
    ([[10, 10]] * 5, "expected at least 20 entries"),
    ([[10 + i, 10] for i in range(30)], "too little for a hand"),
    ([[1e5, 10]] + [[10 + i, 10 + i * i] for i in range(30)], "lies outside"),
    ("none", "expected a list"),
])
def test_a_bad_outline_is_refused_with_a_reason(foreign, outline, message):
    doc, _, _ = foreign
    with pytest.raises(AnatomicHandError, match=message):
        warp.parse_points({**doc, "outline": outline})
