"""Rig an artist's own hand mesh without landmarks (issue 20): the shared MakeHuman hand and a synthetic person
of the reference family, as fists, spread, clawed, cut at the wrist (capped and open), turned, mirrored and
coarse: every joint centre inside the skin, each fingertip bone in its own digit, the joints where the
truth has them; weights that keep fingers apart, any scale, a loose ring, and clear refusals of non-hands.
The whole family, with its table, is tools/eval_rigging.py; here a representative subset."""
import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import shapes
from anatomic_hand.backend import geometry, hand_features, io, kinematics, naming, rigging, skinning
from anatomic_hand.backend.anatomy.tables import INIT_LANDMARKS
from shapes import MAKEHUMAN_JOINTS, torus
from anatomic_hand.backend.errors import MeshError


@pytest.fixture(scope="module")
def rigged(makehuman, makehuman_fit):
    v, f, *_ = makehuman
    return rigging.rig_mesh(v, f, fitted=makehuman_fit)


def test_joint_centres_inside_and_near_the_artists(makehuman, rigged):
    v, f, names, heads, _ = makehuman
    skel = rigged.skeleton
    assert rigged.side == "right"
    hand = [b for b in range(skel.n_bones) if skel.base_names[b] not in ("humerus",)]   # the elbow sits on the cut
    assert geometry.points_inside(skel.heads[hand], v, f).all()
    mh = dict(zip(names, heads))
    err = [np.linalg.norm(skel.heads[skel.bone(ours)] - mh[theirs]) for ours, theirs in MAKEHUMAN_JOINTS.items()]
    # issue 8: within 5 mm of the artist's placement on average (4.7 mm measured)
    assert np.mean(err) <= 5.0, np.round(err, 1)


def test_bent_fingers_are_rigged_where_the_joints_are(ref):
    """A synthetic person with every finger half curled (reference topology, so the true joints are known)."""
    from anatomic_hand.backend import controls, synth

    skel = ref.skeleton
    person = synth.make_subject(ref, np.random.default_rng(5), pose="rest")
    bent = synth.repose(ref, person, controls.finger_angles(skel, {d: 0.5 for d in naming.DIGITS}, 0.2))
    rigged = rigging.rig_mesh(bent.posed_vertices, bent.faces, side="right")     # (finding the side: the left
    err = [np.linalg.norm(rigged.skeleton.heads[b] - bent.joints[k])               # hand below)
           for k, b in ref.joint_bones().items() if k != "elbow"]
    assert np.mean(err) < 2.0
    # rigged again unchanged (Blender's Adjust Last Operation, a second Rig Selected): the same rig at once, a
    # copy of its own; anything changed, a vertex moved by a micrometre or another side, is fitted anew
    logged = []
    again = rigging.rig_mesh(bent.posed_vertices, bent.faces, side="right", log=logged.append)
    assert logged == ["the same mesh, landmarks and side as a rig a moment ago: its result is taken again"]
    assert again is not rigged and again.skeleton is not rigged.skeleton
    assert np.array_equal(again.skeleton.heads, rigged.skeleton.heads)
    assert (again.weights != rigged.weights).nnz == 0 and again.report == rigged.report
    moved = bent.posed_vertices.copy()
    moved[0, 0] += 1e-3
    key = rigging._rig_key(bent.posed_vertices, bent.faces, None, "right")
    assert rigging._rig_key(moved, bent.faces, None, "right") != key
    assert rigging._rig_key(bent.posed_vertices, bent.faces, None, "auto") != key
    assert rigging._rig_key(bent.posed_vertices, bent.faces, {"tip2": [0.0, 0.0, 0.0]}, "right") != key


