"""Muscles in the real bpy module: keyframeable sliders, Bake Muscles (Action + Mesh Cache), presets."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import io, naming, rig  # noqa: E402
from anatomic_hand.backend.muscles import table  # noqa: E402
from anatomic_hand.addon.muscles import CACHE_MODIFIER, MUSCLE_PROP, MuscleBake  # noqa: E402

from test_blender import deformed, fresh_hand  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender_addon")


def keyed_hand(frames=12):
    arm, skin = fresh_hand(with_bones=False)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, frames
    props = getattr(arm, MUSCLE_PROP)
    for frame, value in ((1, 0.0), (frames, 1.0)):
        props.flexor_digitorum_superficialis_index = value
        props.adductor_pollicis = value
        arm.keyframe_insert(f"{MUSCLE_PROP}.flexor_digitorum_superficialis_index", frame=frame)
        arm.keyframe_insert(f"{MUSCLE_PROP}.adductor_pollicis", frame=frame)
    bpy.context.view_layer.objects.active = arm
    return arm, skin


def test_one_keyframeable_slider_per_muscle():
    arm, _ = fresh_hand(with_bones=False)
    props = getattr(arm, MUSCLE_PROP)
    for m in table.PSEUDO_MUSCLES:
        assert getattr(props, m.id) == 0.0
    props.lumbrical_1 = 2.0
    assert props.lumbrical_1 == 1.0                     # clamped to [0, 1]
    assert arm.keyframe_insert(f"{MUSCLE_PROP}.lumbrical_1", frame=5)


def test_bake_writes_an_action_and_a_mesh_cache(ref, tmp_path):
    arm, skin = keyed_hand(12)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "bake.blend"))
    assert bpy.ops.anatomic_hand.bake_muscles() == {"FINISHED"}
    mod = skin.modifiers[CACHE_MODIFIER]
    assert mod.type == "MESH_CACHE" and mod.cache_format == "PC2"
    path = bpy.path.abspath(mod.filepath)
    frames, start, _ = io.read_pc2(path)
    assert frames.shape == (12, len(ref.skin_vertices), 3) and start == 1.0
    assert str(tmp_path) in path                         # beside the .blend
    # the index PIP is keyed and flexes; the evaluated skin at the last frame is the cached one
    pip = arm.pose.bones[naming.full_name("middle2", "right")]
    bpy.context.scene.frame_set(12)
    assert max(map(abs, pip.rotation_euler)) > 0.5
    assert np.abs(deformed(skin) - rig.from_blender(frames[-1].astype(float))).max() < 1e-3
    bpy.context.scene.frame_set(1)
    assert max(map(abs, pip.rotation_euler)) < 1e-6
    assert arm["anatomic_hand_bake"]["max_range_violation_deg"] == 0.0


def test_a_cancelled_bake_changes_nothing():
    arm, skin = keyed_hand(6)
    bake = MuscleBake(bpy.context, arm)
    bake.step()
    bake.step()
    bake.cancel()
    assert CACHE_MODIFIER not in skin.modifiers
    from anatomic_hand.addon.muscles import _fcurves

    paths = [fc.data_path for fc in _fcurves(arm.animation_data.action)]
    assert paths and all(p.startswith(MUSCLE_PROP) for p in paths)     # only the sliders' own keys


def test_preset_keys_the_solved_contractions():
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.muscle_preset(pose="FIST") == {"FINISHED"}
    props = getattr(arm, MUSCLE_PROP)
    values = [getattr(props, m.id) for m in table.PSEUDO_MUSCLES]
    assert max(values) > 0.2 and arm.animation_data is not None


def test_nothing_keyed_is_refused():
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    with pytest.raises(RuntimeError, match="no muscle"):
        bpy.ops.anatomic_hand.bake_muscles()


def test_a_painted_muscle_joins_the_bake(ref):
    from anatomic_hand.addon.muscles import GRIDS_PROP

    arm, skin = keyed_hand(4)
    # select the skin over the back of the hand (the dorsal side of the metacarpals of the index and middle)
    skel = ref.skeleton
    a, b = skel.heads[skel.bone("metacarpal2")], skel.tails[skel.bone("metacarpal2")]
    v = ref.skin_vertices
    dorsal = -skel.frames[skel.bone("metacarpal3")][0]
    mid = 0.5 * (a + b)
    sel = (np.linalg.norm(v - mid, axis=1) < 15.0) & ((v - mid) @ dorsal > 0)
    skin.data.vertices.foreach_set("select", sel)
    bpy.context.view_layer.objects.active = skin
    assert bpy.ops.anatomic_hand.paint_muscle(muscle="dorsal_interosseus_2", rows=4, columns=2) == {"FINISHED"}
    grid = arm[GRIDS_PROP]["dorsal_interosseus_2"]
    assert len(grid["grid"]) == 4 and len(grid["grid"][0]) == 2 and grid["bones"]
    bpy.context.view_layer.objects.active = arm
    bake = MuscleBake(bpy.context, arm)
    assert "dorsal_interosseus_2" in bake.sim.muscles.ids and "adductor_pollicis" in bake.sim.muscles.ids
