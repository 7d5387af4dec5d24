"""Registration on synthetic scans with ground truth (rest-pose subjects and one in a random pose; `make eval`
measures 20 random poses)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import geometry, synth
from anatomic_hand.backend.registration import fit
from anatomic_hand.backend.geometry import similarity
from anatomic_hand.backend.registration.init import initial_pose
from anatomic_hand.backend.rotations import rotvec_to_matrix


def test_similarity_is_exact(rng):
    src = rng.normal(size=(5, 3)) * 40
    R = rotvec_to_matrix(rng.normal(size=3))
    dst = 1.1 * src @ R.T + [3, -4, 5]
    s, R2, t = similarity(src, dst)
    assert np.isclose(s, 1.1) and np.allclose(R2, R) and np.allclose(t, [3, -4, 5])


def test_landmark_initialisation_places_the_hand(ref, rng):
    subject = synth.make_subject(ref, rng, pose="rest")
    pose, _ = initial_pose(ref, {k: subject.landmarks[k] for k in ("wrist_radial", "wrist_ulnar", "tip3")})
    from anatomic_hand.backend import kinematics as K

    heads = K.forward(ref.skeleton, pose).heads
    assert np.linalg.norm(heads[0] - subject.joints["wrist"]) < 10.0


def test_synthetic_scan_is_a_new_triangulation(ref):
    rng = np.random.default_rng(5)
    subject = synth.make_subject(ref, rng, pose="random")
    scan = synth.simulate_scan(ref, subject, rng, holes=True)
    assert len(scan.vertices) != len(ref.skin_vertices) and len(scan.vertices) > 15000
    assert set(scan.landmarks) >= {"wrist_radial", "wrist_ulnar", "tip3"}
    truth = synth.truth_dict(ref, subject)
    assert len(truth["landmarks"]) == 22 and "elbow" in truth["joints"] and "pip3" in truth["joints"]
    # all landmarks and joints stay within the joint ranges: angles inside
    skel = ref.skeleton
    assert np.all(subject.pose.angles >= skel.dof_min) and np.all(subject.pose.angles <= skel.dof_max)


@pytest.fixture(scope="module")
def rest_fit(ref):
    rng = np.random.default_rng(3)
    subject = synth.make_subject(ref, rng, pose="rest")
    scan = synth.simulate_scan(ref, subject, rng, holes=True, noise_mm=0.2)
    return subject, fit(ref, scan.vertices, scan.faces, scan.landmarks)


def test_fit_of_a_rest_pose_scan(ref, rest_fit):
    subject, res = rest_fit
    lm = np.mean([np.linalg.norm(res.landmarks[k] - subject.landmarks[k]) for k in subject.landmarks])
    jt = np.mean([np.linalg.norm(res.joints[k] - subject.joints[k]) for k in subject.joints])
    _, d, _, _ = geometry.MeshQuery(subject.posed_vertices, subject.faces).closest(res.registered)
    assert lm <= 2.0 and jt <= 2.0
    assert np.median(d) <= 0.15
    assert res.report["stages"]["elastic"]["flipped_faces"] == 0
    skel = ref.skeleton
    assert np.all(res.pose.angles >= skel.dof_min - 1e-12) and np.all(res.pose.angles <= skel.dof_max + 1e-12)
    # the fit went on from the side check's palm probe: its report starts with the probe's short first group
    # (one refresh of at most ten evaluations a level), then the arm's search
    levels = res.report["stages"]["articulated"]["levels"]
    first = [lv for lv in levels[:3] if lv["group"] == "hand"]
    assert len(first) == 3 and all(lv["evaluations"] <= 10 for lv in first) and levels[3]["group"] == "arm"


def test_random_poses_keep_fingers_apart(ref):
    """The sampler never returns a pose whose fingers pass into each other; the rest pose is clear."""
    from anatomic_hand.backend import kinematics

    skel = ref.skeleton
    assert not synth.fingers_interpenetrate(ref, kinematics.Pose.rest(skel))
    crossed = np.zeros(skel.n_dofs)        # index and middle spread toward each other, through each other
    crossed[skel.dof("proximal2", "ulnar_deviation")] = np.radians(25)
    crossed[skel.dof("proximal3", "ulnar_deviation")] = np.radians(-25)
    assert synth.fingers_interpenetrate(ref, kinematics.Pose.rest(skel).with_(angles=crossed))
    rng = np.random.default_rng(0)
    for _ in range(5):
        angles = synth.sample_hand_pose(ref, rng)
        assert not synth.fingers_interpenetrate(ref, kinematics.Pose.rest(skel).with_(angles=angles))


def test_random_wrists_stay_in_the_wrists_range(ref):
    """The hand's and the forearm's wrist angles add up to the anatomical wrist angle, which stays inside the
    wrist's range (the central 60% of it); each part alone stays inside its own range too."""
    from anatomic_hand.backend import kinematics

    skel = ref.skeleton
    rng = np.random.default_rng(1)
    for _ in range(200):
        angles = synth.sample_pose(skel, rng)
        for hand_bone, dof, arm_bone, arm_dof in synth.WRIST_SPLIT:
            i, j = skel.dof(hand_bone, dof), skel.dof(arm_bone, arm_dof)
            lo, hi = skel.dof_min[i], skel.dof_max[i]
            mid, half = 0.5 * (lo + hi), 0.3 * (hi - lo)
            assert mid - half - 1e-9 <= angles[i] + angles[j] <= mid + half + 1e-9
            assert lo <= angles[i] <= hi and skel.dof_min[j] <= angles[j] <= skel.dof_max[j]
    # the sum is the wrist's rotation between the hand and the forearm
    angles = np.zeros(skel.n_dofs)
    angles[skel.dof("metacarpal3", "flexion")] = angles[skel.dof("radius", "flexion")] = np.radians(20)
    st = kinematics.forward(skel, kinematics.Pose.rest(skel).with_(angles=angles))
    rest = kinematics.forward(skel, kinematics.Pose.rest(skel))
    h, r = skel.bone("metacarpal3"), skel.bone("radius")
    rel = (st.frames[r].T @ st.frames[h]) @ (rest.frames[r].T @ rest.frames[h]).T
    assert np.degrees(np.arccos(np.clip((np.trace(rel) - 1) / 2, -1, 1))) == pytest.approx(40.0, abs=0.5)