def test_curling_a_finger_leaves_the_others_and_every_vertex_is_weighted(makehuman, rigged):
    v, f, *_ = makehuman
    skel, W = rigged.skeleton, rigged.weights
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    binding = skinning.bind(skel, v, W)
    dominant = np.asarray(W.argmax(axis=1)).ravel()
    digit = np.array([naming.digit_of(skel.base_names[b]) or 0 for b in dominant])
    is_phalanx = np.array([skel.base_names[b].startswith(("proximal", "middle", "distal")) for b in dominant])
    for d in naming.DIGITS:
        angles = np.zeros(skel.n_dofs)
        joints = (naming.proximal(d), naming.distal(d)) if d == 1 else (naming.proximal(d), naming.middle(d),
                                                                         naming.distal(d))
        for b in joints:
            k = skel.dof(b, "flexion")
            angles[k] = np.clip(np.radians(90), skel.dof_min[k], skel.dof_max[k])
        posed = skinning.pose_vertices(kinematics.forward(skel, kinematics.Pose.rest(skel).with_(angles=angles)),
                                       binding, v)
        moved = np.linalg.norm(posed - v, axis=1)
        others = is_phalanx & (digit != d) & (digit > 0)
        assert moved[others].max() <= 0.5, (d, moved[others].max())
        assert moved[digit == d].max() > 10.0


def test_any_scale_and_the_mesh_units_in_the_files(makehuman, rigged, tmp_path):
    v, f, *_ = makehuman
    assert [rigging.auto_scale(v * s) for s in (0.01, 1.0, 100.0)] == [100.0, 1.0, 0.01]
    io.write_ply(tmp_path / "big.ply", v * 100, f)
    # the landmarks in the file's units too (finding them is the fixture's part)
    given = {k: np.asarray(rigged.landmarks[k], float) for k in INIT_LANDMARKS}
    io.write_json(tmp_path / "big.json", {"units": "mm",
                                          "landmarks": {k: (100 * p).tolist() for k, p in given.items()}})
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "rig", str(tmp_path / "big.ply"), "--out",
                        str(tmp_path / "big"), "--landmarks", str(tmp_path / "big.json"), "--side", "right"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "big" / "skeleton.json").read_text())
    # the same fit as in millimetres from the same landmarks (a fit from other starts, the fixture's from the
    # geometry, may settle a digit in a basin a millimetre away: not what this test is about)
    same = rigging.fit_skeleton(v, f, landmarks=given, side="right").skeleton
    for bone in ("proximal3", "distal1", "metacarpal5"):
        head = np.array(doc["bones"][naming.full_name(bone, "right")]["head"])
        assert np.linalg.norm(head - 100 * same.heads[same.bone(bone)]) < 100 * 0.01, bone
    W, bones = io.read_weights(tmp_path / "big" / "weights.npz")
    assert W.shape[0] == len(v) and bones == list(rigged.skeleton.names)


def test_a_left_hand_is_found_and_a_loose_ring_follows_its_finger(makehuman, rigged):
    """One fit for both (a fit takes minutes): the MakeHuman hand mirrored into a left hand, wearing a ring
    (a loose shell) on its ring finger."""
    v, f, *_ = makehuman
    mirror = np.array([-1.0, 1.0, 1.0])
    skel = rigged.skeleton
    b = skel.bone("proximal4")
    centre = 0.5 * (skel.heads[b] + skel.tails[b]) * mirror
    rv, rf = torus(centre, (skel.tails[b] - skel.heads[b]) * mirror, 11.0, 1.5)
    ringed = rigging.rig_mesh(np.concatenate([v * mirror, rv]), np.concatenate([f[:, ::-1], rf + len(v)]))
    assert ringed.side == "left" and ringed.skeleton.names[0].endswith(".L")
    W = ringed.weights.tocsr()[len(v):]
    assert np.asarray(W.sum(axis=1)).ravel().min() > 0.999
    ring_bones = {naming.split_name(ringed.skeleton.names[k])[0] for k in np.asarray(W.argmax(axis=1)).ravel()}
    assert ring_bones <= {"proximal4", "metacarpal4", "middle4"}, ring_bones


