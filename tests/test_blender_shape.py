"""Shape-model sliders in the real bpy module: keys equal the backend's modes, slider ranges, the rig follows
the shape at both extremes and still poses correctly, and the .blend round-trips."""
import json

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import builtin, controls, geometry, io, naming, rig, shape_model, synth  # noqa: E402
from anatomic_hand.addon.shape import SHAPE_PROP, shape_values, sync_rig  # noqa: E402

from test_blender import deformed, fresh_hand  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender_addon")


@pytest.fixture(scope="module")
def model_file(ref, tmp_path_factory):
    shapes = synth.population(ref, 8, 21)
    m = shape_model.build(shapes, ref.skin_faces, ref.skeleton.names, quality=False)
    path = tmp_path_factory.mktemp("model") / "model.npz"
    io.write_model(path, m)
    return path, m


def shaped_hand(model_file, with_bones=True):
    arm, skin = fresh_hand(with_bones=with_bones, with_landmarks=True)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.add_shape_model(filepath=str(model_file[0])) == {"FINISHED"}
    return arm, skin


def test_shape_keys_hold_the_backend_modes(ref, model_file):
    arm, skin = shaped_hand(model_file)
    _, m = model_file
    plan = rig.shape_key_plan(m, ref)
    blocks = skin.data.shape_keys.key_blocks
    assert [b.name for b in blocks] == ["Basis"] + [naming.shape_key(k) for k in range(m.n_modes)]
    n = len(ref.skin_vertices)

    def co(kb):
        a = np.empty(3 * n, np.float32)
        kb.data.foreach_get("co", a)
        return a.reshape(n, 3)

    basis = co(blocks["Basis"])
    assert np.array_equal(basis, plan.basis.astype(np.float32))
    for k in range(m.n_modes):
        kb = blocks[naming.shape_key(k)]
        assert (kb.slider_min, kb.slider_max) == (-3.0, 3.0)
        # Blender stores key positions as float32 metres: the key is exactly the rounded backend position ...
        assert np.array_equal(co(kb), (plan.basis + plan.deltas[k]).astype(np.float32))
        # ... so its delta, back in the model's units, is the mode times its SD up to that rounding (< 1e-4 mm)
        delta_mm = rig.from_blender(co(kb).astype(float) - basis.astype(float))
        assert np.abs(delta_mm - m.modes[k] * m.sd[k]).max() < 1e-4
    # bone meshes carry driven keys of the same names
    bone = bpy.data.objects[naming.full_name("bone_proximal2", "right")]
    assert bone.data.shape_keys.animation_data.drivers


def _inside_own_digit(ref, skin_mm, arm, skel):
    """For every phalanx head and mid-shaft: inside the deformed skin, nearest skin vertex on the same digit."""
    from scipy.spatial import cKDTree

    W = ref.weights.tocsr()
    dom = np.asarray(W.argmax(axis=1)).ravel()
    digit_of_vertex = np.array([naming.digit_of(skel.base_names[b]) or 0 for b in dom])
    pts, digits = [], []
    for d in naming.DIGITS:
        for base in naming.phalanges(d):
            pb = arm.pose.bones[naming.full_name(base, "right")]
            head = rig.from_blender(np.array(arm.matrix_world @ pb.head))
            tail = rig.from_blender(np.array(arm.matrix_world @ pb.tail))
            pts += [head, 0.5 * (head + tail)]
            digits += [d, d]
    pts = np.array(pts)
    inside = geometry.points_inside(pts, skin_mm, ref.skin_faces)
    _, near = cKDTree(skin_mm).query(pts)
    return inside & (digit_of_vertex[near] == np.array(digits))