def test_fit_of_a_random_pose_scan(ref):
    """A curled, spread, turned hand with a cut forearm: joints and landmarks within `make eval`'s range."""
    rng = np.random.default_rng(2)
    subject = synth.make_subject(ref, rng, pose="random")
    scan = synth.simulate_scan(ref, subject, rng, holes=True, noise_mm=0.2)
    res = fit(ref, scan.vertices, scan.faces, scan.landmarks)
    seen = [k for k in subject.joints if k != "elbow" or scan.has_elbow]
    jt = np.mean([np.linalg.norm(res.joints[k] - subject.joints[k]) for k in seen])
    lm = np.mean([np.linalg.norm(res.landmarks[k] - subject.landmarks[k]) for k in subject.landmarks
                  if k != "elbow_pit" or scan.has_elbow])
    assert jt <= 2.5 and lm <= 2.5, (jt, lm)


def test_pose_normalisation_centres_and_keeps_shape(ref, rest_fit):
    subject, res = rest_fit
    assert np.allclose(res.normalised.mean(axis=0), 0, atol=1e-9)
    # a rest-pose subject normalised equals its own rest shape up to placement
    a = res.normalised
    b = subject.rest_vertices * subject.pose.global_scale
    s, _, _ = similarity(a, b)
    assert abs(s - 1) < 0.05


def test_fit_command_rejects_bad_input(tmp_path, ref):
    empty = tmp_path / "empty.ply"
    empty.write_text("ply\nformat ascii 1.0\nelement vertex 0\nelement face 0\n"
                     "property list uchar int vertex_indices\nend_header\n")
    lm = tmp_path / "lm.json"
    lm.write_text(json.dumps({"units": "mm", "landmarks": {"tip3": [0, 0, 0]}}))
    out = tmp_path / "fit"
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "fit", str(empty), "--landmarks", str(lm),
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "Traceback" not in r.stderr and not out.exists()
    from anatomic_hand.backend import io

    io.write_ply(tmp_path / "hand.ply", ref.skin_vertices, ref.skin_faces)
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "fit", str(tmp_path / "hand.ply"), "--landmarks",
                        str(lm), "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 2 and "wrist_radial" in r.stderr and not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".fit")]


