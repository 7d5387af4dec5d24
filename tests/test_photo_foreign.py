"""A photograph of a hand we did not make (issue 26): the shared MakeHuman hand laid flat by its own skeleton
and skin weights, photographed orthographically from the back (0.25 mm per pixel, a 200 mm ruler) and clicked
by the definitions of backend/photo.py with 2 px click noise, beside a hand of our own family photographed the
same way. The truth is each hand's own silhouette and fingertips. Figures: docs/photo.md, tools/eval_photo.py.
"""
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import naming, photo, warp
from anatomic_hand.backend.errors import AnatomicHandError
from conftest import MAKEHUMAN, makehuman_or_skip

OUTLINE_TARGET_MM = 1.5
TIP_TARGET_MM = 3.0
# ten points left out of the 26: the 16-point subsets a user may click (tools/eval_photo.py holds the same)
SUBSETS_16 = photo.SUBSETS_16


@pytest.fixture(scope="module")
def flat():
    """The MakeHuman hand laid flat by its own rig: ``(vertices, faces, joints, rig)``."""
    laid = photo.makehuman_laid_flat(MAKEHUMAN)
    return makehuman_or_skip(laid)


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


def test_the_photo_s_pose_of_the_digits_is_the_personal_hand_s_rest(ref, foreign):
    """The MakeHuman hand was photographed with its thumb's MCP held back and its fingers apart: the personal
    hand's joints keep their anatomical ranges from that rest (its thumb MCP, held back beyond its 10 degree
    extension limit, rests at that limit), and a preset is the same anatomical pose on it as on the built-in
    hand, not the built-in angles added to the photo's pose."""
    from anatomic_hand.backend import controls, kinematics

    doc, _, outline = foreign
    personal = warp.from_photo(warp.parse_points(_subset(doc, outline=outline))).reference.skeleton
    skel = ref.skeleton
    bent = controls.fitted_angles(personal)
    mcp1 = skel.dof(naming.proximal(1), "flexion")
    assert np.isclose(personal.dof_min[mcp1], 0.0) and np.isclose(bent[mcp1], skel.dof_min[mcp1])
    spread = [skel.dof(naming.proximal(d), "ulnar_deviation") for d in (2, 4)]
    assert bent[spread[0]] < np.radians(-5) and bent[spread[1]] > np.radians(5)        # index and ring apart
    digits = np.flatnonzero(bent)
    assert len(digits) > 20
    for name in ("fist", "pinch"):
        # the personal hand's posed joints read as anatomical angles (against the built-in hand's straight rest)
        posed = kinematics.forward(personal, kinematics.Pose(angles=controls.pose_angles(personal, name)))
        anatomical, _ = kinematics.angles_from_frames(skel, posed.frames)
        wanted = controls.pose_angles(skel, name)
        off = np.degrees(np.abs(anatomical - wanted))
        # every digit joint the preset sets as it wants it, but the thumb's MCP: its photo's 15 degrees of extension
        # count as the 10 of its range (it bends 5 degrees short of the built-in hand's); before, every joint
        # got the built-in angles on top of the photo's pose (the thumb's pad 31 mm from the index's in Pinch)
        moved = [i for i in digits if wanted[i] != 0 and i != mcp1]      # the joints the preset sets
        assert len(moved) >= 13 and off[moved].max() < 0.5 and off[mcp1] < 5.0, (name, off[moved].max())
    state = kinematics.forward(personal, kinematics.Pose(angles=np.zeros(personal.n_dofs)))
    assert np.allclose(state.heads, personal.heads)                 # the rest is still the photo's hand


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


# ---------------------------------------------------------------------------------------------------------
# The photo itself: anatomic-hand warp points.json --photo hand.png
# ---------------------------------------------------------------------------------------------------------
PHOTO_SHADE = 0.3          # the synthetic photo's skin darkens toward the outline, as a rounded hand lit from above


@pytest.fixture(scope="module")
def foreign_files(flat, tmp_path_factory):
    """The MakeHuman photograph as files a user has: ``(folder, doc, truth, pixels)`` with points.json (all 26
    clicks, no outline) and hand.png (the picture, shaded, sensor noise)."""
    from anatomic_hand.backend import image

    v, f, joints, _ = flat
    doc, truth = photo.synthetic_photo(v, f, joints, noise_px=2.0, rng=7)
    pixels = photo.photo_image(doc, truth, rng=7, shade=PHOTO_SHADE)
    folder = tmp_path_factory.mktemp("photo")
    (folder / "points.json").write_text(json.dumps(doc))
    image.write_png(folder / "hand.png", pixels, row_filter=4)
    return folder, doc, truth, pixels


