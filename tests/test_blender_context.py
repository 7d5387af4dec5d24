"""Every operator in the wrong context says why (poll_message_set) and changes nothing; Add puts the hand at
the 3D cursor; a finger control on a non-hand armature is harmless (issue 18, the context part)."""
import re

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import naming  # noqa: E402

from test_blender import fresh_hand  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender_addon")

# operator -> keyword arguments that would make it do something if its poll let it run
HAND_OPERATORS = {
    "apply_pose": {"pose": "FIST"},
    "add_shape_model": {"builtin": True},
    "reset_shape": {},
    "random_shape": {},
    "fit_shape": {},
    "bake_muscles": {},
    "muscle_preset": {"pose": "FIST"},
    "finger_controls": {"on": False},
}


def scene_state():
    """What an operator could change: the objects, and every mesh's and armature's data."""
    out = {"objects": sorted(o.name for o in bpy.data.objects)}
    for ob in bpy.data.objects:
        if ob.type == "MESH":
            co = np.empty(3 * len(ob.data.vertices))
            ob.data.vertices.foreach_get("co", co)
            out[ob.name] = (co.copy(), ob.data.shape_keys is not None, tuple(ob.matrix_world.col[3]))
        elif ob.type == "ARMATURE":               # (a new armature has its pose only once it is evaluated)
            out[ob.name] = tuple(tuple(pb.rotation_euler) for pb in (ob.pose.bones if ob.pose else ()))
    return out


def same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if isinstance(a[k], tuple) and a[k] and isinstance(a[k][0], np.ndarray):
            assert np.array_equal(a[k][0], b[k][0]) and a[k][1:] == b[k][1:], k
        else:
            assert a[k] == b[k], k


def refused(op, kwargs, match):
    before = scene_state()
    with pytest.raises(RuntimeError, match=match):
        getattr(bpy.ops.anatomic_hand, op)(**kwargs)
    same(before, scene_state())


def test_hand_operators_say_why_without_a_hand():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    for op, kwargs in HAND_OPERATORS.items():
        refused(op, kwargs, "Select a hand armature")                     # nothing active
    me = bpy.data.meshes.new("cube")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    cube = bpy.data.objects.new("cube", me)
    bpy.context.scene.collection.objects.link(cube)
    other = bpy.data.objects.new("rig", bpy.data.armatures.new("rig"))
    bpy.context.scene.collection.objects.link(other)
    for active, match in ((cube, r"cube, mesh\) is not an Anatomic Hand armature"),
                          (other, r"rig, armature\) is not an Anatomic Hand armature")):
        bpy.context.view_layer.objects.active = active
        for op, kwargs in HAND_OPERATORS.items():
            refused(op, kwargs, match)


def test_the_hands_skin_selected_names_its_armature():
    """A click on the hand in the viewport selects its skin: the hand operators say which armature to select."""
    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = skin
    for op, kwargs in HAND_OPERATORS.items():
        refused(op, kwargs, f"{skin.name} is the mesh of the hand {arm.name}: select the armature {arm.name}")


def test_hand_operators_refuse_edit_mode():
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    for op, kwargs in HAND_OPERATORS.items():
        refused(op, kwargs, "Switch AnatomicHand.R to Object or Pose mode")
    bpy.ops.object.mode_set(mode="OBJECT")


def test_shape_operators_need_a_model_first():
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    for op in ("reset_shape", "random_shape", "fit_shape"):
        refused(op, HAND_OPERATORS[op], "Load a shape model onto the hand first")


def test_rig_and_paint_say_why():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    refused("rig_selected", {}, "Select the hand mesh to rig")
    refused("paint_muscle", {}, "Select the skin of an Anatomic Hand")
    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = skin
    refused("rig_selected", {}, "is already the skin of AnatomicHand.R")


