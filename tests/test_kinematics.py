import numpy as np
import pytest

from anatomic_hand.backend import kinematics as K
from anatomic_hand.backend import naming
from anatomic_hand.backend.anatomy.skeleton import build_reference_skeleton
from anatomic_hand.backend.rotations import rotvec_to_matrix


@pytest.fixture(scope="module", params=["right", "left"])
def skel(request):
    return build_reference_skeleton(request.param)


def random_pose(skel, rng, margin=0.02):
    span = skel.dof_max - skel.dof_min
    angles = rng.uniform(skel.dof_min + margin * span, skel.dof_max - margin * span)
    return K.Pose(angles=angles, root_rotation=rng.normal(size=3), root_translation=rng.normal(size=3) * 20,
                  scales=rng.uniform(0.8, 1.2, size=(skel.n_bones, 2)))


def test_rest_pose_reproduces_the_rest_skeleton(skel):
    st = K.forward(skel, K.Pose.rest(skel))
    assert np.allclose(st.heads, skel.heads)
    assert np.allclose(st.frames, np.transpose(skel.frames, (0, 2, 1)))
    assert np.allclose(st.linear, np.eye(3)) and np.allclose(st.offsets, 0, atol=1e-12)


def test_angles_rotation_angles_round_trip(skel, rng):
    for _ in range(50):
        pose = random_pose(skel, rng)
        st = K.forward(skel, pose)
        angles, root = K.angles_from_frames(skel, st.frames)
        assert np.abs(angles - pose.angles).max() < 1e-9
        assert np.allclose(rotvec_to_matrix(root), rotvec_to_matrix(pose.root_rotation), atol=1e-12)


def test_positive_flexion_bends_toward_the_palm(skel):
    for d in (2, 3, 4, 5):
        i = skel.dof(naming.middle(d), "flexion")
        angles = np.zeros(skel.n_dofs)
        angles[i] = np.radians(45)
        st = K.forward(skel, K.Pose.rest(skel).with_(angles=angles))
        b = skel.bone(naming.distal(d))
        palm_normal = np.array([1.0, 0, 0])  # volar side of the rest hand, both sides
        assert (st.heads[b] - skel.heads[b]) @ palm_normal > 5


def test_mirror_pose_is_the_mirror_image(rng):
    right, left = build_reference_skeleton("right"), build_reference_skeleton("left")
    pose = random_pose(right, rng)
    a = K.forward(right, pose.with_(root_rotation=np.zeros(3), root_translation=np.zeros(3)))
    b = K.forward(left, pose.with_(root_rotation=np.zeros(3), root_translation=np.zeros(3)))
    assert np.allclose(b.heads, a.heads * [1, 1, -1], atol=1e-9)


def test_dummy_variables_never_leave_the_range(skel, rng):
    lo, hi = skel.dof_min, skel.dof_max
    for u in [rng.normal(size=skel.n_dofs) * s for s in (0.1, 1, 10, 1e3, 1e8, 1e200)] + \
             [np.full(skel.n_dofs, np.inf), np.full(skel.n_dofs, -np.inf), np.full(skel.n_dofs, 1e308)]:
        th = K.from_dummy(u, lo, hi)
        assert np.all(th >= lo) and np.all(th <= hi)
    th = rng.uniform(lo, hi)
    assert np.allclose(K.from_dummy(K.to_dummy(th, lo, hi), lo, hi), th, atol=1e-12)
    u = rng.normal(size=skel.n_dofs)
    h = 1e-6
    numeric = (K.from_dummy(u + h, lo, hi) - K.from_dummy(u - h, lo, hi)) / (2 * h)
    assert np.allclose(K.dummy_derivative(u, lo, hi), numeric, rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError):
        K.from_dummy(np.full(skel.n_dofs, np.nan), lo, hi)


def test_longitudinal_factor_scales_bone_length_exactly(skel, rng):
    for bone in ("metacarpal2", "proximal3", "middle4", "distal5", "radius", "metacarpal3"):
        b = skel.bone(bone)
        child = [c for c in skel.children(b) if np.allclose(skel.heads[c], skel.tails[b])]
        scales = np.ones((skel.n_bones, 2))
        scales[b, 1] = 1.23
        pose = random_pose(skel, rng).with_(scales=scales)
        st = K.forward(skel, pose)
        tails = K.tails(skel, st)
        rest_len = np.linalg.norm(skel.tails[b] - skel.heads[b])
        assert np.isclose(np.linalg.norm(tails[b] - st.heads[b]), 1.23 * rest_len, rtol=1e-12)
        for c in child:
            assert np.isclose(np.linalg.norm(st.heads[c] - st.heads[b]), 1.23 * rest_len, rtol=1e-12)


