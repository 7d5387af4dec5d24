"""Pose-space correctives (issue 19): the corrected skin keeps its volume and does not pass through itself at
the joints' range limits, the flexed PIP keeps its cross-section, the keys are hat
functions exact at their samples, linear blend skinning is untouched without them, and the left hand's are
the right's mirrored. The figures of every DOF are in docs/correctives.md (tools/eval_correctives.py)."""
import numpy as np
import pytest
import scipy.sparse as sp

from anatomic_hand.backend import controls, correctives, geometry, naming, skinning
from anatomic_hand.backend import kinematics as K
from anatomic_hand.backend.errors import InputError, SkeletonError

VOLUME_CM3 = 0.5        # the bound on the volume change of a DOF alone at its range limit
PIP_SHARE = 0.9         # ... and on the flexed PIP's bisector cross-section, as a share of its rest area

# a representative set of DOFs at both ends of their range (the whole sweep, the elbow and the presets with every
# key: tools/eval_correctives.py and docs/correctives.md; every DOF's keys take 3.7 minutes to build, these and
# the presets' DOFs, built once for the module, under two)
LIMIT_DOFS = [("proximal2", "flexion"), ("middle2", "flexion"), ("distal2", "flexion"),
              ("proximal3", "ulnar_deviation"), ("proximal4", "flexion"), ("metacarpal1", "flexion"),
              ("metacarpal5", "ulnar_deviation"), ("distal1", "flexion"), ("metacarpal3", "flexion")]
SECTION_DOFS = [(naming.middle(d), "flexion") for d in (3, 4, 5)]


PRESETS = ("fist", "point", "pinch", "spread")


@pytest.fixture(scope="module")
def corr(ref):
    """The built-in right hand's single keys of :data:`LIMIT_DOFS`, :data:`SECTION_DOFS` and every DOF the
    presets move (``build`` with those DOFs: the same code as every DOF's, :func:`correctives.of_reference`),
    built once for both the tests of single DOFs and the presets' (which only add the combination keys)."""
    skel = ref.skeleton
    dofs = {skel.dof(b, label) for b, label in LIMIT_DOFS + SECTION_DOFS}
    dofs |= {int(d) for p in PRESETS for d in np.flatnonzero(controls.pose_angles(skel, p))}
    return correctives.build(ref, dofs=sorted(dofs))


def _pose(ref, corr, angles):
    skel = ref.skeleton
    st = K.forward(skel, K.Pose.rest(skel).with_(angles=np.asarray(angles, float)))
    return (skinning.pose_vertices(st, ref.binding, ref.skin_vertices),
            correctives.pose_corrected(st, ref.binding, ref.skin_vertices, corr, angles), st)


def _volume_cm3(ref, x):
    return geometry.mesh_volume(x, ref.skin_faces) / 1000.0


def test_mesh_volume_is_the_divergence_theorem():
    import trimesh

    m = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    assert geometry.mesh_volume(m.vertices, m.faces) == pytest.approx(m.volume, rel=1e-12)
    assert geometry.mesh_volume(m.vertices, m.faces[:, ::-1]) == pytest.approx(-m.volume, rel=1e-12)
    box = trimesh.creation.box((2.0, 3.0, 4.0))
    assert geometry.mesh_volume(box.vertices, box.faces) == pytest.approx(24.0)


def test_section_area_of_a_cylinder():
    import trimesh

    c = trimesh.creation.cylinder(radius=5.0, height=40.0, sections=256)
    n = 256
    polygon = 0.5 * n * 25.0 * np.sin(2 * np.pi / n)
    assert geometry.section_area(c.vertices, c.faces, [0, 0, 3.0], [0, 0, 1.0]) == pytest.approx(polygon, rel=1e-9)
    # oblique: the ellipse of a 45 degree cut is sqrt(2) larger
    tilted = geometry.section_area(c.vertices, c.faces, [0, 0, 0.0], [1.0, 0, 1.0])
    assert tilted == pytest.approx(polygon * np.sqrt(2), rel=1e-3)
    assert geometry.section_area(c.vertices, c.faces, [20.0, 0, 0.0], [0, 0, 1.0]) == 0.0