@pytest.mark.parametrize("z", [3.0, -3.0])
def test_rig_follows_the_shape_and_still_poses(ref, model_file, z):
    arm, skin = shaped_hand(model_file)
    _, m = model_file
    skel = ref.skeleton
    key = skin.data.shape_keys.key_blocks
    key[naming.shape_key(0)].value = z
    key[naming.shape_key(1)].value = -z / 2
    assert sync_rig(bpy.context, arm)
    plan = rig.shape_key_plan(m, ref)
    shaped = rig.shaped_skeleton(skel, plan.skeleton_mean, plan.skeleton_modes, [z, -z / 2])
    for b, name in enumerate(skel.names):
        head = rig.from_blender(np.array(arm.data.bones[name].head_local))
        assert np.linalg.norm(head - shaped.heads[b]) < 1e-3, name
    # at rest the deformed skin is the shape itself (the armature adds nothing) ...
    expect = rig.from_blender(plan.basis + z * plan.deltas[0] - z / 2 * plan.deltas[1])
    assert np.abs(deformed(skin) - expect).max() < 0.01
    # ... and with every digit half curled and spread, every phalanx stays inside its own finger (a full fist
    # presses the skin of neighbouring digits into each other, where an inside test means nothing)
    from anatomic_hand.addon.build import set_pose_euler

    angles = controls.finger_angles(skel, {d: 0.5 for d in naming.DIGITS}, 0.5)
    set_pose_euler(arm, rig.euler_from_angles(skel, angles))
    skin_mm = deformed(skin)
    ok = _inside_own_digit(ref, skin_mm, arm, skel)
    assert ok.all(), np.flatnonzero(~ok)
    assert list(arm[SHAPE_PROP]["applied"]) == [z, -z / 2] + [0.0] * (m.n_modes - 2)


def test_reset_random_fit_and_round_trip(ref, model_file, tmp_path):
    arm, skin = shaped_hand(model_file)
    _, m = model_file
    assert bpy.ops.anatomic_hand.random_shape(seed=3, modes=3) == {"FINISHED"}
    z = shape_values(arm)
    assert any(abs(v) > 0 for v in z[:3]) and all(v == 0 for v in z[3:]) and max(map(abs, z)) <= 3
    assert bpy.ops.anatomic_hand.reset_shape() == {"FINISHED"}
    assert all(v == 0 for v in shape_values(arm))
    # fit to a registered mesh: a known shape, moved and turned, imported as a separate object
    target_z = np.zeros(m.n_modes)
    target_z[:2] = [1.5, -0.8]
    v = rig.to_blender(m.instance(target_z))
    me = bpy.data.meshes.new("registered")
    me.from_pydata(v.tolist(), [], ref.skin_faces.tolist())
    ob = bpy.data.objects.new("registered", me)
    bpy.context.scene.collection.objects.link(ob)
    ob.location = (0.3, -0.1, 0.05)
    ob.rotation_euler = (0.2, 0.0, 0.4)
    arm.select_set(True)
    ob.select_set(True)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.fit_shape() == {"FINISHED"}
    assert np.allclose(shape_values(arm)[:2], [1.5, -0.8], atol=1e-3)
    # the .blend keeps sliders, ranges and the rig data, and the rig still follows after reopening
    path = tmp_path / "shaped.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    arm = bpy.data.objects[naming.full_name("AnatomicHand", "right")]
    skin = bpy.data.objects[naming.full_name("HandSkin", "right")]
    kb = skin.data.shape_keys.key_blocks[naming.shape_key(0)]
    assert (kb.slider_min, kb.slider_max) == (-3.0, 3.0) and np.isclose(kb.value, 1.5, atol=1e-3)
    name = ref.skeleton.names[ref.skeleton.bone("proximal2")]
    before = np.array(arm.data.bones[name].head_local)
    kb.value = -2.0
    bpy.context.view_layer.objects.active = arm
    assert sync_rig(bpy.context, arm)
    assert np.linalg.norm(np.array(arm.data.bones[name].head_local) - before) > 1e-3


def test_model_of_the_other_side_is_refused(ref_left, model_file):
    fresh_hand(side="left")
    arm = bpy.data.objects[naming.full_name("AnatomicHand", "left")]
    bpy.context.view_layer.objects.active = arm
    with pytest.raises(RuntimeError, match="right hand"):
        bpy.ops.anatomic_hand.add_shape_model(filepath=str(model_file[0]))


