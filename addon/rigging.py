"""Rig Selected Mesh: an artist's own hand mesh gets the anatomical armature of "Add > Anatomic Hand" (names,
collections, limits, twist chain, finger controls), fitted to it by the backend (:mod:`..backend.rigging`),
with heat-diffusion weights computed on the mesh itself. The scene's unit scale is respected.

Contract: Object mode; the mesh object keeps its data and its place, gets vertex groups, an Armature modifier
and the new armature as parent.
"""
from __future__ import annotations

import bpy

from ..backend import naming
from ..backend.errors import AnatomicHandError
from .build import build_armature
from .record import PROP_OWNER, RIGGED_MESH_PROP


def mesh_points_mm(context, ob, data=None):
    """World vertex positions of a mesh object in the backend's frame and millimetres, and its triangles: of its
    own mesh, or of ``data`` (the object's evaluated mesh, with its shape keys and modifiers)."""
    import numpy as np

    from ..backend import rig

    me = ob.data if data is None else data
    me.calc_loop_triangles()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    tris = np.empty(len(me.loop_triangles) * 3, np.int64)
    me.loop_triangles.foreach_get("vertices", tris)
    if not len(tris):
        raise AnatomicHandError(f"{ob.name} has no faces")
    world = rig.transform_points(co.reshape(-1, 3), [list(r) for r in ob.matrix_world])
    metres = world * context.scene.unit_settings.scale_length
    return rig.from_blender(metres), tris.reshape(-1, 3)


def apply_rig(context, ob, rigged, vertices_mm):
    """Build the armature of a backend rigging result and bind the mesh object to it; returns the armature and
    what became of an earlier rig of the mesh (:func:`_retire`: "" when there was none or it was removed)."""
    from ..backend import io, rig

    bones, groups = rig.mesh_rig_plan(rigged.skeleton, rigged.weights, vertices_mm)
    side = rigged.side
    plan = rig.RigPlan(side=side, armature_name=naming.full_name(naming.ARMATURE, side),
                       skin_name=ob.name, skin_vertices=None, skin_faces=None, bones=tuple(bones),
                       vertex_groups=groups, skeleton_record=io.skeleton_record(rigged.skeleton),
                       preset_tuning=rigged.tuning.record())
    collection = ob.users_collection[0] if ob.users_collection else context.scene.collection
    if context.object is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    arm = build_armature(context, plan, collection)
    s = 1.0 / context.scene.unit_settings.scale_length
    arm.scale = (s, s, s)
    context.view_layer.update()       # the parent inverse below must see the scaled armature, not the stale one
    for name, (ids, weights) in groups.items():
        old = ob.vertex_groups.get(name)
        if old is not None:
            ob.vertex_groups.remove(old)
        vg = ob.vertex_groups.new(name=name)
        for i, w in zip(ids.tolist(), weights.tolist()):
            vg.add([i], w, "REPLACE")
    for mod in [m for m in ob.modifiers if m.type == "ARMATURE"]:
        ob.modifiers.remove(mod)
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    mod.use_vertex_groups = True
    ob.modifiers.move(len(ob.modifiers) - 1, 0)     # first: it deforms the mesh itself, before a subdivision
    # the armature takes the mesh's place in the scene's hierarchy (its parent, or a parent bone; an earlier rig
    # of this mesh passes on its own place), keeping where it is; the mesh then follows the armature
    old = ob.parent
    if old is not None and old.type == "ARMATURE" and RIGGED_MESH_PROP in old:     # (the mesh renamed since, too)
        place = (old.parent, old.parent_type, old.parent_bone)
    else:
        place = (old, ob.parent_type, ob.parent_bone)
    if place[0] is not None:
        here = arm.matrix_world.copy()
        arm.parent, arm.parent_type = place[0], place[1]
        if place[1] == "BONE":
            arm.parent_bone = place[2]
        arm.matrix_world = here
        context.view_layer.update()
    world = ob.matrix_world.copy()
    ob.parent, ob.parent_type = arm, "OBJECT"
    ob.matrix_parent_inverse = arm.matrix_world.inverted()
    ob.matrix_world = world
    arm[RIGGED_MESH_PROP] = ob.name
    arm[PROP_OWNER] = side
    context.view_layer.objects.active = arm
    return arm, (_retire(old, arm) if old is not None and RIGGED_MESH_PROP in old else "")


def _retire(old, new) -> str:
    """An earlier rig of a mesh that was rigged again: removed (and ``new`` given its name) when it is as the
    add-on made it, so nothing would be lost; else kept and named in a sentence for the artist (its animation
    no longer moves the mesh). Returns that sentence ("" when removed). As made: no Action, no children, the
    same drivers and bone constraints as the new rig (the same code makes both), and nothing else in the file
    pointing at it (another mesh's Armature modifier, a constraint's or a driver's target)."""
    if _as_made(old, new):
        name, data = old.name, old.data
        bpy.data.objects.remove(old)
        if data is not None and data.users == 0:
            bpy.data.armatures.remove(data)
        new.name = name
        return ""
    return (f"the earlier rig {old.name} is kept (it has animation, constraints or drivers of its own, or other "
            f"objects use it) but no longer deforms the mesh: move what it holds to the new rig, or delete it")


def _as_made(old, new) -> bool:
    """Whether the earlier rig ``old`` holds nothing the new rig ``new`` lacks (:func:`_retire`)."""
    if old.library is not None or old.override_library is not None or old.children:
        return False
    if old.animation_data is not None and old.animation_data.action is not None:
        return False
    def drivers(ob):
        return sorted((d.data_path, d.array_index) for d in ob.animation_data.drivers) if ob.animation_data else []

    def constraints(ob):
        return sorted((pb.name, c.type, c.name) for pb in ob.pose.bones for c in pb.constraints)

    if drivers(old) != drivers(new) or constraints(old) != constraints(new) or old.constraints:
        return False
    users = bpy.data.user_map(subset={old})[old]
    return all(isinstance(u, (bpy.types.Collection, bpy.types.Scene)) or u in (old, old.data) for u in users)


def rig_selected(context, ob, side="auto", landmarks=None):
    """Fit, weight and bind a selected mesh object (see the module docstring): ``(armature, the backend's
    rigging result, what became of an earlier rig of the mesh)``."""
    from ..backend import rigging

    if ob is None or ob.type != "MESH":
        raise AnatomicHandError("select the hand mesh to rig")
    v, f = mesh_points_mm(context, ob)
    rigging.check_scene_size(v, context.scene.unit_settings.scale_length)
    rigged = rigging.rig_mesh(v, f, landmarks, side=side)
    arm, replaced = apply_rig(context, ob, rigged, v)
    return arm, rigged, replaced

