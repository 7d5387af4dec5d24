"""Hand from Measurements and the shape sliders' labels in the real bpy module: the operator builds a rigged,
weighted personal hand whose measured hand length is the one typed, from any mode, and refuses without
changing the scene; the sliders carry the backend's labels and shares."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import from_measurements as fm  # noqa: E402
from anatomic_hand.backend import naming, rig, skinning  # noqa: E402
from anatomic_hand.backend.reference_files import resolve_reference  # noqa: E402
from anatomic_hand.addon.record import MEASURED_PROP, REFERENCE_PROP  # noqa: E402

from test_blender import deformed, fresh_hand  # noqa: E402
from test_blender_context import refused  # noqa: E402

pytestmark = [pytest.mark.usefixtures("blender_addon"), pytest.mark.blender]


def a_mesh_in_edit_mode():
    """The wrong context an artist may be in: another object active, in Edit mode."""
    me = bpy.data.meshes.new("cube")
    me.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    cube = bpy.data.objects.new("cube", me)
    bpy.context.scene.collection.objects.link(cube)
    bpy.context.view_layer.objects.active = cube
    bpy.ops.object.mode_set(mode="EDIT")
    return cube


def test_the_operator_builds_a_rigged_hand_of_the_typed_length(ref):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    a_mesh_in_edit_mode()
    assert bpy.ops.anatomic_hand.hand_from_measurements(handlength=201.0, handbreadth=88.0,
                                                         with_bones=False) == {"FINISHED"}
    arm = bpy.data.objects[naming.full_name(naming.ARMATURE, "right")]
    skin = bpy.data.objects[naming.full_name("HandSkin", "right")]
    assert len(arm.data.bones) == len(rig.build_plan(ref, with_bones=False).bones) and len(skin.vertex_groups) > 20
    # the rest-pose skin Blender deforms measures what was typed
    skin_mm = deformed(skin) - rig.from_blender(np.array(arm.matrix_world.translation))
    got = fm.builtin_measured("right").solver.measure(skin_mm)
    assert abs(got["handlength"] - 201.0) < fm.TARGET_MM and abs(got["handbreadth"] - 88.0) < fm.TARGET_MM
    assert arm[MEASURED_PROP]["asked"]["handlength"] == 201.0
    # its own skeleton, and the personal reference Bake Muscles simulates
    personal, _ = resolve_reference(arm[REFERENCE_PROP])
    assert np.allclose(personal.skin_vertices, skin_mm, atol=1e-3)
    b = ref.skeleton.bone("proximal3")
    head = rig.from_blender(np.array(arm.data.bones[naming.full_name("proximal3", "right")].head_local))
    assert np.linalg.norm(head - personal.skeleton.heads[b]) < 1e-3
    # it poses like any hand
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.apply_pose(pose="FIST") == {"FINISHED"}


def test_a_measured_hand_s_presets_are_fitted_to_its_skin():
    """Hand from Measurements of a survey man (hand length 205, breadth 92 mm), whose Fist as designed for the
    built-in hand pushes a fingertip into the palm: his hand's finger controls are fitted with the presets'
    tuning of its own skin (the reference folder's presets.json), and the report says the presets meet their
    limits."""
    import json

    from anatomic_hand.addon.record import TUNING_PROP
    from anatomic_hand.backend import control_drivers
    from anatomic_hand.backend.reference_files import read_presets

    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.anatomic_hand.hand_from_measurements(handlength=205.0, handbreadth=92.0,
                                                         with_bones=False) == {"FINISHED"}
    arm = bpy.data.objects[naming.full_name(naming.ARMATURE, "right")]
    tuning = read_presets(arm[REFERENCE_PROP])
    assert tuning != control_drivers.Tuning() and json.loads(arm[TUNING_PROP]) == tuning.record()
    presets = arm[MEASURED_PROP]["presets"]
    assert presets["meet_limits"] and presets["said"] == "its presets, fitted to its skin, meet their limits"
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.apply_pose(pose="FIST") == {"FINISHED"}
    skel, _ = resolve_reference(arm[REFERENCE_PROP])
    want = rig.euler_from_angles(skel.skeleton, control_drivers.control_angles(
        skel.skeleton, control_drivers.preset_controls("fist"), tuning))
    bpy.context.view_layer.update()
    for bone in ("proximal2.R", "middle3.R", "proximal1.R"):
        assert np.allclose(tuple(arm.pose.bones[bone].rotation_euler), tuple(want[bone]), atol=1e-3), bone


def test_a_measured_hand_takes_the_pose_correctives_carried_onto_its_skin(ref):
    """Hand from Measurements with *Pose Correctives* (here the built-in hand's keys of one DOF, built in seconds;
    the option builds them all): the keys are carried onto the personal skin, driven by its bones, and Blender's
    posed skin matches the backend's corrected one. Warp Hand to Photo takes the same option."""
    from anatomic_hand.addon.measured import hand_from_measurements
    from anatomic_hand.addon.record import CORRECTIVES_PROP
    from anatomic_hand.backend import correctives as C
    from anatomic_hand.backend import kinematics as K

    from test_blender import CORRECTED_MATCH_MM, pose_blender

    skel = ref.skeleton
    dof = skel.dof_names.index(f"{naming.full_name('proximal2', 'right')}:flexion")
    built = C.build(ref, dofs=[dof])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm, _ = hand_from_measurements(bpy.context, {"handlength": 201.0}, with_bones=False, correctives=built)
    skin = bpy.data.objects[naming.full_name("HandSkin", "right")]
    personal, _ = resolve_reference(arm[REFERENCE_PROP])
    carried = C.for_hand(personal, built)
    assert list(arm[CORRECTIVES_PROP]) == list(carried.names) and len(carried.names) >= 1
    assert len(skin.data.shape_keys.animation_data.drivers) == len(carried.names)
    origin = rig.from_blender(np.array(arm.matrix_world.translation))
    for angle in (0.6, 1.2):                     # the MCP flexed into the keys' span
        angles = np.zeros(len(personal.skeleton.dof_names))
        angles[dof] = angle
        pose = K.Pose.rest(personal.skeleton).with_(angles=angles)
        pose_blender(arm, personal.skeleton, pose)
        state = K.forward(personal.skeleton, pose)
        ours = C.pose_corrected(state, personal.binding, personal.skin_vertices, carried, angles)
        plain = skinning.pose_vertices(state, personal.binding, personal.skin_vertices)
        assert np.abs(ours - plain).max() > 0.1                  # the keys move this skin
        assert np.linalg.norm(deformed(skin) - origin - ours, axis=1).max() <= CORRECTED_MATCH_MM
    for op in (bpy.ops.anatomic_hand.hand_from_measurements, bpy.ops.anatomic_hand.warp_photo,
               bpy.ops.anatomic_hand.add_hand):
        option = op.get_rna_type().properties["correctives"]
        assert option.name == "Pose Correctives" and option.default is False


def test_the_operator_refuses_without_changing_the_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    refused("hand_from_measurements", {}, "type at least one measurement")
    refused("hand_from_measurements", {"handlength": 900.0}, "handlength 900 mm is beyond any hand")
    a_mesh_in_edit_mode()
    refused("hand_from_measurements", {"handlength": 235.0, "palmlength": 92.0}, "together")


def test_the_sliders_carry_the_models_labels():
    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.add_shape_model(builtin=True) == {"FINISHED"}
    from anatomic_hand.addon.shape import SHAPE_PROP

    labels = fm.mode_labels(fm.builtin_measured("right"))
    assert list(arm[SHAPE_PROP]["labels"]) == [m.label for m in labels] and arm[SHAPE_PROP]["labels"][0] == "size"
    assert np.allclose(list(arm[SHAPE_PROP]["shares"]), [m.share for m in labels])
    # the keys keep their names (scripts and drivers find "Shape 01"); the panel's list draws the labels
    names = [kb.name for kb in skin.data.shape_keys.key_blocks]
    assert names[names.index(naming.shape_key(0)):][:3] == [naming.shape_key(k) for k in range(3)]
    assert hasattr(bpy.types, "ANATOMIC_HAND_UL_shape_modes")


def test_measure_hand_takes_the_rest_pose_with_the_current_shape(ref):
    """Measure Hand on a built-in hand reads the reference's measurements whatever its pose, leaves the pose
    as it was, and follows a shape slider; without a hand, or on a mesh that is no hand, it says why and
    changes nothing."""
    from anatomic_hand.backend import population

    bpy.ops.wm.read_factory_settings(use_empty=True)
    refused("measure_hand", {}, "Select a hand armature or a hand mesh")
    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.apply_pose(pose="FIST") == {"FINISHED"}
    assert bpy.ops.anatomic_hand.measure_hand() == {"FINISHED"}
    want = population.solver_for(ref).measure(ref.skin_vertices)
    got = arm[MEASURED_PROP]["measure"]["values"]
    for c in ("handlength", "handbreadth", "handcircumference", "palmlength", "wristcircumference"):
        assert abs(got[c] - want[c]) < 0.05, c                      # the rest pose, not the fist
    assert arm.data.pose_position == "POSE"
    # a shape slider changes the measured hand; the skin mesh itself measures the same
    assert bpy.ops.anatomic_hand.add_shape_model(builtin=True) == {"FINISHED"}
    skin.data.shape_keys.key_blocks[naming.shape_key(0)].value = 2.0
    assert bpy.ops.anatomic_hand.measure_hand() == {"FINISHED"}
    grown = arm[MEASURED_PROP]["measure"]["values"]["handlength"]
    assert grown > want["handlength"] + 5
    bpy.context.view_layer.objects.active = skin
    assert bpy.ops.anatomic_hand.measure_hand() == {"FINISHED"}
    assert abs(skin[MEASURED_PROP]["measure"]["values"]["handlength"] - grown) < 0.05
    bpy.ops.wm.read_factory_settings(use_empty=True)
    a_mesh_in_edit_mode()
    refused("measure_hand", {}, "Switch cube to Object or Pose mode")
    bpy.ops.object.mode_set(mode="OBJECT")
    refused("measure_hand", {}, "Anatomic Hand:")
