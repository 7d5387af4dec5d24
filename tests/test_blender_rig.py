"""Rig Selected Mesh in the real bpy module, on the MakeHuman hand in a centimetre scene."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import naming, rig  # noqa: E402
from anatomic_hand.addon.build import PROP_OWNER  # noqa: E402

from test_blender import deformed  # noqa: E402


pytestmark = pytest.mark.usefixtures("blender_addon")


def test_rig_selected_mesh_in_a_centimetre_scene(makehuman, ref):
    v, f, *_ = makehuman
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.unit_settings.scale_length = 0.01            # one Blender unit is a centimetre
    me = bpy.data.meshes.new("artist_hand")
    me.from_pydata((rig.to_blender(v) * 100.0).tolist(), [], f.tolist())   # metres -> centimetre units
    ob = bpy.data.objects.new("artist_hand", me)
    scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    ob.select_set(True)
    assert bpy.ops.anatomic_hand.rig_selected(side="right") == {"FINISHED"}
    arm = bpy.data.objects[naming.full_name("AnatomicHand", "right")]
    assert arm[PROP_OWNER] == "right" and ob.parent == arm
    assert {b.name for b in arm.data.bones} == {bp.name for bp in rig.build_plan(ref).bones}
    assert {c.name for c in arm.data.collections} >= {"Arm", "Thumb", "Index", "Middle", "Ring", "Little"}
    pb = arm.pose.bones[naming.full_name("middle2", "right")]
    assert any(c.type == "LIMIT_ROTATION" for c in pb.constraints)
    assert ob.modifiers["Armature"].object == arm and len(ob.vertex_groups) > 20
    # a head in the scene's units sits where the backend put it (cm = mm / 10)
    head_bu = np.array(arm.matrix_world @ arm.data.bones[naming.full_name("proximal3", "right")].head_local)
    assert np.all(np.isfinite(head_bu)) and abs(np.linalg.norm(head_bu) - np.linalg.norm(v.mean(0)) / 10) < 60
    # the finger controls curl the artist's mesh
    before = deformed(ob)             # deformed() reads Blender units as metres: here 1 unit = 1 cm
    arm.anatomic_hand.curl_index = 1.0
    after = deformed(ob)
    assert np.abs(after - before).max() > 1000.0              # more than one centimetre: the index moved
    assert len(after) == len(v)