def test_builtin_model_and_the_deferred_rebuild():
    from anatomic_hand.addon import shape

    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.add_shape_model(builtin=True) == {"FINISHED"}
    model_keys = [kb for kb in skin.data.shape_keys.key_blocks if kb.name.startswith("Shape ")]
    assert len(model_keys) == builtin.POPULATION - 1    # the modes (a model of N shapes has N - 1)
    name = naming.full_name("proximal3", "right")
    before = np.array(arm.data.bones[name].head_local)
    skin.data.shape_keys.key_blocks[naming.shape_key(0)].value = 2.0
    shape._deferred_sync()            # what the interface's timer runs after a slider moved
    after = np.array(arm.data.bones[name].head_local)
    assert np.linalg.norm(after - before) > 1e-3 and list(arm[SHAPE_PROP]["applied"])[0] == 2.0


def test_lost_shape_keys_are_reported_not_a_traceback(model_file):
    """An artist deleted one of the model's shape keys, then all of them: Random Hand and Reset say which keys
    are gone and how to get them back, and change nothing."""
    arm, skin = shaped_hand(model_file, with_bones=False)
    skin.shape_key_remove(skin.data.shape_keys.key_blocks["Shape 02"])
    values = {k.name: k.value for k in skin.data.shape_keys.key_blocks}
    bpy.context.view_layer.objects.active = arm
    with pytest.raises(RuntimeError, match="has lost 1 of its shape model's .* shape keys .Shape 02.: press Built-in"):
        bpy.ops.anatomic_hand.random_shape(seed=3)
    assert {k.name: k.value for k in skin.data.shape_keys.key_blocks} == values
    skin.shape_key_clear()
    with pytest.raises(RuntimeError, match="has lost .* shape keys"):
        bpy.ops.anatomic_hand.reset_shape()


def _override_of_this_file(lib):
    """The scene's hand saved as ``lib``, then, in a new file, linked from it as a library override: its
    ``(armature, skin)``, the armature active."""
    bpy.ops.wm.save_as_mainfile(filepath=str(lib))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with bpy.data.libraries.load(str(lib), link=True) as (src, dst):
        dst.collections = [c for c in src.collections if c.startswith("AnatomicHand")]
    inst = bpy.data.objects.new("HandInstance", None)
    inst.instance_type, inst.instance_collection = "COLLECTION", dst.collections[0]
    bpy.context.scene.collection.objects.link(inst)
    dst.collections[0].override_hierarchy_create(bpy.context.scene, bpy.context.view_layer, reference=inst)
    bpy.context.view_layer.update()
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE" and o.override_library is not None)
    bpy.context.view_layer.objects.active = arm
    return arm, next(o for o in arm.children if o.type == "MESH")


def test_a_hand_from_a_library_is_refused_before_anything_changes(tmp_path):
    """A hand linked from another .blend as a library override: its meshes stay the library's, so Built-in
    Model says so and writes nothing (it used to write the model's keys onto the library's mesh, then fail)."""
    fresh_hand(with_bones=False)
    arm, skin = _override_of_this_file(tmp_path / "lib.blend")
    keys = skin.data.shape_keys
    before = None if keys is None else [k.name for k in keys.key_blocks]
    with pytest.raises(RuntimeError, match="comes from a library .* Make Local"):
        bpy.ops.anatomic_hand.add_shape_model(builtin=True)
    keys = skin.data.shape_keys
    assert (None if keys is None else [k.name for k in keys.key_blocks]) == before and "anatomic_hand_shape" not in arm