def _fit_cli(*args):
    return subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "fit", *map(str, args)], capture_output=True,
                          text=True)


def test_makehuman_fit_lands_on_its_landmarks(makehuman, tmp_path):
    from conftest import MAKEHUMAN

    out = tmp_path / "mh"
    r = _fit_cli(MAKEHUMAN / "right_hand_mm.ply", "--landmarks", MAKEHUMAN / "right_hand_landmarks.json", "--out", out)
    assert r.returncode == 0, r.stderr
    ours = json.loads((out / "landmarks.json").read_text())["landmarks"]
    given = json.loads((MAKEHUMAN / "right_hand_landmarks.json").read_text())["landmarks"]
    err = [np.linalg.norm(np.subtract(ours[k], v)) for k, v in given.items()]
    assert np.mean(err) <= 5.0


def test_left_hand_given_as_right_and_non_hands(makehuman, tmp_path):
    from anatomic_hand.backend import io
    from conftest import MAKEHUMAN

    v, f, *_ = makehuman
    given = json.loads((MAKEHUMAN / "right_hand_landmarks.json").read_text())["landmarks"]
    io.write_ply(tmp_path / "left.ply", v * [-1, 1, 1], f[:, ::-1])
    (tmp_path / "left.json").write_text(json.dumps(
        {"units": "mm", "landmarks": {k: (np.array(p) * [-1, 1, 1]).tolist() for k, p in given.items()}}))
    r = _fit_cli(tmp_path / "left.ply", "--landmarks", tmp_path / "left.json", "--out", tmp_path / "o1", "--side",
                 "right")
    assert r.returncode == 2 and "pass --side left" in r.stderr and not (tmp_path / "o1").exists()
    # without --side the side the scan shows is fitted, and said
    r = _fit_cli(tmp_path / "left.ply", "--landmarks", tmp_path / "left.json", "--out", tmp_path / "o1",
                 "--no-elastic")
    assert r.returncode == 0 and "shows a left hand" in r.stdout, r.stderr
    angles = json.loads((tmp_path / "o1" / "pose.json").read_text())["angles_deg"]
    fitted = json.loads((tmp_path / "o1" / "landmarks.json").read_text())["landmarks"]
    assert all(".L:" in k for k in angles)
    tips = [np.linalg.norm(np.subtract(fitted[f"tip{d}"], np.multiply(given[f"tip{d}"], [-1, 1, 1])))
            for d in range(1, 6)]
    assert np.mean(tips) < 5.0, tips
    # a sphere with landmarks on it
    import trimesh

    s = trimesh.creation.icosphere(4, radius=70.0)
    io.write_ply(tmp_path / "sphere.ply", s.vertices, s.faces)
    on = {"wrist_radial": [0, 0, 70.0], "wrist_ulnar": [0, 0, -70.0], "tip3": [0, -70.0, 0]}
    (tmp_path / "s.json").write_text(json.dumps({"units": "mm", "landmarks": on}))
    r = _fit_cli(tmp_path / "sphere.ply", "--landmarks", tmp_path / "s.json", "--out", tmp_path / "o2")
    assert r.returncode == 2 and "Traceback" not in r.stderr and not (tmp_path / "o2").exists()
    # landmarks in metres but declared as mm
    (tmp_path / "m.json").write_text(json.dumps(
        {"units": "mm", "landmarks": {k: (np.array(p) / 1000).tolist() for k, p in given.items()}}))
    r = _fit_cli(MAKEHUMAN / "right_hand_mm.ply", "--landmarks", tmp_path / "m.json", "--out", tmp_path / "o3")
    assert r.returncode == 2 and "units" in r.stderr and not (tmp_path / "o3").exists()


