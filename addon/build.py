"""Write a backend :class:`~..backend.rig.RigPlan` into Blender. The only code that touches bpy data for
"Add > Anatomic Hand" and ``anatomic-hand blend``; every number comes from the plan.

Contract: call in Object mode with a scene; creates one collection holding the armature, the skin, and
optionally the bone meshes and landmark empties; leaves Object mode active and the armature selected.
"""
from __future__ import annotations

import json

import bpy
from mathutils import Matrix

from ..backend import naming
from .record import CORRECTIVES_PROP, PROP_OWNER, SKELETON_PROP, TUNING_PROP


def _matrix(rows):
    return Matrix([list(r) for r in rows])


def build_armature(context, plan, collection):
    """Creates the armature object with bones, collections, limits and twist constraints.
    Switches to Edit mode and back to Object mode."""
    data = bpy.data.armatures.new(plan.armature_name)
    arm = bpy.data.objects.new(plan.armature_name, data)
    collection.objects.link(arm)
    arm[PROP_OWNER] = plan.side
    if plan.skeleton_record:
        arm[SKELETON_PROP] = plan.skeleton_record
    if plan.preset_tuning:
        arm[TUNING_PROP] = json.dumps(plan.preset_tuning)
    context.view_layer.objects.active = arm
    arm.select_set(True)
    bcolls = {}
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for bp in plan.bones:
            eb = data.edit_bones.new(bp.name)
            eb.head, eb.tail = bp.head, bp.tail
            eb.matrix = _matrix(bp.matrix)
            eb.use_deform = bp.deform
            if bp.parent:
                eb.parent = data.edit_bones[bp.parent]
                eb.use_connect = False
            if bp.collection not in bcolls:
                bcolls[bp.collection] = data.collections.new(bp.collection)
            bcolls[bp.collection].assign(eb)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    root = plan.bones[0].name
    for bp in plan.bones:
        pb = arm.pose.bones[bp.name]
        pb.rotation_mode = "YXZ"
        if bp.name != root:
            pb.lock_location = (True, True, True)
        pb.lock_scale = (True, True, True)
        if bp.copy_rotation_from:
            c = pb.constraints.new("COPY_ROTATION")
            c.target, c.subtarget = arm, bp.copy_rotation_from
            c.owner_space = c.target_space = "LOCAL"
            c.mix_mode = "REPLACE"
            c.influence = bp.copy_rotation_influence
            pb.lock_rotation = (True, True, True)
            continue
        if bp.name == root:
            continue
        c = pb.constraints.new("LIMIT_ROTATION")
        c.name = "Anatomic limits"
        c.owner_space = "LOCAL"
        c.euler_order = "YXZ"
        for k, axis in enumerate("xyz"):
            lim = bp.limits[k]
            lo, hi = lim if lim is not None else (0.0, 0.0)
            setattr(c, f"use_limit_{axis}", True)
            setattr(c, f"min_{axis}", lo)
            setattr(c, f"max_{axis}", hi)
            pb.lock_rotation[k] = lim is None
            setattr(pb, f"lock_ik_{axis}", lim is None)
            if lim is not None:
                setattr(pb, f"use_ik_limit_{axis}", True)
                setattr(pb, f"ik_min_{axis}", lo)
                setattr(pb, f"ik_max_{axis}", hi)
    if plan.skeleton_record:
        from .properties import install_controls

        install_controls(arm)        # the keyable finger controls, on this rig's own skeleton
    return arm