def _run(argv, capsys, blender=True):
    """The command line in this process: the one with the Blender commands (which reads JPEG through bpy when
    it is installed), or with ``blender=False`` the backend's alone (PNG only)."""
    if blender:
        from anatomic_hand import cli
    else:
        from anatomic_hand.backend import cli

    capsys.readouterr()
    try:
        rc = cli.main([str(a) for a in argv])
    except SystemExit as e:
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_the_command_takes_the_photo(foreign_files, own, tmp_path, capsys):
    from anatomic_hand.backend.reference_files import read_reference

    folder, doc, truth, _ = foreign_files
    rc, out, err = _run(["warp", folder / "points.json", "--photo", folder / "hand.png", "--out", tmp_path / "me",
                         "--plane", "palm"], capsys)
    assert rc == 0, err
    assert "outline constraints" in out
    rep = json.loads((tmp_path / "me" / "warp_report.json").read_text())
    assert rep["outline_points"] > 100
    warped, _ = read_reference(tmp_path / "me")
    A, b = photo.photo_map({k: np.array(v) for k, v in rep["targets"].items()}, doc)
    result = photo.evaluate(warped.skin_vertices, warped.skin_faces, warped.feature_points, A, b, truth)
    own_doc, own_truth, _ = own
    own_result = photo.judge(own_doc, own_truth, pixels=photo.photo_image(own_doc, own_truth, rng=8,
                                                                          shade=PHOTO_SHADE), plane="palm")
    print(f"\n--photo, palm plane: MakeHuman {_figures(result)}; own family {_figures(own_result)}")
    assert _meets(result), _figures(result)
    assert _meets(own_result), _figures(own_result)


def test_the_photo_with_16_points(foreign_files):
    _, doc, truth, pixels = foreign_files
    for label in ("no fingertips", "thumb and DIPs"):
        r = photo.judge(_subset(doc, SUBSETS_16[label]), truth, pixels=pixels, plane="palm")
        assert _meets(r), f"{label}: {_figures(r)}"


def test_the_outline_is_found_in_any_kind_of_png(foreign_files, tmp_path):
    from anatomic_hand.backend import image

    _, doc, _, pixels = foreign_files
    clicked = warp.parse_points(doc)
    rgb = warp.with_photo_outline(clicked, pixels).outline
    grey16 = (pixels.astype(float).mean(axis=2) * 257).astype(np.uint16)
    hand = np.abs(pixels.astype(int) - pixels[0, 0]).max(axis=2) > 40
    cutout = np.concatenate([np.random.default_rng(1).integers(0, 256, pixels.shape).astype(np.uint8),
                             np.zeros(pixels.shape[:2] + (1,), np.uint8)], axis=2)       # hidden colours, alpha 0
    cutout[hand] = np.concatenate([pixels[hand], np.full((hand.sum(), 1), 255, np.uint8)], axis=1)
    for name, picture in (("grey16.png", grey16), ("cutout.png", cutout)):
        image.write_png(tmp_path / name, picture, row_filter=1)
        found = warp.with_photo_outline(clicked, image.read_image(tmp_path / name)).outline
        d = np.array([np.linalg.norm(rgb - p, axis=1).min() for p in found[::10]])
        assert np.percentile(d, 95) <= 1.5, name                      # pixels


def test_a_photo_that_does_not_fit_the_clicks_is_refused(foreign_files, tmp_path, capsys):
    from anatomic_hand.backend import image

    folder, doc, _, pixels = foreign_files
    image.write_png(tmp_path / "small.png", pixels[::2, ::2])
    image.write_png(tmp_path / "plain.png", np.full_like(pixels, 230))
    image.write_png(tmp_path / "mirrored.png", pixels[:, ::-1])         # another hand's photo, the same size
    (tmp_path / "hand.jpg").write_bytes(b"\xff\xd8\xff\xe0\x00\x10JFIF\x00")
    square = [[100, 100], [1000, 100], [1000, 1000], [100, 1000]] * 5
    (tmp_path / "with_outline.json").write_text(json.dumps({**doc, "outline": square}))
    (tmp_path / "torn.png").write_bytes((folder / "hand.png").read_bytes()[:3000])
    points = folder / "points.json"
    for photo_file, points_file, message in (
            ("small.png", points, r"is 560 x 533 pixels, but the points were clicked on an image of 1120 x 1066"),
            ("plain.png", points, "no hand found"),
            ("mirrored.png", points, r"mm outside the hand found in mirrored.png \(\d+ of 26 clicks\): the photo "
                                     r"shows something else, or the points were clicked on another image"),
            ("hand.jpg", points, "is a JPEG image; only PNG"),
            ("torn.png", points, "cut short"),
            ("absent.png", points, "does not exist"),
            ("hand.png", tmp_path / "with_outline.json", "has an outline and hand.png would give another")):
        src = tmp_path / photo_file if photo_file != "hand.png" else folder / "hand.png"
        rc, out, err = _run(["warp", points_file, "--photo", src, "--out", tmp_path / "me"], capsys, blender=False)
        assert rc == 2 and len(err.strip().splitlines()) == 1, err
        assert "Traceback" not in err and re.search(message, err), err
        assert not (tmp_path / "me").exists()                            # nothing written, half or whole


def test_a_jpeg_without_blender_is_refused_by_name(foreign_files, tmp_path):
    """The whole command line (which reads JPEG through bpy when it can) on a machine without the bpy module:
    the backend's refusal naming the format, not an internal error."""
    import subprocess
    import sys

    folder, _, _, _ = foreign_files
    (tmp_path / "hand.jpg").write_bytes(b"\xff\xd8\xff\xe0\x00\x10JFIF\x00")
    code = ("import sys; sys.modules['bpy'] = None; from anatomic_hand.cli import main; "
            "sys.exit(main(sys.argv[1:]))")
    r = subprocess.run([sys.executable, "-c", code, "warp", str(folder / "points.json"), "--photo",
                        str(tmp_path / "hand.jpg"), "--out", str(tmp_path / "me")], capture_output=True, text=True)
    assert r.returncode == 2 and "is a JPEG image; only PNG" in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "me").exists()
