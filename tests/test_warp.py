"""A personal hand from a photograph (paper 2 sec. 5): exactness, a synthetic photograph, integrity, side
detection, contradictions, the command and its output as a reference folder that animates."""
import json
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import geometry, kinematics, skinning, synth, warp
from anatomic_hand.backend.errors import AnatomicHandError
from anatomic_hand.backend.registration.articulated import hand_vertices
from anatomic_hand.backend.rotations import rotvec_to_matrix


def test_control_points_and_affine_maps_are_reproduced(ref):
    src = np.array(list(ref.feature_points.values()))
    rng = np.random.default_rng(1)
    tgt = src + rng.normal(0, 3.0, src.shape)
    f = warp.rbf_warp(src, tgt)
    assert np.abs(f(src) - tgt).max() < 1e-6
    A = 1.13 * rotvec_to_matrix([0.2, -0.4, 0.1])
    g = warp.rbf_warp(src, src @ A.T + [5.0, -2.0, 7.0])
    v = ref.skin_vertices
    assert np.abs(g(v) - (v @ A.T + [5.0, -2.0, 7.0])).max() < 1e-6


@pytest.mark.parametrize("scale,turn", [(1.0, 0.0), (1.2, 0.0), (0.85, 0.6)])
def test_a_scaled_or_turned_photo_of_the_reference_gives_it_back(ref, scale, turn):
    n, up = warp.photo_axes(ref)
    c = np.mean(list(ref.feature_points.values()), axis=0)
    R = rotvec_to_matrix(n * turn)                     # turned within the photo's plane
    moved = {k: c + scale * (R @ (p - c)) for k, p in ref.feature_points.items()}
    res = warp.from_photo(warp.parse_points(warp.synthetic_photo(moved, n, up)))
    out = res.reference.skin_vertices
    # the result is the reference scaled about some point and placed rigidly: a similarity, exactly
    s, Rs, t = _similarity(ref.skin_vertices, out)
    assert abs(s - scale) < 1e-6
    assert np.abs(s * ref.skin_vertices @ Rs.T + t - out).max() < 1e-6


def _similarity(a, b):
    from anatomic_hand.backend.geometry import similarity

    return similarity(a, b)


@pytest.fixture(scope="module")
def subject_warp(ref):
    shape = synth.population(ref, 1, 10)[0]
    fp = ref.feature_points_on(shape.vertices)
    n, up = warp.photo_axes(ref, fp)
    doc = warp.synthetic_photo(fp, n, up)
    return shape, n, warp.from_photo(warp.parse_points(doc)), doc


def test_a_synthetic_photograph_is_recovered(ref, subject_warp):
    shape, n, res, _ = subject_warp
    hand = hand_vertices(ref)
    w = res.reference.skin_vertices
    R, t = geometry.similarity(w[hand], shape.vertices[hand], scale=False)[1:]
    d = (w @ R.T + t) - shape.vertices
    in_plane = np.linalg.norm(d - np.outer(d @ n, n), axis=1)[hand]
    before = ref.skin_vertices
    R0, t0 = geometry.similarity(before[hand], shape.vertices[hand], scale=False)[1:]
    d0 = (before @ R0.T + t0) - shape.vertices
    assert in_plane.mean() <= 1.5                                      # the hand the photo shows
    assert in_plane.mean() < 0.5 * np.linalg.norm(d0 - np.outer(d0 @ n, n), axis=1)[hand].mean()


def test_the_warped_hand_keeps_its_integrity(ref, subject_warp):
    _, _, res, _ = subject_warp
    w = res.reference
    assert warp.inverted_faces(ref.skin_vertices, w.skin_vertices, ref.skin_faces) == 0
    assert warp.inverted_faces(ref.low_vertices, w.low_vertices, ref.low_faces) == 0
    for name, (v, _) in w.bones.items():
        inside = geometry.points_inside(v[::4], w.skin_vertices, w.skin_faces)
        assert inside.mean() > 0.99, name
    assert np.abs(w.high_from_low(w.low_vertices) - w.skin_vertices).max() < 1e-6     # embedding redone
    # the skeleton is still a skeleton: unit frames with the shafts along their axes
    skel = w.skeleton
    assert np.allclose(skel.frames @ np.transpose(skel.frames, (0, 2, 1)), np.eye(3), atol=1e-9)
    from anatomic_hand.backend import rig

    for b in range(skel.n_bones):
        rig.bone_axis_map(skel, b)


