import numpy as np

from anatomic_hand.backend import kinematics as K
from anatomic_hand.backend import naming, skinning
from anatomic_hand.backend.rotations import rotvec_to_matrix


def random_pose(skel, rng, scale=True):
    span = skel.dof_max - skel.dof_min
    angles = rng.uniform(skel.dof_min + 0.02 * span, skel.dof_max - 0.02 * span)
    scales = rng.uniform(0.85, 1.15, size=(skel.n_bones, 2)) if scale else np.ones((skel.n_bones, 2))
    return K.Pose(angles=angles, root_rotation=rng.normal(size=3) * 0.5, root_translation=rng.normal(size=3) * 10,
                  scales=scales, global_scale=float(rng.uniform(0.9, 1.1)))


def test_rest_pose_is_identity(ref):
    st = K.forward(ref.skeleton, K.Pose.rest(ref.skeleton))
    assert np.allclose(skinning.pose_vertices(st, ref.binding, ref.skin_vertices), ref.skin_vertices, atol=1e-9)


def test_unpose_inverts_pose(ref, rng):
    b = ref.binding
    for _ in range(5):
        st = K.forward(ref.skeleton, random_pose(ref.skeleton, rng))
        posed = skinning.pose_vertices(st, b, ref.skin_vertices)
        assert np.abs(skinning.unpose_vertices(st, b, posed) - ref.skin_vertices).max() < 1e-6


def finger_owner(ref):
    """Digit whose phalanges carry at least 95% of a vertex's weight (0: palm, arm, or a web shared by two)."""
    skel = ref.skeleton
    W = ref.weights.toarray()
    owner = np.zeros(len(W), int)
    for d in naming.DIGITS:
        share = W[:, [skel.bone(p) for p in naming.phalanges(d)]].sum(axis=1)
        owner[share >= 0.95] = d
    return owner


def test_flexing_one_pip_leaves_other_fingers_alone(ref):
    skel = ref.skeleton
    digit = finger_owner(ref)
    for d in (2, 3, 4, 5):
        angles = np.zeros(skel.n_dofs)
        angles[skel.dof(naming.middle(d), "flexion")] = np.radians(90)
        st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
        moved = np.linalg.norm(skinning.pose_vertices(st, ref.binding, ref.skin_vertices) - ref.skin_vertices, axis=1)
        others = (digit != d) & (digit != 0)
        assert moved[others].max() <= 0.1, f"PIP{d}: another finger moved {moved[others].max():.3f} mm"
        assert moved[digit == d].max() > 20


def test_forearm_twist_spreads_along_the_forearm(ref):
    skel = ref.skeleton
    angles = np.zeros(skel.n_dofs)
    angles[skel.dof("ulna", "pronation")] = np.radians(60)
    st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
    posed = skinning.pose_vertices(st, ref.binding, ref.skin_vertices)
    v = ref.skin_vertices
    t = ref.binding.twist_t
    # rotation angle of each forearm ring about the long axis grows with t
    sel = (v[:, 1] > 40) & (v[:, 1] < 220)
    ang = np.arctan2(posed[sel, 2], posed[sel, 0]) - np.arctan2(v[sel, 2], v[sel, 0])
    ang = np.degrees((ang + np.pi) % (2 * np.pi) - np.pi)
    corr = np.corrcoef(t[sel], np.abs(ang))[0, 1]
    assert corr > 0.9
    assert np.abs(ang[t[sel] < 0.2]).mean() < np.abs(ang[t[sel] > 0.8]).mean()
    # the hand itself does not move: the radius carries it
    hand = v[:, 1] < -30
    assert np.abs(posed[hand] - v[hand]).max() < 1e-9