def test_scan_to_model_matches_pair_each_scan_point_with_its_own_vertex(ref):
    """On a scan that is the model itself, every sampled scan point finds its own vertex, and only the
    level's vertices are returned."""
    from anatomic_hand.backend.registration.correspond import ScanIndex, reverse_match

    v, f = ref.skin_vertices, ref.skin_faces
    index = ScanIndex.build(v, f)
    rows_of = np.arange(len(v))
    rows, pts, _ = reverse_match(index, v, index.normals, rows_of)
    assert len(rows) == len(index.sample) and np.array_equal(rows, index.sample) and np.allclose(pts, v[rows])
    half = np.where(v[:, 1] > np.median(v[:, 1]), np.arange(len(v)), -1)    # a level with half the vertices
    rows, _, _ = reverse_match(index, v, index.normals, half)
    assert len(rows) and np.all(v[rows, 1] > np.median(v[:, 1]))


def test_closest_points_equal_a_search_over_every_triangle(ref, rng):
    """The mesh query's pruned candidates give the exact closest surface points: the same distances as
    measuring every triangle, for points near the surface and far from it."""
    v, f = ref.skin_vertices, ref.skin_faces
    keep = f[np.all(v[f][:, :, 1] < -150.0, axis=1)]            # the fingers: a few thousand triangles
    pts = v[np.unique(keep)][::7]
    pts = pts + rng.normal(0.0, 2.0, pts.shape)
    pts = np.concatenate([pts, pts[:20] + rng.normal(0.0, 25.0, (20, 3))])
    query = geometry.MeshQuery(v, keep)
    _, d, _, _ = query.closest(pts)
    tri = v[keep]
    brute = np.array([np.linalg.norm(geometry.closest_on_triangles(np.repeat(p[None], len(tri), 0), tri[:, 0],
                                                                   tri[:, 1], tri[:, 2])[0] - p, axis=1).min()
                      for p in pts])
    assert np.allclose(d, brute, atol=1e-9)
    # with max_dist the answers within it are the same, the others a point of the mesh farther than it
    cp, d3, fid, bary = query.closest(pts, max_dist=3.0)
    near = brute <= 3.0
    assert near.sum() > 20 and (~near).sum() > 20
    assert np.allclose(d3[near], brute[near], atol=1e-9) and np.all(d3[~near] > 3.0)
    assert np.allclose(np.linalg.norm(cp - pts, axis=1), d3)
    assert np.allclose(np.einsum("ni,nij->nj", bary, tri[fid]), cp)
    # without the wider search: never nearer than the closest, and the closest for nearly every point
    _, dn, _, _ = query.closest(pts, widen=False)
    assert np.all(dn >= brute - 1e-9) and np.mean(dn - brute < 1e-9) > 0.95
    # and with max_dist too (the elastic stage's query, whose first search looks no farther than it needs):
    # the same answers within it
    _, dnm, _, _ = query.closest(pts, max_dist=3.0, widen=False)
    assert np.array_equal(dnm[dn <= 3.0], dn[dn <= 3.0]) and np.all(dnm[dn > 3.0] > 3.0)


def test_wrist_search_moves_the_hand_and_keeps_the_forearm(ref, rng):
    """The wrist's candidates with the angles in the forearm's DOFs turn the root so that the forearm stays
    where the initialisation put it, while the hand turns as far as with the angles in the hand's DOFs."""
    from anatomic_hand.backend import kinematics
    from anatomic_hand.backend.registration import articulated as A

    skel = ref.skeleton
    pose = kinematics.Pose(angles=np.zeros(skel.n_dofs), root_rotation=rng.normal(size=3),
                           root_translation=rng.normal(size=3) * 10, scales=None)
    state = A.State(pose.angles, {}, rotvec_to_matrix(pose.root_rotation), pose.root_translation, 1.0)
    dofs, cands = A._candidates(skel, "hand")
    adjust = A._keep_forearm(skel, state)
    r, h = skel.bone("radius"), skel.bone("metacarpal3")
    start = kinematics.forward(skel, state.pose(skel))
    turned = {}
    for values in cands:
        angles = state.angles.copy()
        angles[dofs] = values
        st = kinematics.forward(skel, adjust(A.State(angles, {}, state.rotation, state.translation, 1.0)).pose(skel))
        assert np.allclose(st.frames[r], start.frames[r], atol=1e-9)
        assert np.allclose(st.heads[r], start.heads[r], atol=1e-9)
        turn = np.degrees(np.arccos(np.clip((np.trace(st.frames[h] @ start.frames[h].T) - 1) / 2, -1, 1)))
        turned.setdefault(tuple(np.round(values[:2] + values[2:], 6)), []).append(turn)
    # each wrist angle pair is tried in both places, and turns the hand about as far in either
    assert all(len(t) == len(A.WRIST_SHARES) and max(t) - min(t) < 12.0 for t in turned.values())