def _new_mesh(name, vertices, faces):
    """A smooth-shaded mesh datablock from plan arrays."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(vertices.tolist(), [], faces.tolist())
    me.update()
    me.shade_smooth()
    return me


def build_skin(plan, arm, collection):
    me = _new_mesh(plan.skin_name, plan.skin_vertices, plan.skin_faces)
    ob = bpy.data.objects.new(plan.skin_name, me)
    collection.objects.link(ob)
    ob.parent = arm
    for name, (ids, weights) in plan.vertex_groups.items():
        vg = ob.vertex_groups.new(name=name)
        for i, w in zip(ids.tolist(), weights.tolist()):
            vg.add([i], w, "REPLACE")
    mod = ob.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    mod.use_vertex_groups = True
    mod.use_deform_preserve_volume = False
    if plan.correctives is not None:
        build_correctives(ob, arm, plan.correctives)
    return ob


def build_correctives(ob, arm, plan):
    """The corrective shape keys of a :class:`~..backend.rig.CorrectiveKeyPlan` on the skin ``ob`` (a Basis
    first if it has none), each driven by its bone's local rotation channel (a combination key: the sum of
    several bones' channels) through an F-curve of linear segments: a plain driver (no Python expression), so
    the rig deforms the same with the add-on disabled and in any tool that reads shape keys and drivers. Their
    names are kept on the armature (``CORRECTIVES_PROP``)."""
    import numpy as np

    me = ob.data
    if me.shape_keys is None:
        ob.shape_key_add(name="Basis", from_mix=False)
    basis = np.empty(3 * len(me.vertices), np.float32)
    me.shape_keys.reference_key.data.foreach_get("co", basis)
    basis = basis.reshape(-1, 3).astype(float)
    for key in plan.keys:
        kb = ob.shape_key_add(name=key.name, from_mix=False)
        kb.data.foreach_set("co", (basis + key.deltas).astype(np.float32).ravel())
        kb.slider_min, kb.slider_max = 0.0, 1.0
        kb.value = 0.0
        fc = kb.driver_add("value")
        driver = fc.driver
        driver.type = "SUM"
        for bone, channel in key.channels:     # one channel, or a combination key's several
            var = driver.variables.new()
            var.type = "TRANSFORMS"
            target = var.targets[0]
            target.id = arm
            target.bone_target = bone
            target.transform_type = "ROT_" + "XYZ"[channel]
            target.transform_space = "LOCAL_SPACE"
            target.rotation_mode = "YXZ"
        for m in list(fc.modifiers):      # a new driver's F-curve maps through a Generator; the points do instead
            fc.modifiers.remove(m)
        fc.keyframe_points.add(len(key.points))
        for point, (angle, value) in zip(fc.keyframe_points, key.points):
            point.co = (angle, value)
        fc.update()                       # sorts the points (and resets their interpolation): set it after
        for point in fc.keyframe_points:
            point.interpolation = "LINEAR"
        fc.extrapolation = "CONSTANT"
    arm[CORRECTIVES_PROP] = [key.name for key in plan.keys]


def _parent_to_bone(ob, arm, bp):
    ob.parent = arm
    ob.parent_type = "BONE"
    ob.parent_bone = bp.name
    ob.matrix_parent_inverse = _matrix(bp.tail_inverse)


def _child_collection(collection, base, side):
    sub = bpy.data.collections.new(naming.full_name(base, side))
    collection.children.link(sub)
    return sub


def build_bone_meshes(plan, arm, collection):
    by_name = {bp.name: bp for bp in plan.bones}
    sub = _child_collection(collection, naming.BONE_MESHES, plan.side)
    out = []
    for name, (v, f) in plan.bone_meshes.items():
        me = _new_mesh(name, v, f)
        ob = bpy.data.objects.new(naming.bone_mesh(naming.split_name(name)[0], plan.side), me)
        sub.objects.link(ob)
        _parent_to_bone(ob, arm, by_name[name])
        out.append(ob)
    return out


def build_landmarks(plan, arm, collection):
    by_name = {bp.name: bp for bp in plan.bones}
    sub = _child_collection(collection, naming.LANDMARK_EMPTIES, plan.side)
    out = []
    for name, (pos, bone) in plan.landmarks.items():
        e = bpy.data.objects.new(naming.landmark_empty(name, plan.side), None)
        e.empty_display_type = "SPHERE"
        e.empty_display_size = 0.002
        sub.objects.link(e)
        _parent_to_bone(e, arm, by_name[bone])
        e.location = tuple(pos)
        out.append(e)
    return out


def build_hand(context, plan, progress=None):
    """Create the whole hand from a plan; returns the armature object."""
    step = progress or (lambda fraction: None)
    if context.object is not None and context.object.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    collection = bpy.data.collections.new(naming.full_name(naming.ARMATURE, plan.side))
    context.scene.collection.children.link(collection)
    arm = build_armature(context, plan, collection)
    step(0.4)
    build_skin(plan, arm, collection)
    step(0.7)
    if plan.bone_meshes:
        build_bone_meshes(plan, arm, collection)
    if plan.landmarks:
        build_landmarks(plan, arm, collection)
    step(1.0)
    context.view_layer.objects.active = arm
    return arm


def build_personal_hand(context, ref, with_bones=True, correctives=False):
    """Build a personal hand (a warped or measured :class:`~..backend.anatomy.reference.Reference`) rigged and
    weighted, its presets fitted to its skin (:func:`..backend.preset_fit.for_reference`), with its reference
    layout written beside the .blend for Bake Muscles (``REFERENCE_PROP``); returns the armature and the presets'
    report.
    The layout is written first, into a folder of its own, so a write that fails (a read-only folder) leaves
    nothing in the scene. ``correctives``: with the pose correctives as bone-driven
    shape keys, the built-in hand's carried onto this skin (``True``: all of them, built at first use; or the
    built-in hand's :class:`~..backend.correctives.Correctives` of some DOFs), else plain linear blend
    skinning (``False``)."""
    import uuid

    from ..backend import correctives as C
    from ..backend import preset_fit, rig
    from ..backend.reference_files import write_reference
    from .files import cache_folder
    from .record import REFERENCE_PROP

    corr = None if not correctives else C.for_hand(ref, None if correctives is True else correctives)
    presets = preset_fit.for_reference(ref)         # its proportions and rest bend are not the built-in hand's
    plan = rig.build_plan(ref, with_bones=with_bones, with_landmarks=False, correctives=corr, tuning=presets[0])
    folder = cache_folder() / f"{bpy.path.clean_name(plan.armature_name)}_{uuid.uuid4().hex[:8]}_reference"
    write_reference(ref, folder, presets=presets)
    arm = build_hand(context, plan)
    arm[REFERENCE_PROP] = str(folder)
    return arm, presets[1]


def presets_record(report: dict) -> dict:
    """A personal hand's presets (a :func:`..backend.preset_fit.fit_tuning` report) for the hand's record and
    the operator's report: ``meet_limits``, and in words what those short of their limits miss."""
    from ..backend import preset_fit

    said = preset_fit.sentences(report)
    return {"meet_limits": not said,
            "said": "; ".join(said) if said else "its presets, fitted to its skin, meet their limits"}


def set_pose_euler(arm, eulers: dict):
    """Write ``{bone name: (x, y, z)}`` Euler angles (YXZ mode) onto pose bones (a digit bone's channels that
    the finger controls drive follow the controls while they are on: :mod:`.properties`)."""
    for name, e in eulers.items():
        pb = arm.pose.bones.get(name)
        if pb is not None:
            pb.rotation_mode = "YXZ"
            pb.rotation_euler = e
