"""The add-on in the real bpy module: start from factory settings, run the operator, check the scene."""
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import kinematics as K  # noqa: E402
from anatomic_hand.backend import naming, rig, skinning  # noqa: E402
from anatomic_hand.backend.anatomy.reference import reference  # noqa: E402
from conftest import in_blender_without_addon  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender_addon")


def fresh_hand(side="right", **kw):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    result = bpy.ops.anatomic_hand.add_hand(side=side, **kw)
    assert result == {"FINISHED"}
    arm = bpy.data.objects[naming.full_name("AnatomicHand", side)]
    skin = bpy.data.objects[naming.full_name("HandSkin", side)]
    return arm, skin


def deformed(skin):
    bpy.context.view_layer.update()
    dg = bpy.context.evaluated_depsgraph_get()
    ev = skin.evaluated_get(dg)
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return rig.from_blender(co.reshape(-1, 3))


def pose_blender(arm, skel, pose):
    """Pose every bone by hand, as an animator does with the finger controls switched off."""
    from mathutils import Matrix

    from anatomic_hand.addon.properties import switch_controls

    switch_controls(arm, False)
    for pb in arm.pose.bones:
        pb.rotation_euler = (0, 0, 0)
        pb.matrix_basis = Matrix.Identity(4)
    for name, e in rig.euler_from_angles(skel, pose.angles).items():
        arm.pose.bones[name].rotation_mode = "YXZ"
        arm.pose.bones[name].rotation_euler = e
    root = arm.pose.bones[skel.names[0]]
    root.rotation_mode = "QUATERNION"
    root.matrix_basis = Matrix(rig.root_basis(skel, pose).tolist())


def test_add_hand_builds_the_scene():
    arm, skin = fresh_hand(with_bones=True, with_landmarks=True)
    skel = reference("right").skeleton
    bones = arm.data.bones
    for b, name in enumerate(skel.names):
        assert name in bones, name
        p = skel.parents[b]
        assert (bones[name].parent.name if bones[name].parent else None) == (skel.names[p] if p >= 0 else None)
        assert bones[name].use_deform == bool(skel.deform[b])
    assert {c.name for c in arm.data.collections} == {"Arm", "Wrist", "Thumb", "Index", "Middle", "Ring", "Little"}
    assert bones["middle2.R"].collections[0].name == "Index"
    assert skin.modifiers["Armature"].object == arm
    assert len(skin.data.vertices) == len(reference("right").skin_vertices)
    bone_objs = [o for o in bpy.data.objects if o.parent_type == "BONE" and o.type == "MESH"]
    assert len(bone_objs) == 30
    assert len([o for o in bpy.data.objects if o.type == "EMPTY"]) == 22
    # every skin vertex is weighted, and the weights sum to one
    totals = np.zeros(len(skin.data.vertices))
    for v in skin.data.vertices:
        totals[v.index] = sum(g.weight for g in v.groups)
    assert np.allclose(totals, 1.0, atol=1e-6)


def test_rest_frames_and_limits_equal_the_backend():
    arm, _ = fresh_hand(with_bones=False)
    skel = reference("right").skeleton
    for b, name in enumerate(skel.names):
        M = np.array(arm.data.bones[name].matrix_local)
        assert np.abs(M - rig.blender_rest_matrix(skel, b)).max() < 1e-5, name
        pb = arm.pose.bones[name]
        ch = rig.channels(skel, b)
        if b == 0:
            continue
        c = pb.constraints["Anatomic limits"]
        assert c.owner_space == "LOCAL"
        free = {k for _, k, _ in ch}
        for i, k, s in ch:
            lo, hi = sorted((s * skel.dof_min[i], s * skel.dof_max[i]))
            axis = "xyz"[k]
            assert np.isclose(getattr(c, f"min_{axis}"), lo, atol=1e-6)
            assert np.isclose(getattr(c, f"max_{axis}"), hi, atol=1e-6)
            assert np.isclose(getattr(pb, f"ik_min_{axis}"), lo, atol=1e-6)
        for k in set(range(3)) - free:
            assert pb.lock_rotation[k] and getattr(pb, f"lock_ik_{'xyz'[k]}")


def random_pose(skel, rng):
    span = skel.dof_max - skel.dof_min
    return K.Pose(angles=rng.uniform(skel.dof_min + 0.02 * span, skel.dof_max - 0.02 * span),
                  root_rotation=rng.normal(size=3) * 0.4, root_translation=rng.normal(size=3) * 20)


HAND_MATCH_MM = 0.001      # Blender's Armature modifier against the backend's skinning (README: 0.0002 mm)
FOREARM_MATCH_MM = 0.2     # the forearm's twist bones approximate the SLERP twist (README: 0.14 mm)