def test_hand_area_estimates_the_scale_of_a_posed_scan(ref):
    """The square root of the scan's surface area beyond the wrist, over the reference's, estimates the scale
    of posed scans within 12% (the landmark cues, which curled fingers and a moved thumb shorten, are off by
    up to 44% on these scans), and with it among the estimates the initial scale comes nearer the truth on
    average. (The initial scale itself is capped at 1.3 times the wrist-width cue, against a misplaced
    landmark: on seed 6 of this machine's scans, a wrist 36% narrower than the scale says, the cap holds it
    at 0.835 of the truth; the fit's later levels fix the scale.)"""
    from anatomic_hand.backend.registration import init
    from anatomic_hand.backend.registration.correspond import ScanIndex

    with_area, landmarks_only, area_cue = [], [], []
    for seed in range(5, 11):
        rng = np.random.default_rng(seed)
        subject = synth.make_subject(ref, rng, pose="random")
        scan = synth.simulate_scan(ref, subject, rng, holes=True, noise_mm=0.2)
        index = ScanIndex.build(scan.vertices, scan.faces)
        g = subject.pose.global_scale
        landmarks_only.append(initial_pose(ref, scan.landmarks, scan.vertices, index.normals)[0].global_scale / g)
        with_area.append(initial_pose(ref, scan.landmarks, scan.vertices, index.normals,
                                      scan.faces)[0].global_scale / g)
        src, dst = (np.array([lm[n] for n in init.REQUIRED]) for lm in (ref.landmarks, scan.landmarks))
        mid_ref, mid_scan = 0.5 * (src[0] + src[1]), 0.5 * (dst[0] + dst[1])
        to_elbow = init.forearm_axis(scan.vertices, index.normals, mid_scan, dst[2] - mid_scan)
        ref_axis = ref.skeleton.frames[ref.skeleton.bone("radius")][1]
        area_cue.append(np.sqrt(init.hand_area(scan.vertices, scan.faces, mid_scan, to_elbow)
                                / init.hand_area(ref.skin_vertices, ref.skin_faces, mid_ref, ref_axis)) / g)
    err, err0, err_area = (np.abs(np.array(x) - 1.0) for x in (with_area, landmarks_only, area_cue))
    assert err_area.max() < 0.12, area_cue
    assert err.mean() < 0.7 * err0.mean(), (with_area, landmarks_only)


def _posed_scan_and_start(ref, rng, spread, **placement):
    """A level's test bench: the reference posed at random (the central 40% of every range) as the scan, and a
    fit state whose angles are ``spread`` radians (SD) off it, placed by ``placement`` (State's fields; the
    identity by default). Returns (skeleton, FitContext, State)."""
    from anatomic_hand.backend import kinematics, skinning
    from anatomic_hand.backend.registration import articulated as A
    from anatomic_hand.backend.registration.correspond import ScanIndex

    skel = ref.skeleton
    span = skel.dof_max - skel.dof_min
    angles = rng.uniform(skel.dof_min + 0.3 * span, skel.dof_max - 0.3 * span)
    scan = skinning.pose_vertices(kinematics.forward(skel, kinematics.Pose.rest(skel).with_(angles=angles)),
                                  ref.binding, ref.skin_vertices)
    ctx = A.FitContext(ref, ScanIndex.build(scan, ref.skin_faces), (np.zeros(0, int), np.zeros((0, 3))))
    where = {"groups": {}, "rotation": np.eye(3), "translation": np.zeros(3), "global_scale": 1.0, **placement}
    state = A.State(angles=np.clip(angles + rng.normal(0, spread, len(angles)), skel.dof_min, skel.dof_max), **where)
    return skel, ctx, state