def test_values_are_hat_functions_exact_at_the_knots():
    knots = np.array([[0.0, 0.5, 1.0], [0.5, 1.0, np.inf], [-1.0, -0.5, 0.0], [-np.inf, -1.0, -0.5]])
    c = correctives.Correctives(np.zeros(4, np.int64), knots, sp.csr_matrix((4, 6)), ("a", "b", "c", "d"))
    for x, want in ((0.0, [0, 0, 0, 0]), (0.25, [0.5, 0, 0, 0]), (0.5, [1, 0, 0, 0]), (0.75, [0.5, 0.5, 0, 0]),
                    (1.0, [0, 1, 0, 0]), (3.0, [0, 1, 0, 0]), (-0.75, [0, 0, 0.5, 0.5]), (-2.0, [0, 0, 0, 1])):
        assert np.allclose(c.values([x]), want), x
    with pytest.raises(SkeletonError):
        c.values(np.zeros((2, 2)))


def test_a_skin_with_some_keys_deleted_takes_the_rest(ref, corr, rng):
    """``Correctives.only``: what a muscle bake takes from a hand whose artist deleted or muted some keys: the
    remaining keys' offsets, in the set's order; a name the set lacks is refused."""
    keep = [corr.names[k] for k in rng.choice(len(corr.names), len(corr.names) // 2, replace=False)]
    part = corr.only(keep)
    assert set(part.names) == set(keep) and list(part.names) == [n for n in corr.names if n in keep]
    angles = np.zeros(ref.skeleton.n_dofs)
    angles[corr.dofs] = corr.knots[:, 1]                          # every DOF at one of its samples
    rows = [corr.names.index(n) for n in part.names]
    want = np.asarray(corr.deltas[rows].T @ corr.values(angles)[rows]).reshape(-1, 3)
    assert np.array_equal(part.offsets(angles), want) and np.abs(want).max() > 0.1
    with pytest.raises(InputError, match="no corrective key named 'corrective nothing'"):
        corr.only(keep + ["corrective nothing"])


def test_keys_of_the_reference(ref, corr):
    skel = ref.skeleton
    n = len(ref.skin_vertices)
    assert corr.deltas.shape == (len(corr.names), 3 * n) and len(set(corr.names)) == len(corr.names)
    assert corr.deltas.nnz < 0.25 * corr.deltas.shape[0] * corr.deltas.shape[1]     # stored sparsely
    assert "corrective middle2.R flexion +100" in corr.names
    for k, (dof, (left, peak, right)) in enumerate(zip(corr.dofs, corr.knots)):
        assert left < peak < right and skel.dof_min[dof] - 1e-9 <= peak <= skel.dof_max[dof] + 1e-9
        angles = np.zeros(skel.n_dofs)
        angles[dof] = peak
        vals = corr.values(angles)
        assert vals[k] == 1.0 and vals.sum() == 1.0, corr.names[k]        # exact at its sample, alone
        assert not corr.values(np.zeros(skel.n_dofs)).any()                  # nothing at rest
    # between two samples of one DOF the correction is the straight line between them
    keys = np.flatnonzero(corr.dofs == skel.dof(naming.middle(2), "flexion"))
    a, b = sorted(keys, key=lambda k: corr.knots[k, 1])[:2]
    angles = np.zeros(skel.n_dofs)
    angles[corr.dofs[a]] = 0.5 * (corr.knots[a, 1] + corr.knots[b, 1])
    half = 0.5 * (corr.deltas[a] + corr.deltas[b]).toarray().reshape(-1, 3)
    assert np.allclose(corr.offsets(angles), half)


def test_lbs_path_unchanged_without_correctives(ref, corr, rng):
    skel = ref.skeleton
    angles = rng.uniform(skel.dof_min, skel.dof_max)
    st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
    lbs = skinning.pose_vertices(st, ref.binding, ref.skin_vertices)
    assert np.array_equal(correctives.pose_corrected(st, ref.binding, ref.skin_vertices, None, angles), lbs)
    rest = K.forward(skel, K.Pose.rest(skel))
    assert np.array_equal(correctives.pose_corrected(rest, ref.binding, ref.skin_vertices, corr,
                                                     np.zeros(skel.n_dofs)),
                          skinning.pose_vertices(rest, ref.binding, ref.skin_vertices))
    # with keys active it is LBS of the offset rest shape
    fixed = correctives.pose_corrected(st, ref.binding, ref.skin_vertices, corr, angles)
    direct = skinning.pose_vertices(st, ref.binding, ref.skin_vertices + corr.offsets(angles))
    assert np.abs(fixed - direct).max() < 1e-9
    with pytest.raises(InputError):
        bad = correctives.Correctives(corr.dofs, corr.knots, sp.csr_matrix((len(corr.dofs), 9)), corr.names)
        correctives.pose_corrected(st, ref.binding, ref.skin_vertices, bad, angles)


@pytest.mark.parametrize("bone,label", LIMIT_DOFS)
def test_volume_kept_without_self_intersections_at_the_limits(ref, corr, bone, label):
    skel = ref.skeleton
    dof = skel.dof(bone, label)
    v0 = _volume_cm3(ref, ref.skin_vertices)
    lbs_loss = []
    for limit in (skel.dof_min[dof], skel.dof_max[dof]):
        if limit == 0.0:
            continue
        angles = np.zeros(skel.n_dofs)
        angles[dof] = limit
        lbs, fixed, _ = _pose(ref, corr, angles)
        change = _volume_cm3(ref, fixed) - v0
        assert abs(change) <= VOLUME_CM3, f"{bone} {label} {np.degrees(limit):+.0f}: {change:+.2f} cm3"
        assert len(geometry.self_intersections(fixed, ref.skin_faces)) == 0, f"{bone} {label} {limit:+.2f}"
        lbs_loss.append(abs(_volume_cm3(ref, lbs) - v0))
    if (bone, label) == ("proximal2", "flexion"):
        assert max(lbs_loss) > 5.0          # what the correctives fix: LBS loses 6.8 cm3 here


def test_flexed_pip_keeps_its_cross_section(ref, corr):
    skel = ref.skeleton
    rest = K.forward(skel, K.Pose.rest(skel))
    for d in naming.FINGERS:
        dof = skel.dof(naming.middle(d), "flexion")
        angles = np.zeros(skel.n_dofs)
        angles[dof] = skel.dof_max[dof]
        lbs, fixed, st = _pose(ref, corr, angles)
        a0 = correctives.pip_section(ref, ref.skin_vertices, rest, d)
        lbs_share = correctives.pip_section(ref, lbs, st, d) / a0
        assert correctives.pip_section(ref, fixed, st, d) / a0 >= PIP_SHARE > lbs_share, d


def test_left_hand_is_the_mirror(ref, ref_left, corr):
    left = correctives.mirrored(corr, ref_left.skeleton)        # what of_reference gives the left hand
    assert np.array_equal(left.dofs, corr.dofs) and np.array_equal(left.knots, corr.knots)
    assert all(n.replace(".R", ".L") == m for n, m in zip(corr.names, left.names))
    flip = np.tile([1.0, 1.0, -1.0], len(ref.skin_vertices))
    assert abs(left.deltas - corr.deltas @ sp.diags(flip)).max() == 0.0
    angles = controls.pose_angles(ref.skeleton, "fist")
    _, right_skin, _ = _pose(ref, corr, angles)
    _, left_skin, _ = _pose(ref_left, left, angles)
    assert np.abs(left_skin - right_skin * [1, 1, -1]).max() < 1e-6


def test_only_the_builtin_skin_has_correctives(ref):
    from dataclasses import replace

    with pytest.raises(InputError):
        correctives.of_reference(replace(ref, skin_vertices=ref.skin_vertices + 1.0))


def test_cache_entry_round_trip(corr, tmp_path):
    path = tmp_path / "c.npz"
    correctives.write_entry(path, corr)
    back = correctives.read_entry(path)
    assert back.names == corr.names and np.array_equal(back.dofs, corr.dofs)
    assert np.array_equal(back.knots, corr.knots) and abs(back.deltas - corr.deltas).max() == 0.0


def test_posed_skin_shape_agrees_with_the_rest_one_at_zero_pose(ref):
    from anatomic_hand.backend.anatomy.skin_shape import SkinShape, TissuePose

    skel = ref.skeleton
    zero = SkinShape(TissuePose.of(skel, K.forward(skel, K.Pose.rest(skel))))
    rng = np.random.default_rng(3)
    pts = ref.skin_vertices + rng.normal(scale=2.0, size=ref.skin_vertices.shape)
    rest = SkinShape()(pts)
    near = np.abs(rest) < 4.0           # farther out the rest culling's bounds differ, as they may
    assert near.mean() > 0.9 and np.abs(zero(pts) - rest)[near].max() < 1e-9


def test_posed_culling_does_not_move_the_surface(ref):
    """The posed parts' boxes (from the posed joints) cull only where no blend reaches."""
    from anatomic_hand.backend.anatomy.skin_shape import SkinShape, TissuePose

    skel = ref.skeleton
    angles = controls.pose_angles(skel, "fist")
    angles[skel.dof("ulna", "pronation")] = np.radians(50)
    angles[skel.dof("humerus", "elbow_flexion")] = np.radians(90)
    angles[skel.dof(naming.HAND_ROOT, "flexion")] = np.radians(40)
    st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
    culled = SkinShape(TissuePose.of(skel, st))
    whole = SkinShape(TissuePose.of(skel, st))
    whole.CULL_MARGIN_POSED = np.inf
    lbs = skinning.pose_vertices(st, ref.binding, ref.skin_vertices)
    rng = np.random.default_rng(4)
    pts = lbs[::3] + rng.normal(scale=3.0, size=lbs[::3].shape)
    a, b = culled(pts), whole(pts)
    near = np.abs(b) < 10.0
    assert near.sum() > 1000 and np.abs(a - b)[near].max() < 1e-9


def test_combination_keys_follow_the_sum_of_their_dofs(ref, ref_left, corr, tmp_path):
    """A combination key's value is a hat of the sum of its DOFs' angles; joined, selected, mirrored and written
    with the single keys like them."""
    skel = ref.skeleton
    dofs = [skel.dof(naming.proximal(2), "flexion"), skel.dof(naming.middle(2), "flexion")]
    drive = sp.csr_matrix((np.ones(2), ([0, 0], dofs)), shape=(1, skel.n_dofs))
    combo = correctives.Correctives(np.array([-1]), np.array([[1.0, 2.0, np.inf]]), corr.deltas[:1] * 0.5,
                                    (naming.combination_key("fist", "right", 1.0),), drive)
    both = correctives.joined(corr, combo)
    angles = np.zeros(skel.n_dofs)
    for a, b, want in ((0.4, 0.4, 0.0), (0.9, 0.6, 0.5), (1.2, 0.8, 1.0), (1.5, 1.5, 1.0)):
        angles[dofs] = a, b
        assert both.values(angles)[-1] == pytest.approx(want)
        assert np.array_equal(both.values(angles)[:-1], corr.values(angles))      # the single keys as before
    assert both.names[-1] == "corrective fist.R 100%"
    assert correctives.mirrored(both, ref_left.skeleton).names[-1] == "corrective fist.L 100%"
    assert both.only([both.names[-1]]).drive.shape == (1, skel.n_dofs)
    path = tmp_path / "c.npz"
    correctives.write_entry(path, both)
    back = correctives.read_entry(path)
    assert back.names == both.names and abs(back.drive - both.drive).max() == 0.0
    assert np.array_equal(back.values(angles), both.values(angles))


@pytest.fixture(scope="module")
def preset_keys(ref, corr):
    """The single keys (:func:`corr`, every DOF the presets move among them), and those with the combination
    keys of the Fist and the Point."""
    return corr, correctives.joined(corr, correctives.combined(ref, corr))


@pytest.mark.slow
def test_no_preset_crosses_itself_and_the_fist_and_the_point_keep_their_volume(ref, preset_keys):
    """Issue 19's presets: with the single keys summed the Fist folds through itself in 306 face pairs and the
    Point in 211 (LBS: 8 and 8); with the combination keys neither folds anywhere and both keep their volume.
    A single DOF at a limit sets no combination key, nor do the Spread and the Pinch, which do not cross
    themselves either (the Pinch's pads crossed in 4 face pairs before its retune: docs/correctives.md)."""
    singles, both = preset_keys
    skel = ref.skeleton
    v0 = _volume_cm3(ref, ref.skin_vertices)
    for name in ("fist", "point"):
        angles = controls.pose_angles(skel, name)
        _, summed, _ = _pose(ref, singles, angles)
        _, fixed, _ = _pose(ref, both, angles)
        assert len(geometry.self_intersections(summed, ref.skin_faces)) > 100, name     # what they fix
        assert len(geometry.self_intersections(fixed, ref.skin_faces)) == 0, name
        assert abs(_volume_cm3(ref, fixed) - v0) <= VOLUME_CM3, name
    combos = np.flatnonzero(both.dofs < 0)
    assert len(combos) == 6
    for d in range(skel.n_dofs):
        for limit in (skel.dof_min[d], skel.dof_max[d]):
            angles = np.zeros(skel.n_dofs)
            angles[d] = limit
            assert not both.values(angles)[combos].any(), skel.dof_names[d]
    for name in ("spread", "pinch"):      # no combination key on; and neither crosses itself (the Pinch's pads
        angles = controls.pose_angles(skel, name)                     # stay apart since its retune)
        assert not both.values(angles)[combos].any(), name
        _, fixed, _ = _pose(ref, both, angles)
        assert len(geometry.self_intersections(fixed, ref.skin_faces)) == 0, name