def test_the_warped_hand_poses_and_animates(ref, subject_warp, tmp_path):
    _, _, res, doc = subject_warp
    (tmp_path / "points.json").write_text(json.dumps(doc))
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "warp", str(tmp_path / "points.json"), "--out",
                        str(tmp_path / "me")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    from anatomic_hand.backend.reference_files import read_reference

    me, grids = read_reference(tmp_path / "me")
    assert len(grids) == 9 and np.allclose(me.skin_vertices, res.reference.skin_vertices, atol=1e-3)
    skel = me.skeleton
    angles = np.zeros(skel.n_dofs)
    angles[skel.dof("middle2", "flexion")] = np.radians(90)
    posed = skinning.pose_vertices(kinematics.forward(skel, kinematics.Pose.rest(skel).with_(angles=angles)),
                                   me.binding, me.skin_vertices)
    assert np.isfinite(posed).all()
    keys = {"fps": 24, "keys": [{"frame": 1, "muscles": {"flexor_digitorum_profundus_index": 0.0,
                                                         "adductor_pollicis": 0.0}},
                                {"frame": 8, "muscles": {"flexor_digitorum_profundus_index": 1.0,
                                                         "adductor_pollicis": 1.0}}]}
    (tmp_path / "keys.json").write_text(json.dumps(keys))
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "animate", str(tmp_path / "keys.json"), "--out",
                        str(tmp_path / "anim"), "--reference", str(tmp_path / "me")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rep = json.loads((tmp_path / "anim" / "report.json").read_text())
    assert rep["max_range_violation_deg"] == 0 and rep["max_inverted_triangles"] == 0


def test_a_left_hand_photo_is_recognised(ref, subject_warp):
    _, _, _, doc = subject_warp
    w = doc["image_size"][0]
    left = {**doc, "points": {k: [w - x, y] for k, (x, y) in doc["points"].items()}}   # the mirror image
    res = warp.from_photo(warp.parse_points(left))
    assert res.report["side"] == "left" and res.reference.side == "left"
    with pytest.raises(AnatomicHandError, match="--side left"):
        warp.from_photo(warp.parse_points(left), side="right")


def test_contradicting_and_missing_points_are_reported(subject_warp):
    _, _, _, doc = subject_warp
    bad = json.loads(json.dumps(doc))
    bad["points"]["tip3"], bad["points"]["dip3"] = doc["points"]["dip3"], doc["points"]["tip3"]
    with pytest.raises(AnatomicHandError, match="tip3 is nearer the wrist than dip3"):
        warp.from_photo(warp.parse_points(bad))
    off = json.loads(json.dumps(doc))
    x, y = off["points"]["pip4"]
    off["points"]["pip4"] = [x + 160.0, y]                                   # 40 mm off, beside the finger
    with pytest.raises(AnatomicHandError, match="pip4 lies"):
        warp.from_photo(warp.parse_points(off))
    # a click on the wrong finger, in the wrong gap, a swapped pair: named as such
    p = doc["points"]
    for changes, message in (({"dip3": p["dip4"]}, "dip3 lies on the ring finger"),
                             ({"web34": p["web45"]}, "web34 lies between the ring finger and the little finger"),
                             ({"pip2": p["pip3"], "pip3": p["pip2"]}, "pip2 and pip3 look swapped")):
        bad = json.loads(json.dumps(doc))
        bad["points"].update(changes)
        with pytest.raises(AnatomicHandError, match=message):
            warp.from_photo(warp.parse_points(bad))
    few = {**doc, "points": dict(list(doc["points"].items())[:15])}
    with pytest.raises(AnatomicHandError, match="at least 16"):
        warp.parse_points(few)
    sixteen = {**doc, "points": dict(list(doc["points"].items())[:16])}
    assert warp.from_photo(warp.parse_points(sixteen)).report["points_used"].__len__() == 16


def test_smoothing_relaxes_noisy_clicks(subject_warp):
    _, _, _, doc = subject_warp
    rng = np.random.default_rng(2)
    noisy = {**doc, "points": {k: (np.array(p) + rng.normal(0, 4.0, 2)).tolist() for k, p in doc["points"].items()}}
    exact = warp.from_photo(warp.parse_points(noisy))
    smooth = warp.from_photo(warp.parse_points(noisy), smoothing=50.0)
    assert exact.report["control_point_error_mm"] < 1e-6 < smooth.report["control_point_error_mm"]
    # the smoothed warp of noisy clicks lies nearer the warp of the clean clicks than the exact one does
    clean = warp.from_photo(warp.parse_points(doc)).reference.skin_vertices

    def off(res):
        return float(np.linalg.norm(res.reference.skin_vertices - clean, axis=1).mean())

    assert off(smooth) < off(exact)


def test_a_photo_of_a_flat_hand_with_the_palm_plane(ref):
    """A photograph taken along the palm's normal (a hand lying flat), warped with ``plane="palm"``."""
    shape = synth.population(ref, 1, 11)[0]
    fp = ref.feature_points_on(shape.vertices)
    n = -warp.volar_direction(ref)
    _, up = warp.photo_axes(ref, fp)
    res = warp.from_photo(warp.parse_points(warp.synthetic_photo(fp, n, up)), plane="palm")
    hand = hand_vertices(ref)
    w = res.reference.skin_vertices
    R, t = geometry.similarity(w[hand], shape.vertices[hand], scale=False)[1:]
    d = (w @ R.T + t) - shape.vertices
    assert np.linalg.norm(d - np.outer(d @ n, n), axis=1)[hand].mean() <= 1.5