def test_level_jacobian_matches_central_differences(ref, rng):
    """The LM's analytic Jacobian (joint columns through the per-bone sums, scale factors through the bone maps'
    derivatives, the placement's turns, shifts and global scale) agrees with central differences of the
    residuals, column by column, on every kind of level: the second pass's whole hand (wrist, digit joints,
    every scale factor, similarity), the forearm's angles (its twisted rows), the pronation (point to point),
    the elbow with the forearm's length, the palm's roll and the rigid placement; about a state with scales, a
    turn and a shift of its own, with landmark terms on the hand and the forearm."""
    from anatomic_hand.backend import naming
    from anatomic_hand.backend.registration import articulated as A
    from anatomic_hand.backend.rotations import rotvec_to_matrix

    groups = {naming.along(naming.FOREARM): 1.04, naming.across(naming.digit(3)): 0.95}
    skel, ctx, state = _posed_scan_and_start(ref, rng, 0.05, groups=groups, rotation=rotvec_to_matrix(
        [0.02, -0.03, 0.01]), translation=np.array([0.5, -0.3, 0.2]), global_scale=1.02)
    names = ["tip1", "tip2", "tip5", "wrist_radial", "wrist_ulnar"]
    ids = np.array([ref.landmark_vertices[n] for n in names])
    ctx = A.FitContext(ref, ctx.index, (ids, ctx.index.vertices[ids] + rng.normal(0, 1.0, (len(ids), 3))))
    hierarchy = {g.name: g for g in A.hierarchy()}
    arm = hierarchy["arm"].levels
    levels = {"whole": hierarchy["whole"].levels[0],
              "forearm": A.Level(dofs=arm[0].dofs, bones=arm[0].bones, max_angle=arm[0].max_angle),
              "pronation": arm[1], "elbow": arm[2], "roll": hierarchy["hand"].levels[2],
              "rigid": hierarchy["rigid"].levels[0]}
    for name, level in levels.items():
        dof_idx = [skel.dof(b, lab) for b, lab in level.dofs]
        sel = A._level_vertices(ctx, level)
        objective = A.LevelObjective(ctx, A.LevelProblem(ref, state, level, dof_idx), sel,
                                     A._correspondences(ctx, ctx.posed(state), sel, level))
        x = objective.problem.x0() + rng.normal(0, 0.02, len(objective.problem.x0()))
        J = objective.jacobian(x)
        central = np.empty_like(J)
        for c in range(len(x)):
            e = np.zeros(len(x))
            e[c] = 1e-6
            central[:, c] = (objective.residuals(x + e) - objective.residuals(x - e)) / 2e-6
        assert J.shape[1] == len(dof_idx) + len(level.scales) + A.RIGID_PARAMETERS[level.rigid], name
        # column by column, each against its own size
        err = np.abs(J - central).max(axis=0) / np.abs(central).max(axis=0)
        # (the pronation's column takes the forearm's twisted share as turning t times as far about the DOF's
        # axis, which holds when the radius's own angles are zero; with the wrist's share on them, as here,
        # the SLERP's axis tilts: 2.9e-3, harmless to the LM's steps)
        assert err.max() < (5e-3 if name == "pronation" else 1e-6), (name, err)
        if name == "forearm":
            assert len(objective.sub.forearm_idx) > 100
        if name == "whole":
            assert len(sel.mark_rows) == len(names)             # the landmark rows are in the columns
    assert len(levels["whole"].dofs) > 20 and len(levels["whole"].scales) > 10
    assert levels["pronation"].point_to_point
    assert levels["elbow"].scales and levels["roll"].rigid == "roll" and levels["rigid"].rigid == "full"