@pytest.mark.parametrize("shape", ["cube", "sphere"])
def test_non_hands_are_refused_with_the_reason(shape, tmp_path):
    import trimesh

    m = trimesh.creation.box((300.0, 300.0, 300.0)) if shape == "cube" else trimesh.creation.icosphere(4, 150.0)
    with pytest.raises(MeshError, match="hand"):
        rigging.find_landmarks(np.asarray(m.vertices), np.asarray(m.faces))
    io.write_ply(tmp_path / "x.ply", m.vertices, m.faces)
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "rig", str(tmp_path / "x.ply"), "--out",
                        str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and "hand" in r.stderr and "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_the_wrong_side_is_refused_where_the_shape_is_sure(makehuman, tmp_path):
    """A right hand rigged as a left one is refused, as a fit refuses a scan of the other side: the MakeHuman
    hand's fingers curl like a right hand's (68% sure), and nothing is written."""
    v, f, *_ = makehuman
    with pytest.raises(MeshError, match="looks like a right hand, not a left one .* side right or auto"):
        rigging.rig_mesh(v, f, side="left")
    io.write_ply(tmp_path / "mh.ply", v, f)
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "rig", str(tmp_path / "mh.ply"), "--side", "left",
                        "--out", str(tmp_path / "o")], capture_output=True, text=True)
    assert r.returncode == 2 and "looks like a right hand" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()


def test_straight_fingers_of_other_proportions_name_no_side_they_do_not_show(ref):
    """Straight fingers say nothing about the side, whatever the hand's proportions: right hands of survey
    people (ANSUR II's distribution, reference topology) at rest are never read as surely left (before the
    curl was taken over chords, the seventh of these read "left, 66% sure" and was refused when rigged as
    the right hand it is), and rigged as a right hand it is."""
    from anatomic_hand.backend import population

    props = rigging.reference_proportions("right")
    people = population.subjects(ref, 8, 2112)
    for person in people:
        v = person.shape.vertices
        found = hand_features.find_digits(v, ref.skin_faces)
        centre = hand_features.wrist_at(found, hand_features.wrist_level(found, props), props)[0]
        side, sure = hand_features.side_from_shape(found, centre)
        assert side == "right" or sure < rigging.SIDE_SURE, (person.person.values, side, sure)
    fit = rigging.fit_skeleton(people[6].shape.vertices, ref.skin_faces, side="right")
    assert fit.side == "right"


def test_a_fit_that_lies_poorly_on_the_mesh_is_fitted_again_from_another_wrist_level(ref, makehuman):
    """The MakeHuman hand spread, from a start at a wrist level 0.8 palm lengths distal of the estimate (as a
    hand proportioned far from the reference would mislead the estimate): the fit ends in a wrong basin, under
    RETRY_MATCH on the mesh (51%); fitted again from the best-placed wrist levels, up to RETRY_LEVELS of them,
    it lies on the mesh (the survey-proportioned reference of docs/survey_reference.patch needs both: its
    best-placed start alone ends at 73%)."""
    from conftest import MAKEHUMAN
    from anatomic_hand.backend.registration.correspond import ScanIndex

    hand = shapes.makehuman_hand(MAKEHUMAN, "spread")
    keep, fk = rigging.largest_component(hand.vertices, hand.faces)
    v = hand.vertices[keep]
    index = ScanIndex.build(v, fk)
    found, starts, *_ = rigging._geometry_starts(v, fk, index, ("right",), None)
    props = rigging.reference_proportions("right")
    level = hand_features.wrist_level(found, props) + 0.8 * hand_features.palm_length(found, props)
    far = rigging.start_landmarks(ref, found, props, level)
    bad = rigging._Start(0.0, "right", far, starts[0].terms, others=(starts[0], *starts[0].others))
    first = rigging._articulated_fit(ref, index, fk, bad, rigging.GEOMETRY_DIGIT_STARTS)
    assert first.match < rigging.RETRY_MATCH
    res, fitted = rigging._fitted_again(index, fk, bad, first, rigging.GEOMETRY_DIGIT_STARTS, None)
    assert 2 <= fitted <= 1 + rigging.RETRY_LEVELS and res.match >= rigging.RETRY_MATCH


def test_a_rod_is_no_hand_and_says_how_many_digits_it_found():
    v, f = shapes.rod(200.0, 8.0)
    assert geometry.mesh_topology_report(v, f)["watertight"]
    with pytest.raises(MeshError, match="found 2 digit-like extremities .* a hand has 5 digits"):
        rigging.fit_skeleton(v, f)