@pytest.mark.parametrize("side", ["right", "left"])
def test_posing_matches_the_backend(side):
    """Plain linear blend skinning (the default, Pose Correctives off) against the backend's."""
    arm, skin = fresh_hand(side=side, with_bones=False)
    assert skin.data.shape_keys is None
    ref = reference(side)
    skel = ref.skeleton
    b = ref.binding
    forearm = np.zeros(len(ref.skin_vertices), bool)
    forearm[b.forearm_idx] = True
    rng = np.random.default_rng(7)
    hand, arm_err = [], []
    for _ in range(10):                      # the README's figure: 10 random in-range poses
        pose = random_pose(skel, rng)
        pose_blender(arm, skel, pose)
        ours = skinning.pose_vertices(K.forward(skel, pose), b, ref.skin_vertices)
        err = np.linalg.norm(deformed(skin) - ours, axis=1)
        hand.append(err[~forearm].max())
        arm_err.append(err[forearm].max())
    assert max(hand) <= HAND_MATCH_MM, f"hand: {max(hand):.6f} mm"
    assert max(arm_err) <= FOREARM_MATCH_MM, f"forearm: {max(arm_err):.4f} mm"


CORRECTED_MATCH_MM = 0.05   # the bound for the corrected skin (the hand; the forearm keeps its twist bound)
# the DOFs of the correctives these tests build (a few, so the build takes seconds; the keys' code is the same)
CORRECTED_DOFS = (("proximal2", "flexion"), ("middle2", "flexion"), ("distal2", "flexion"), ("distal1", "flexion"))


@pytest.fixture(scope="module")
def some_correctives():
    """``side -> Correctives`` of the index's three flexions and the thumb's IP (right built, left mirrored)."""
    from anatomic_hand.backend import correctives as C

    import scipy.sparse as sp

    right = reference("right")
    skel = right.skeleton
    dofs = [skel.dof_names.index(f"{naming.full_name(b, 'right')}:{d}") for b, d in CORRECTED_DOFS]
    corr = C.build(right, dofs=dofs)
    # and one combination key, driven by the sum of the index's three flexions (a SUM driver of three channels):
    # half the PIP's largest key's offsets, on from 0.5 rad of the sum, full at 1.5, off again at 3
    pip = max((k for k in range(len(corr.names)) if corr.dofs[k] == dofs[1]), key=lambda k: corr.knots[k, 1])
    drive = sp.csr_matrix((np.ones(3), ([0, 0, 0], dofs[:3])), shape=(1, skel.n_dofs))
    combo = C.Correctives(np.array([-1]), np.array([[0.5, 1.5, 3.0]]), 0.5 * corr.deltas[pip],
                          (naming.combination_key("fist", "right", 0.5),), drive)
    corr = C.joined(corr, combo)
    return {"right": corr, "left": C.mirrored(corr, reference("left").skeleton)}


def corrected_hand(side, corr):
    """A hand built as Add Hand builds it, with ``corr`` as its corrective keys."""
    from anatomic_hand.addon.build import build_hand

    bpy.ops.wm.read_factory_settings(use_empty=True)
    plan = rig.build_plan(reference(side), with_bones=False, with_landmarks=False, correctives=corr)
    arm = build_hand(bpy.context, plan)
    return arm, bpy.data.objects[naming.full_name("HandSkin", side)]


@pytest.mark.parametrize("side", ["right", "left"])
def test_corrected_posing_matches_the_backend(side, some_correctives):
    """Pose correctives as shape keys driven by the bones (plain drivers, linear F-curves) under the Armature
    modifier, against the backend's corrected skin, over random in-range poses."""
    from anatomic_hand.addon.record import CORRECTIVES_PROP
    from anatomic_hand.backend import correctives as C

    corr = some_correctives[side]
    arm, skin = corrected_hand(side, corr)
    ref = reference(side)
    blocks = skin.data.shape_keys.key_blocks
    assert list(arm[CORRECTIVES_PROP]) == list(corr.names) and all(n in blocks for n in corr.names)
    drivers = skin.data.shape_keys.animation_data.drivers
    assert len(drivers) == len(corr.names)
    assert all(d.driver.type == "SUM" and {v.type for v in d.driver.variables} == {"TRANSFORMS"} for d in drivers)
    assert sorted(len(d.driver.variables) for d in drivers)[-2:] == [1, 3]     # the combination key sums three
    b = ref.binding
    forearm = np.zeros(len(ref.skin_vertices), bool)
    forearm[b.forearm_idx] = True
    rng = np.random.default_rng(11)
    hand, arm_err, moved, combo_on = [], [], [], []
    for _ in range(10):
        pose = random_pose(ref.skeleton, rng)
        pose_blender(arm, ref.skeleton, pose)
        state = K.forward(ref.skeleton, pose)
        ours = C.pose_corrected(state, b, ref.skin_vertices, corr, pose.angles)
        err = np.linalg.norm(deformed(skin) - ours, axis=1)
        hand.append(err[~forearm].max())
        arm_err.append(err[forearm].max())
        moved.append(np.abs(ours - skinning.pose_vertices(state, b, ref.skin_vertices)).max())
        combo_on.append(corr.values(pose.angles)[-1])
    assert min(moved) > 0.1, "the correctives should move the skin in these poses"
    assert max(combo_on) > 0.5, "the combination key should be on in some of these poses"
    assert max(hand) <= CORRECTED_MATCH_MM, f"hand: {max(hand):.6f} mm"
    assert max(arm_err) <= FOREARM_MATCH_MM, f"forearm: {max(arm_err):.4f} mm"