def test_stiffness_solver_answers_as_a_fresh_factorisation(ref, rng):
    """The elastic stage's solver (the first system's ordering kept for the others, assembled permuted) gives
    each system's solution as SuperLU with its own ordering does, for changing weights and stiffness."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import splu

    from anatomic_hand.backend.registration import elastic as E

    n = len(ref.skin_vertices)
    L = E.graph_laplacian(ref.skin_faces, n)
    LtL = (L.T @ L).tocsr()
    solver = E.StiffnessSolver(LtL)
    for lam in (60.0, 25.0, 25.0, 4.0):
        c = (rng.random(n) < 0.7).astype(float)
        b = rng.normal(size=(n, 3)) * 50
        want = splu((sp.diags(c) + lam * LtL).tocsc(), **E.SPD_FACTOR).solve(b)
        got = solver.solve(c, lam, b)
        assert np.abs(got - want).max() < 1e-8 * np.abs(want).max()


def test_a_step_that_would_fold_holds_the_folding_faces_not_the_whole_stage():
    """The elastic stage never turns a face over: where a step would (here a landmark pulls a vertex 2 mm across
    a column of thin triangles, 0.2 mm wide, as the skinning squeezes a flexion crease), that face's vertices and
    their neighbours hold where they were and the step is solved again at its own stiffness, so the stage
    follows the schedule to its end (the rule before redid the step stiffer and ended at 10 times the
    schedule's last stiffness here)."""
    from anatomic_hand.backend import geometry
    from anatomic_hand.backend.registration import elastic as E
    from anatomic_hand.backend.registration.correspond import ScanIndex

    k = 15
    xs = np.arange(k) * 2.0
    xs[8:] -= 1.8
    x, y = np.meshgrid(xs, np.arange(k) * 2.0)
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(k * k)])
    q = np.arange(k * k).reshape(k, k)[:-1, :-1].ravel()
    f = np.concatenate([np.column_stack([q, q + 1, q + k + 1]), np.column_stack([q, q + k + 1, q + k])])
    pulled = 7 * k + 8
    X, rep = E.elastic(v, f, ScanIndex.build(v, f), np.array([pulled]), v[[pulled]] - [2.0, 0.0, 0.0])
    assert rep["flipped_faces"] == 0
    assert (np.einsum("ij,ij->i", geometry.face_normals(X, f), geometry.face_normals(v, f)) > 0).all()
    assert [step["stiffness"] for step in rep["steps"]] == [lam for lam in E.SCHEDULE for _ in range(2)]
    assert 0.2 < v[pulled, 0] - X[pulled, 0]                  # it moves toward its landmark, short of folding


def test_levenberg_marquardt_is_least_squares_lm(ref, rng):
    """``_minimise`` (MINPACK's lmder through leastsq) ends where ``least_squares(method="lm")`` ends, with the
    same residuals and evaluations, on a finger's level with scale factors; and the objective's kept last
    evaluations come back unchanged after a caller writes into what it was given."""
    from scipy.optimize import least_squares

    from anatomic_hand.backend.registration import articulated as A

    skel, ctx, state = _posed_scan_and_start(ref, rng, 0.08)
    group = {g.name: g for g in A.hierarchy()}["finger3"]
    level = A.Level(dofs=group.levels[0].dofs + group.levels[1].dofs, scales=group.levels[1].scales,
                    bones=group.levels[1].bones)
    dof_idx = [skel.dof(b, lab) for b, lab in level.dofs]
    sel = A._level_vertices(ctx, level)
    matches = A._correspondences(ctx, ctx.posed(state), sel, level)
    objective = A.LevelObjective(ctx, A.LevelProblem(ref, state, level, dof_idx), sel, matches)
    x0 = objective.problem.x0()
    x, fun, nfev = A._minimise(objective, x0, 40)
    ref_res = least_squares(objective.residuals, x0, jac=objective.jacobian, method="lm", max_nfev=40,
                            x_scale="jac", ftol=A.LM_TOLERANCE, xtol=A.LM_TOLERANCE)
    assert np.abs(x - ref_res.x).max() < 1e-9 and np.abs(fun - ref_res.fun).max() < 1e-9
    assert nfev == ref_res.nfev and nfev > 1
    r, J = objective.residuals(x), objective.jacobian(x)
    r[:] = 0.0
    J[:] = 0.0
    assert np.abs(objective.residuals(x) - fun).max() < 1e-12 and np.abs(objective.jacobian(x)).max() > 0