# --- The family, found without a fit (fast: the geometry alone) -----------------------------------------------
def _family_without_fits(ref, makehuman_folder):
    mh = lambda pose: shapes.makehuman_hand(makehuman_folder, pose)  # noqa: E731
    rf = lambda pose: shapes.reference_hand(ref, pose)               # noqa: E731
    out = []
    for pose in shapes.FAMILY_POSES:
        out += [rf(pose), mh(pose)]
    out += [shapes.cut_at_wrist(mh("fist"), capped=True), shapes.cut_at_wrist(mh("claw"), capped=False),
            shapes.cut_at_wrist(rf("spread"), capped=True), shapes.cut_at_wrist(rf("claw"), capped=False),
            shapes.turned(shapes.mirrored(mh("fist")), seed=1), shapes.turned(shapes.mirrored(rf("claw")), seed=2),
            shapes.with_loose_shells(mh("spread")), shapes.coarse(shapes.cut_at_wrist(mh("spread"), capped=True)),
            shapes.cut_at_wrist(mh("spread"), capped=True, proximal_mm=-25.0)]
    return out


def test_every_digit_is_found_and_named_in_every_pose_cut_and_orientation(ref, makehuman):
    """Geodesic extremities find the five digits of fists, claws, spread hands, cut or not, turned, mirrored,
    wearing loose shells, coarse (1,000 vertices) or cut across the palm; the thumb, the order of the fingers,
    the wrist end and (for curled fingers) the side come out right."""
    from conftest import MAKEHUMAN

    props = rigging.reference_proportions("right")
    for hand in _family_without_fits(ref, MAKEHUMAN):
        found = hand_features.find_digits(hand.vertices, hand.faces)
        truth = hand.digit[found.keep]
        assert [int(truth[found.digits[d].tip_vertex]) for d in naming.DIGITS] == list(naming.DIGITS), hand.name
        # the reference's skin ends in a flat cap above the elbow, the MakeHuman hand's is open at the elbow
        cut = ", cut " in hand.name
        open_end = "(open)" in hand.name or ("makehuman" in hand.name and not cut)
        assert found.end == ("open cut" if open_end else "flat cap"), (hand.name, found.end)
        centre, radial, ulnar = hand_features.wrist_at(found, hand_features.wrist_level(found, props), props)
        if "across the palm" not in hand.name:
            assert np.linalg.norm(centre - hand.joints["_wrist"]) < 20.0, hand.name
        side, sure = hand_features.side_from_shape(found, centre)
        if any(p in hand.name for p in ("fist", "claw")):
            assert side == hand.side and sure == 1.0, (hand.name, side, sure)


# --- The family, rigged without landmarks (a fit each: share them) ---------------------------------------------
FAMILY_FITS = {
    "reference fist": lambda ref, mh: shapes.reference_hand(ref, "fist"),
    "reference claw, cut open, turned": lambda ref, mh: shapes.turned(
        shapes.cut_at_wrist(shapes.reference_hand(ref, "claw"), capped=False), seed=7),
    "makehuman fist, cut capped": lambda ref, mh: shapes.cut_at_wrist(shapes.makehuman_hand(mh, "fist"), capped=True),
    "makehuman claw, mirrored, turned": lambda ref, mh: shapes.turned(shapes.mirrored(
        shapes.makehuman_hand(mh, "claw")), seed=8),
    "makehuman spread, cut open, coarse": lambda ref, mh: shapes.coarse(
        shapes.cut_at_wrist(shapes.makehuman_hand(mh, "spread"), capped=False)),
}


@pytest.fixture(scope="module")
def family_fit(ref, makehuman):
    """``name -> (hand, SkeletonFit)``, each fitted once for the module."""
    from conftest import MAKEHUMAN

    done = {}

    def get(name):
        if name not in done:
            hand = FAMILY_FITS[name](ref, MAKEHUMAN)
            done[name] = hand, rigging.fit_skeleton(hand.vertices, hand.faces)
        return done[name]

    return get