def test_correctives_deform_without_the_addon(tmp_path, some_correctives):
    """A hand saved with its correctives deforms the same in a fresh Blender without the add-on (drivers that
    run Python are blocked there: the correctives' are plain)."""
    arm, skin = corrected_hand("right", some_correctives["right"])
    ref = reference("right")
    angles = np.zeros(ref.skeleton.n_dofs)
    for bone in (naming.proximal(2), naming.middle(2)):
        angles[ref.skeleton.dof_names.index(f"{naming.full_name(bone, 'right')}:flexion")] = np.radians(90)
    pose = K.Pose.rest(ref.skeleton).with_(angles=angles)
    pose_blender(arm, ref.skeleton, pose)
    here = deformed(skin)
    path = tmp_path / "corrected.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    out = tmp_path / "there.npy"
    r = in_blender_without_addon(
        path, "dg = bpy.context.evaluated_depsgraph_get(); "
        "me = bpy.data.objects['HandSkin.R'].evaluated_get(dg).to_mesh(); "
        "co = np.empty(3 * len(me.vertices)); me.vertices.foreach_get('co', co); np.save(sys.argv[2], co)", out)
    assert r.returncode == 0, r.stderr[-2000:]
    there = rig.from_blender(np.load(out).reshape(-1, 3))
    assert np.abs(there - here).max() < 1e-4
    assert np.abs(here - skinning.pose_vertices(K.forward(ref.skeleton, pose), ref.binding,
                                                ref.skin_vertices)).max() > 0.5


def test_left_and_right_are_mirror_images():
    rng = np.random.default_rng(3)
    skel = reference("right").skeleton
    pose = random_pose(skel, rng).with_(root_rotation=np.zeros(3), root_translation=np.zeros(3))
    posed = {}
    for side in ("right", "left"):
        arm, skin = fresh_hand(side=side, with_bones=False)
        pose_blender(arm, reference(side).skeleton, pose)
        posed[side] = deformed(skin)
    assert np.abs(posed["left"] - posed["right"] * [1, 1, -1]).max() < 1e-3


def test_finger_controls_and_poses_stay_in_limits():
    from anatomic_hand.addon.properties import set_controls

    arm, skin = fresh_hand(with_bones=False)
    set_controls(arm, {"curl_index": 1.0})
    bpy.context.view_layer.update()
    pip = arm.pose.bones["middle2.R"].rotation_euler
    dip = arm.pose.bones["distal2.R"].rotation_euler
    assert np.isclose(dip[2] / pip[2], 2.0 / 3.0, rtol=1e-4)      # the drivers keep 5 significant digits
    assert abs(pip[2]) > np.radians(90)
    bpy.context.view_layer.objects.active = arm
    for pose in ("FIST", "POINT", "PINCH", "SPREAD", "REST"):
        assert bpy.ops.anatomic_hand.apply_pose(pose=pose) == {"FINISHED"}
        bpy.context.view_layer.update()
        for pb in arm.pose.bones:
            c = pb.constraints.get("Anatomic limits")
            if c is None:
                continue
            for k, axis in enumerate("xyz"):
                assert getattr(c, f"min_{axis}") - 1e-6 <= pb.rotation_euler[k] <= getattr(c, f"max_{axis}") + 1e-6


def test_blend_round_trip(tmp_path):
    path = tmp_path / "hand.blend"
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "blend", "--out", str(path),
                        "--landmarks"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    bpy.ops.wm.open_mainfile(filepath=str(path))
    arm = bpy.data.objects["AnatomicHand.R"]
    skel = reference("right").skeleton
    assert all(n in arm.data.bones for n in skel.names)
    assert len(arm.pose.bones["proximal2.R"].constraints) == 1
    skin = bpy.data.objects["HandSkin.R"]
    assert len(skin.vertex_groups) > 20 and skin.modifiers["Armature"].object == arm
    assert len([o for o in bpy.data.objects if o.type == "EMPTY"]) == 22
    assert np.abs(deformed(skin) - reference("right").skin_vertices).max() < 1e-3