def test_every_operator_that_writes_refuses_a_library_override_hand(tmp_path):
    """A library override of a hand with the shape model and keyed muscles: the sliders (Reset, Random Hand),
    Muscle Preset and Bake Muscles are refused before they change anything (Reset and Random raised a
    traceback from Edit mode; Muscle Preset and the bake reported success while Blender skipped every key on
    the library's Action, and the bake cached the library's motion)."""
    from anatomic_hand.addon.files import CACHE_MODIFIER
    from anatomic_hand.addon.muscles import MUSCLE_PROP

    arm, _ = fresh_hand(with_bones=False)
    assert bpy.ops.anatomic_hand.add_shape_model(builtin=True) == {"FINISHED"}
    getattr(arm, MUSCLE_PROP).flexor_digitorum_superficialis_index = 1.0
    arm.keyframe_insert(f"{MUSCLE_PROP}.flexor_digitorum_superficialis_index", frame=1)
    arm, skin = _override_of_this_file(tmp_path / "lib.blend")
    sliders = list(arm["anatomic_hand_shape"]["applied"])
    ops = bpy.ops.anatomic_hand
    for op, args in ((ops.reset_shape, {}), (ops.random_shape, {"seed": 3}), (ops.muscle_preset, {"pose": "POINT"}),
                     (ops.bake_muscles, {})):
        with pytest.raises(RuntimeError, match="comes from a library .* Make Local"):
            op(**args)
    assert list(arm["anatomic_hand_shape"]["applied"]) == sliders and "anatomic_hand_bake" not in arm
    assert CACHE_MODIFIER not in skin.modifiers


def test_the_presets_follow_the_shape(ref, model_file, tmp_path):
    """A model whose hands need their presets tuned (``preset_fit.ModelPresets``): moving a slider refits the
    finger controls' drivers to that shape's tuning, and the rig's Fist is the backend's Fist of that tuning;
    back at the mean the controls are the designed ones again."""
    from dataclasses import replace

    from anatomic_hand.addon.properties import controls_on, switch_controls
    from anatomic_hand.addon.record import TUNING_PROP
    from anatomic_hand.backend import control_drivers as CD
    from anatomic_hand.backend import preset_fit

    plus = CD.Tuning(reach=(1.0, 0.9, 0.96, 1.0, 1.04), thumb_lift_deg=6.0, pinch_lift_deg=4.0)
    presets = preset_fit.ModelPresets(CD.Tuning(), ((plus, CD.Tuning(thumb_across_deg=4.0)),), 3.0)
    path = tmp_path / "tuned.npz"
    io.write_model(path, replace(model_file[1], presets=presets.record()))
    arm, skin = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.add_shape_model(filepath=str(path)) == {"FINISHED"}
    assert TUNING_PROP not in arm                 # the mean hand: the presets as designed
    skin.data.shape_keys.key_blocks[naming.shape_key(0)].value = 1.5
    assert sync_rig(bpy.context, arm)
    want = presets.at([1.5])
    assert want == replace(plus, reach=(1.0, 0.95, 0.98, 1.0, 1.02), thumb_lift_deg=3.0, pinch_lift_deg=2.0)
    assert CD.Tuning.from_record(json.loads(arm[TUNING_PROP])) == want
    bpy.ops.anatomic_hand.apply_pose(pose="FIST")
    bpy.context.view_layer.update()
    got = {pb.name: np.array(pb.rotation_euler) for pb in arm.pose.bones}
    expect = rig.euler_from_angles(ref.skeleton, CD.control_angles(ref.skeleton, CD.PRESET_CONTROLS["fist"], want))
    designed = rig.euler_from_angles(ref.skeleton, CD.control_angles(ref.skeleton, CD.PRESET_CONTROLS["fist"]))
    index_mcp = naming.full_name(naming.proximal(2), "right")
    assert np.degrees(np.abs(np.subtract(expect[index_mcp], designed[index_mcp]))).max() > 3.0     # it shows
    for name, e in expect.items():
        assert np.degrees(np.abs(got[name] - np.array(e))).max() < 0.5, name
    # while a muscle bake's Action moves the digits the controls are off, and a refit keeps them off
    switch_controls(arm, False)
    skin.data.shape_keys.key_blocks[naming.shape_key(0)].value = 3.0
    assert sync_rig(bpy.context, arm) and json.loads(arm[TUNING_PROP]) == plus.record() and not controls_on(arm)
    switch_controls(arm, True)
    skin.data.shape_keys.key_blocks[naming.shape_key(0)].value = 0.0
    assert sync_rig(bpy.context, arm) and TUNING_PROP not in arm and controls_on(arm)