def test_scaling_groups_multiply(skel):
    s = K.bone_scales(skel, {"digit2:par": 1.1, "proximal2:par": 1.2, "forearm:perp": 0.9})
    assert np.isclose(s[skel.bone("proximal2"), 1], 1.32) and np.isclose(s[skel.bone("middle2"), 1], 1.1)
    assert np.isclose(s[skel.bone("radius"), 0], 0.9) and s[skel.bone("metacarpal2"), 1] == 1.0
    with pytest.raises(ValueError):
        K.bone_scales(skel, {"nonsense": 1.0})
    with pytest.raises(ValueError):
        K.bone_scales(skel, {"digit2:par": -1.0})


def test_the_palm_thickness_scales_palm_to_back_alone(skel, rng):
    """Scales per bone axis (s_x, s_par, s_z): paper 1's (s_perp, s_par) pairs are the same as (s_perp, s_par,
    s_perp); ``palm:thick`` scales a metacarpal's x (palm to back, on either side) and leaves its z (across)
    and length; the heads' and maps' derivatives in the log of a factor are central differences'."""
    pairs = rng.uniform(0.85, 1.15, (skel.n_bones, 2))
    pose = random_pose(skel, rng).with_(scales=pairs)
    st2, st3 = K.forward(skel, pose), K.forward(skel, pose.with_(scales=pairs[:, [0, 1, 0]]))
    assert np.abs(st2.linear - st3.linear).max() < 1e-12 and np.abs(st2.heads - st3.heads).max() < 1e-12
    s = K.bone_scales(skel, {"palm:thick": 0.8, "palm:perp": 1.1})
    for name in ("metacarpal2", "metacarpal5", "proximal4"):
        assert np.allclose(s[skel.bone(name)], [0.8, 1.0, 1.0])
    assert np.allclose(s[skel.bone(naming.HAND_ROOT)], [0.88, 1.0, 1.1])
    mc = skel.bone("metacarpal2")
    state = K.forward(skel, K.Pose.rest(skel).with_(scales=s))
    F_local = skel.frames[mc].T @ state.linear[mc] @ skel.frames[mc]   # the map in the bone's own axes
    assert np.allclose(F_local, np.diag([0.8, 1.0, 1.0]), atol=1e-12)
    x_world = skel.frames[mc][:, 0]
    # palm to back: the x axis is the palm's normal on either side (the skeleton's bones' x along world x)
    assert abs(x_world[0]) > 0.95
    groups = ["palm:thick", "palm:perp", "digit2:perp", "metacarpal3:par"]
    values = dict(zip(groups, rng.uniform(0.9, 1.1, len(groups))))
    pose = random_pose(skel, rng).with_(scales=K.bone_scales(skel, values))
    state = K.forward(skel, pose)
    dlinear, dheads, _ = K.scale_derivatives(skel, pose, state, K.scale_picks(skel, groups))
    h = 1e-6
    for k, g in enumerate(groups):
        up, down = ({**values, g: values[g] * np.exp(e)} for e in (h, -h))
        a, b = (K.forward(skel, pose.with_(scales=K.bone_scales(skel, v))) for v in (up, down))
        assert np.abs((a.heads - b.heads) / (2 * h) - dheads[k]).max() < 1e-5, g
        assert np.abs((a.linear - b.linear) / (2 * h) - dlinear[k]).max() < 1e-7, g


def test_bad_angle_vector_is_rejected(skel):
    with pytest.raises(ValueError):
        K.forward(skel, K.Pose(angles=np.zeros(3)))


def test_matrix_to_rotvec_matches_scipy_at_every_angle(rng):
    """The one-matrix fast path and the batched path agree with scipy, near the identity and near pi too."""
    from scipy.spatial.transform import Rotation

    from anatomic_hand.backend.rotations import matrix_to_rotvec

    axes = rng.normal(size=(400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, 300), [0.0, 1e-10, 1e-6, 2.6, 2.7, np.pi - 1e-6]])
    rotvecs = axes[:len(angles)] * angles[:, None]
    R = Rotation.from_rotvec(rotvecs).as_matrix()
    expected = Rotation.from_matrix(R).as_rotvec()
    one = np.array([matrix_to_rotvec(m) for m in R])
    assert np.abs(one - expected).max() < 1e-9
    assert np.abs(matrix_to_rotvec(R) - expected).max() < 1e-9