@pytest.mark.parametrize("name", list(FAMILY_FITS))
def test_fists_claws_and_cut_hands_are_rigged_inside_with_each_fingertip_in_its_digit(family_fit, name):
    from scipy.spatial import cKDTree

    hand, fitted = family_fit(name)
    skel = fitted.skeleton
    assert fitted.side == hand.side and fitted.report["fit_warnings"] == []
    # each lay on the mesh from its best-placed wrist level: no second fit (RETRY_MATCH)
    assert fitted.report["wrist_levels_fitted"] == 1 and fitted.report["hand_match_fraction"] >= rigging.RETRY_MATCH
    assert fitted.report["hand_match_fraction"] >= rigging.MIN_MATCH
    joints = [b for b, base in enumerate(skel.base_names)
              if skel.deform[b] and naming.collection_of(base) != "Arm" and base != naming.WRIST]
    assert geometry.points_inside(skel.heads[joints], *hand.closed).all()
    on = np.flatnonzero(hand.digit > 0)
    tree = cKDTree(hand.vertices[on])
    for d in naming.DIGITS:
        assert hand.digit[on[tree.query(skel.tails[skel.bone(naming.distal(d))])[1]]] == d, (name, d)
    err = [np.linalg.norm(skel.heads[skel.bone(k)] - p) for k, p in hand.joints.items() if not k.startswith("_")]
    # the reference family's joints are the truth (0.4-0.6 mm measured, tools/eval_rigging.py); the MakeHuman
    # hand's are the artist's placement (3.3-4.9 mm)
    assert np.mean(err) < (2.0 if name.startswith("reference") else 6.0), (name, np.round(err, 1))


def test_a_fingertip_bone_in_the_wrong_digit_is_reported(makehuman, makehuman_fit):
    """A bad rig is never silent: the report names fingertip bones outside their digit (here the index's and
    the middle finger's distal bones swapped by hand)."""
    v, f, *_ = makehuman
    keep, fk = rigging.largest_component(v, f)
    found = hand_features.find_digits(v[keep], fk)
    skel = makehuman_fit.skeleton
    assert rigging.distal_bones_off(skel, found) == []
    b2, b3 = skel.bone(naming.distal(2)), skel.bone(naming.distal(3))
    tails = skel.tails.copy()
    tails[[b2, b3]] = tails[[b3, b2]]
    off = rigging.distal_bones_off(dataclasses.replace(skel, tails=tails), found)
    assert off == [skel.names[b2], skel.names[b3]]
    warnings = rigging.fit_warnings({"hand_match_fraction": 0.4, "joints_outside_skin": ["proximal2.R"],
                                     "distal_bones_off_their_digit": off})
    assert len(warnings) == 3 and "40%" in warnings[0] and "distal2" in warnings[2]


def test_persistence_of_the_maxima_of_a_path():
    """0-dimensional persistence on a path graph with two peaks (5 and 3) and a saddle (1) between them."""
    import scipy.sparse as sp

    values = np.array([0.0, 5.0, 1.0, 3.0, 0.0])
    g = sp.diags([np.ones(4), np.ones(4)], [-1, 1]).tocsr()
    found = hand_features.persistent_maxima(values, g)
    assert [(e.vertex, e.persistence, e.saddle) for e in found] == [(1, np.inf, 1), (3, 2.0, 2)]


def test_a_cut_skin_is_closed_for_the_inside_test_and_split_seams_are_welded(makehuman):
    v, f, *_ = makehuman
    cv, cf = hand_features.closed_skin(v, f)
    assert geometry.mesh_topology_report(cv, cf)["watertight"] and len(cv) == len(v) + 1
    # the same mesh with every face's vertices copied (a mesh split at every seam) is still one skin
    split_v, split_f = v[f.ravel()], np.arange(3 * len(f)).reshape(-1, 3)
    keep, fk = hand_features.skin_part(split_v, split_f)
    assert len(fk) == len(f)
    found = hand_features.find_digits(split_v, split_f)
    assert found.end == "open cut" and len(hand_features.boundary_loops(hand_features.welded_faces(
        split_v[found.keep], fk))) == 1
    assert geometry.mesh_topology_report(*hand_features.closed_skin(split_v, split_f))["watertight"]