def reference_pose_vertices(state, binding, rest_vertices):
    """Eq. 5 and 6 written out plainly, vertex maps built one by one: the blend of the other bones' affine maps,
    plus the forearm share under Rot(a, t angle) (SLERP between the radius and the ulna) and the scaling
    blended linearly, about the pivot."""
    from anatomic_hand.backend.rotations import axis_angle, matrix_to_rotvec

    v = np.asarray(rest_vertices, float)
    A = state.affine()
    W = binding.other.toarray()
    out = np.zeros_like(v)
    for i in range(len(v)):
        M = np.tensordot(W[i], A, axes=1)
        out[i] = M[:, :3] @ v[i] + M[:, 3]
    r, u = binding.radius, binding.ulna
    R_r, R_u = state.rotations[r], state.rotations[u]
    rel = matrix_to_rotvec(R_r.T @ R_u)
    angle = np.linalg.norm(rel)
    a = rel / angle if angle > 1e-15 else np.array([1.0, 0.0, 0.0])
    S_r, S_u = state.linear[r], state.linear[u] @ R_u.T @ R_r
    for j, i in enumerate(binding.forearm_idx):
        t = binding.twist_t[i]
        y = axis_angle(a, t * angle) @ (v[i] - binding.pivot)
        out[i] += binding.forearm_w[j] * (((1 - t) * S_r + t * S_u) @ y + state.heads[u])
    return out


def test_pose_matches_the_plain_formula(ref, rng):
    """The sparse-product posing gives the plain formula's vertices (to 1e-9 mm) for random in-range poses, on
    the bound rest vertices, on other rest vertices, and on a subset."""
    skel, b = ref.skeleton, ref.binding
    keep = rng.choice(len(ref.skin_vertices), 2000, replace=False)
    sub, sub_rest = skinning.subset(b, keep), ref.skin_vertices[keep]
    other_rest = sub_rest * 1.02 + 0.5
    for _ in range(4):
        st = K.forward(skel, random_pose(skel, rng))
        for binding, rest in ((sub, sub_rest), (sub, other_rest)):
            got = skinning.pose_vertices(st, binding, rest)
            assert np.abs(got - reference_pose_vertices(st, binding, rest)).max() < 1e-9
        # the whole skin: the bound rest (cached plan) and the same vertices in a fresh array agree
        whole = skinning.pose_vertices(st, b, ref.skin_vertices)
        assert np.array_equal(whole, skinning.pose_vertices(st, b, ref.skin_vertices.copy()))
        assert np.abs(whole[keep] - reference_pose_vertices(st, sub, sub_rest)).max() < 1e-9


def test_bone_sums_pose_as_the_blend_does(ref, rng):
    """The registration's per-bone layout (``BoneSums``) poses a subset as ``pose_vertices`` does, one pose or
    several at once, and its bones' shares add up to the posed points (the forearm's twisted share apart)."""
    skel, b = ref.skeleton, ref.binding
    keep = rng.choice(len(ref.skin_vertices), 3000, replace=False)
    keep = np.concatenate([keep, keep[:50]])                  # a vertex twice, as two matches of one vertex
    sub, rest = skinning.subset(b, keep), ref.skin_vertices[keep]
    sums = skinning.BoneSums.of(sub, rest)
    poses = [random_pose(skel, rng) for _ in range(3)]
    states = [K.forward(skel, p) for p in poses]
    many = sums.posed(states)
    batch = K.forward_many(skel, [p.angles for p in poses], [rotvec_to_matrix(p.root_rotation) for p in poses],
                           [p.root_translation for p in poses], [p.scales for p in poses],
                           [p.global_scale for p in poses])
    assert np.abs(sums.posed(batch) - many).max() < 1e-9            # a forward_many result poses the same
    for st, got in zip(states, many):
        want = skinning.pose_vertices(st, sub, rest)
        assert np.abs(got - want).max() < 1e-9
        v, share, twisted = sums.parts(st)
        assert np.abs(v - want).max() < 1e-9
        other = share.sum(axis=0).T
        other[sub.forearm_idx] += sub.forearm_w[:, None] * twisted
        assert np.abs(other - want).max() < 1e-9