def test_forward_matches_a_bone_by_bone_walk(skel, rng):
    """Forward kinematics and the DOF axes, a tree level at a time, equal the plain walk over the parents
    array (paper 1 eq. 1-4) to the bit."""
    from anatomic_hand.backend.rotations import axis_angle, rotvec_to_matrix

    for _ in range(5):
        pose = K.Pose(angles=rng.uniform(skel.dof_min, skel.dof_max), root_rotation=rng.normal(size=3) * 0.5,
                      root_translation=rng.normal(size=3) * 10, scales=rng.uniform(0.85, 1.15, (skel.n_bones, 2)),
                      global_scale=1.05)
        st = K.forward(skel, pose)
        N, root_R = skel.neutral_rotations, rotvec_to_matrix(pose.root_rotation)
        Q = np.empty((skel.n_bones, 3, 3))
        heads = np.empty((skel.n_bones, 3))
        axes = np.empty((skel.n_dofs, 3))
        for b, p in enumerate(skel.parents):
            M = (root_R if p < 0 else Q[p]) @ N[b]
            J = np.eye(3)
            for i in skel.dofs_of(b):
                axes[i] = M @ J @ skel.dof_axis[i]
                J = J @ axis_angle(skel.dof_axis[i], pose.angles[i])
            Q[b] = M @ J
            heads[b] = (skel.heads[b] + pose.root_translation if p < 0
                        else heads[p] + st.linear[p] @ (skel.heads[b] - skel.heads[p]))
        assert np.array_equal(st.frames, Q)
        assert np.array_equal(st.heads, heads)
        # and the bone maps as eq. 2-4 write them (the offsets summed in the order einsum sums them)
        T = Q @ skel.frames
        F = pose.global_scale * (Q @ np.array([np.diag(s[[0, 1, 0]]) for s in pose.scales]) @ skel.frames)
        assert np.array_equal(st.rotations, T) and np.array_equal(st.linear, F)
        assert np.array_equal(st.offsets, heads - np.einsum("bij,bj->bi", F, skel.heads))
        assert np.abs(K.dof_world_axes(skel, pose, st) - axes).max() < 1e-15


def test_forward_many_is_forward_pose_by_pose(skel, rng):
    """Many poses at once (the coarse searches' candidates) give what forward() gives each (to rounding)."""
    poses = [K.Pose(angles=rng.uniform(skel.dof_min, skel.dof_max), root_rotation=rng.normal(size=3) * 0.5,
                    root_translation=rng.normal(size=3) * 10, scales=rng.uniform(0.85, 1.15, (skel.n_bones, 2)),
                    global_scale=rng.uniform(0.9, 1.1)) for _ in range(6)]
    many = K.forward_many(skel, [p.angles for p in poses], [rotvec_to_matrix(p.root_rotation) for p in poses],
                          [p.root_translation for p in poses], [p.scales for p in poses],
                          [p.global_scale for p in poses])
    assert many.affine().shape == (6, skel.n_bones, 3, 4)
    for i, pose in enumerate(poses):
        one, st = many.at(i), K.forward(skel, pose)
        for name in ("frames", "rotations", "linear", "heads", "offsets"):
            assert np.abs(getattr(one, name) - getattr(st, name)).max() < 1e-12, name



@pytest.mark.parametrize("side", ["right", "left"])
def test_a_moved_skeleton_s_rest_bend_moves_its_digits_ranges(side, rng):
    """A skeleton whose digits rest bent (a photo's warp: the bones carried to where the photo has them) keeps
    the joints' anatomical ranges: each digit joint's range moves by the angle it rests at, which the controls
    read back (controls.fitted_angles) to bend the digits from the anatomical neutral; the wrist's range stays."""
    from dataclasses import replace

    from anatomic_hand.backend import controls

    skel = build_reference_skeleton(side)
    digit = skel.digit_dofs
    bend = np.where(digit, rng.uniform(0.4 * skel.dof_min, 0.4 * skel.dof_max), 0.0)
    bend[skel.dof(naming.proximal(1), "flexion")] = skel.dof_min[skel.dof(naming.proximal(1), "flexion")] - 0.1
    st = K.forward(skel, K.Pose(angles=bend))
    moved = replace(skel, heads=st.heads, tails=K.tails(skel, st), frames=np.transpose(st.frames, (0, 2, 1)))
    rest = K.with_rest_bend(skel, moved)
    held = np.clip(bend, skel.dof_min, skel.dof_max)         # the thumb's MCP held beyond its range: at its limit
    assert np.allclose(rest.dof_min, skel.dof_min - held) and np.allclose(rest.dof_max, skel.dof_max - held)
    assert (rest.dof_min <= 1e-12).all() and (rest.dof_max >= -1e-12).all()    # the rest is a pose it can take
    assert np.allclose(controls.fitted_angles(rest)[digit], held[digit], atol=1e-9)
    wrist = [skel.dof(naming.HAND_ROOT, "flexion"), skel.dof(naming.RADIUS, "flexion")]
    assert np.array_equal(rest.dof_min[wrist], skel.dof_min[wrist])