def test_add_puts_the_hand_at_the_3d_cursor():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.cursor.location = (0.3, -0.2, 0.1)
    assert bpy.ops.anatomic_hand.add_hand(side="left", with_bones=False) == {"FINISHED"}
    bpy.context.scene.cursor.location = (-0.3, 0.0, 0.0)
    assert bpy.ops.anatomic_hand.add_hand(side="right", with_bones=False) == {"FINISHED"}
    left = bpy.data.objects[naming.full_name(naming.ARMATURE, "left")]
    right = bpy.data.objects[naming.full_name(naming.ARMATURE, "right")]
    assert np.allclose(left.matrix_world.translation, (0.3, -0.2, 0.1), atol=1e-6)
    assert np.allclose(right.matrix_world.translation, (-0.3, 0.0, 0.0), atol=1e-6)


def test_a_finger_control_on_another_armature_moves_nothing():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    other = bpy.data.objects.new("rig", bpy.data.armatures.new("rig"))
    bpy.context.scene.collection.objects.link(other)
    other["curl_index"] = 1.0          # a script sets a control's name on it: a plain property, nothing moves
    other.update_tag()
    bpy.context.view_layer.update()
    assert other["curl_index"] == 1.0 and (other.pose is None or len(other.pose.bones) == 0)


@pytest.mark.parametrize("times", [0.1, 10.0, 100.0, 1000.0])
def test_a_mesh_of_the_wrong_size_is_told_the_scale_to_use(makehuman, times):
    from anatomic_hand.backend import rig

    v, f, *_ = makehuman
    bpy.ops.wm.read_factory_settings(use_empty=True)
    me = bpy.data.meshes.new("artist_hand")
    me.from_pydata((rig.to_blender(v) * times).tolist(), [], f.tolist())      # metres, times too large
    ob = bpy.data.objects.new("artist_hand", me)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    extent = float(np.ptp(v, axis=0).max()) * times
    before = scene_state()
    told = re.escape(f"measures {extent:.4g} mm across") + ".*" + re.escape(f"Unit Scale to {1 / times:g}")
    with pytest.raises(RuntimeError, match=told):
        bpy.ops.anatomic_hand.rig_selected(side="right")
    same(before, scene_state())


def test_a_personal_hand_refuses_shape_sliders(ref_left, tmp_path):
    from anatomic_hand.addon.operators import make_hand
    from anatomic_hand.backend.reference_files import write_reference

    write_reference(ref_left, tmp_path / "personal")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = make_hand(bpy.context, folder=str(tmp_path / "personal"), with_bones=False, with_landmarks=False)
    bpy.context.view_layer.objects.active = arm
    refused("add_shape_model", {"builtin": True}, "is a personal hand: shape sliders would replace its own shape")


def test_a_pose_on_a_hand_that_lost_a_bone_says_so(capfd):
    """An artist deleted a finger bone: Apply Hand Pose still poses the rest, and warns which bone is missing
    (the drivers of the lost bone only warned on the console)."""
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones.remove(arm.data.edit_bones["distal2.R"])
    bpy.ops.object.mode_set(mode="OBJECT")
    capfd.readouterr()
    assert bpy.ops.anatomic_hand.apply_pose(pose="FIST") == {"FINISHED"}
    assert "lacks 1 of its bones (distal2.R)" in capfd.readouterr().out        # the report, as Blender prints it
    assert abs(arm.pose.bones["middle2.R"].rotation_euler.x) + abs(arm.pose.bones["middle2.R"].rotation_euler.z) > 0.5


def test_a_bake_on_a_hand_that_lost_a_bone_says_so(capfd):
    """An artist deleted a finger bone and bakes the muscles: the bake finishes (its skin cache is the whole
    hand's) and warns which bone got no keys (it did so silently)."""
    from anatomic_hand.addon.muscles import MUSCLE_PROP, _fcurves

    arm, _ = fresh_hand(with_bones=False)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 3
    getattr(arm, MUSCLE_PROP).flexor_digitorum_superficialis_index = 1.0
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    arm.data.edit_bones.remove(arm.data.edit_bones["distal2.R"])
    bpy.ops.object.mode_set(mode="OBJECT")
    capfd.readouterr()
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    out = capfd.readouterr().out
    assert "Baked 3 frames" in out and "lacks 1 of its bones (distal2.R): they got no keys" in out
    keyed = {fc.data_path for fc in _fcurves(arm.animation_data.action)}
    assert 'pose.bones["middle2.R"].rotation_euler' in keyed and not any("distal2.R" in k for k in keyed)
