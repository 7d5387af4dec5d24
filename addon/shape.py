"""Shape-model sliders on the rigged hand: one shape key per mode (one standard deviation, slider -3 ... +3)
on the skin and, driven by it, on every bone mesh; the armature's rest skeleton follows the slider values.

How the rig follows the shape: the model gives each shape its own joint centres (backend ``rig.shaped_rest_bones``).
:func:`sync_rig` rewrites the armature's rest bones for the current slider values (Edit mode, then back) and
re-seats the bone meshes and landmarks. In the interface a depsgraph handler notices a slider change and
runs it from a timer; headless scripts (no event loop, so no timers) call :func:`sync_rig` themselves, as
``anatomic-hand`` commands do. Pose channels are relative to the rest, so a posed hand keeps its pose. The
presets follow the shape too: where the model's presets' tuning at the slider values (backend
``preset_fit.ModelPresets``) differs from the controls', :func:`follow_presets` refits their drivers.

Everything stored in the .blend (custom property ``anatomic_hand_shape`` on the armature), so the sliders and
the rig keep working after the file is reopened, without the model file.
"""
from __future__ import annotations

import json

import bpy
from bpy.app.handlers import persistent
from mathutils import Matrix

from ..backend import naming
from ..backend.errors import AnatomicHandError
from .record import (PROP_OWNER, SHAPE_PROP, TUNING_PROP, hand_skeleton, refuse_personal_shape,
                     refuse_rigged_mesh)



def hand_parts(arm):
    """``(skin, bone meshes {bone name: object}, landmarks {name: empty})`` of an Anatomic Hand armature."""
    skin, bones, landmarks = None, {}, {}
    side = arm[PROP_OWNER]
    for ob in arm.children_recursive:
        if ob.type == "MESH" and any(m.type == "ARMATURE" and m.object == arm for m in ob.modifiers):
            skin = ob
        elif ob.parent_type == "BONE" and ob.type == "MESH":
            bones[ob.parent_bone] = ob
        elif ob.parent_type == "BONE" and ob.type == "EMPTY":
            name = naming.landmark_of_empty(ob.name)
            if name is not None:
                landmarks[naming.full_name(name, side)] = ob
    if skin is None:
        raise AnatomicHandError(f"{arm.name} has no skin mesh with an Armature modifier")
    return skin, bones, landmarks


def _set_keys(ob, names, basis, deltas, slider_range, driver_key=None, replaces=()):
    """Give the object the model's basis and one shape key per mode (``names``), replacing the keys named in
    ``replaces`` (a previous model's) or ``names``; every other key (the pose correctives, an artist's own) is
    kept, with its drivers, at the same offset from the new basis. With ``driver_key`` the mode keys are
    driven by the keys of the same name there (a bone mesh following the skin)."""
    import numpy as np

    from ..backend import rig

    me = ob.data
    n = len(me.vertices)
    positions = rig.key_positions(basis, deltas)
    kept = {}
    if me.shape_keys is not None:
        gone = set(names) | set(replaces)
        reference = me.shape_keys.reference_key
        old = np.empty(3 * n, np.float32)
        reference.data.foreach_get("co", old)
        for kb in list(me.shape_keys.key_blocks):
            if kb == reference:
                continue
            if kb.name in gone:
                ob.shape_key_remove(kb)
            else:
                co = np.empty(3 * n, np.float32)
                kb.data.foreach_get("co", co)
                kept[kb.name] = co.astype(float) - old
    flat = basis.astype("float32").ravel()
    me.vertices.foreach_set("co", flat)
    me.update()
    if me.shape_keys is None:
        ob.shape_key_add(name="Basis", from_mix=False)
    me.shape_keys.reference_key.data.foreach_set("co", flat)
    for name, offset in kept.items():
        me.shape_keys.key_blocks[name].data.foreach_set("co", (flat + offset).astype(np.float32))
    for k, name in enumerate(names):
        kb = ob.shape_key_add(name=name, from_mix=False)
        kb.data.foreach_set("co", positions[k].ravel())
        kb.slider_min, kb.slider_max = slider_range
        kb.value = 0.0
        if driver_key is not None:
            fc = kb.driver_add("value")
            fc.driver.type = "AVERAGE"
            var = fc.driver.variables.new()
            var.type = "SINGLE_PROP"
            var.targets[0].id_type = "KEY"
            var.targets[0].id = driver_key
            var.targets[0].data_path = f'key_blocks["{name}"].value'


def refuse_library_hand(arm, elsewhere: str):
    """Raise :class:`AnatomicHandError` before any work when what an operator changes is not editable here: a
    hand linked from a library, or a library override of one, keeps its meshes, bones and Action in the
    library (Blender skips keys on a linked Action with only a console warning, and a linked armature cannot
    enter Edit mode). ``elsewhere``: what to do in the library's file instead."""
    try:
        skin, bone_obs, _ = hand_parts(arm)
        meshes = (skin.data, *(ob.data for ob in bone_obs.values()))
    except AnatomicHandError:             # no skin (an artist removed it): what needs it says so itself
        meshes = ()
    action = arm.animation_data.action if arm.animation_data else None
    locked = [d for d in (arm.data, *meshes, action) if d is not None and not d.is_editable]
    if locked or not arm.is_editable:
        raise AnatomicHandError(f"{arm.name} (or its Action) comes from a library and its meshes, bones and keys "
                                f"cannot be changed here: {elsewhere}, or make it local (Object > Relations > Make "
                                f"Local)")


def add_shape_model(context, arm, model_path=None, model=None):
    """Load a shape model (a ``model.npz``, or the built-in one) onto a rigged hand, or put an already loaded
    ``model`` there (``model_path`` then only names its source). Object mode."""
    from ..backend import builtin, from_measurements, rig
    from ..backend.anatomy.reference import reference

    refuse_rigged_mesh(arm, "a shape model")
    refuse_personal_shape(arm)
    skin, bone_obs, lm_obs = hand_parts(arm)
    refuse_library_hand(arm, "load the shape model in the library's own file")
    side = arm[PROP_OWNER]
    if model is None:
        model = builtin.load(model_path, side)
    plan = rig.shape_key_plan(model, reference(side))
    labels = from_measurements.labels_of(model)      # kept in the built-in model; measured for another
    previous = tuple(arm[SHAPE_PROP]["key_names"]) if SHAPE_PROP in arm else ()
    _set_keys(skin, plan.key_names, plan.basis, plan.deltas, plan.slider_range, replaces=previous)
    key = skin.data.shape_keys
    for name, ob in bone_obs.items():
        if name in plan.bone_mesh_basis:
            _set_keys(ob, plan.key_names, plan.bone_mesh_basis[name], plan.bone_mesh_deltas[name],
                      plan.slider_range, driver_key=key, replaces=previous)
    lm_names = [n for n in plan.landmark_basis if n in lm_obs]
    arm[SHAPE_PROP] = {
        "source": str(model_path or "built-in synthetic population"),
        "key_names": list(plan.key_names),
        "labels": [m.label for m in labels],          # what each mode does (backend from_measurements.mode_labels)
        "shares": [m.share for m in labels],          # its fraction of the model's variance
        "skeleton_mean": plan.skeleton_mean.ravel().tolist(),
        "skeleton_modes": plan.skeleton_modes.ravel().tolist(),
        "landmark_names": lm_names,
        "landmark_basis": [float(x) for n in lm_names for x in plan.landmark_basis[n]],
        "landmark_deltas": [float(x) for n in lm_names for x in plan.landmark_deltas[n].ravel()],
        "presets": json.dumps(model.presets),          # how the presets follow the shape (preset_fit.ModelPresets)
        "applied": [],
    }
    sync_rig(context, arm, force=True)
    return skin


def shape_values(arm):
    """Current slider values (standard deviations), in mode order."""
    skin, _, _ = hand_parts(arm)
    blocks = skin.data.shape_keys.key_blocks
    return [float(blocks[n].value) if n in blocks else 0.0 for n in arm[SHAPE_PROP]["key_names"]]


def set_shape_values(arm, values):
    skin, _, _ = hand_parts(arm)
    names = list(arm[SHAPE_PROP]["key_names"])
    blocks = skin.data.shape_keys.key_blocks if skin.data.shape_keys else {}
    missing = [name for name in names if name not in blocks]
    if missing:
        raise AnatomicHandError(f"{skin.name} has lost {len(missing)} of its shape model's {len(names)} shape keys "
                                f"({missing[0]}{', ...' if len(missing) > 1 else ''}): press Built-in Model (or "
                                f"load the model again) to give them back")
    for k, name in enumerate(names):
        blocks[name].value = float(values[k]) if k < len(values) else 0.0


def _arrays(data, name, shape):
    import numpy as np

    return np.asarray(data[name], float).reshape(shape)


def sync_rig(context, arm, force=False) -> bool:
    """Give the armature the rest skeleton (and the finger controls the presets) of the current slider values;
    True when it changed anything.

    Switches the armature into Edit mode and back (restoring the active object and its mode); may not be
    called while the armature is being edited. Leaving Edit mode makes Blender rebuild the scene's relations
    and evaluate it again, which is most of the time this takes; the bones are written with one
    ``foreach_set`` per attribute, and the bone meshes and landmarks are seated before leaving, so that one
    evaluation covers them too.
    """
    from ..backend import rig

    data = arm.get(SHAPE_PROP)
    if data is None:
        return False
    z = shape_values(arm)
    if not force and list(data["applied"]) == z:
        return False
    if arm.mode == "EDIT":
        return False
    skel = hand_skeleton(arm)
    K = len(data["key_names"])
    rest = rig.shaped_rest_bones(skel, _arrays(data, "skeleton_mean", (-1, 18)),
                                 _arrays(data, "skeleton_modes", (K, -1, 18)), z)
    index = {name: i for i, name in enumerate(rest.names)}
    _, bone_obs, lm_obs = hand_parts(arm)
    names = list(data["landmark_names"])
    landmarks = rig.shaped_points(_arrays(data, "landmark_basis", (len(names), 3)),
                                  _arrays(data, "landmark_deltas", (len(names), K, 3)).transpose(1, 0, 2),
                                  z) if names else []
    view_layer = context.view_layer
    previous, previous_mode = view_layer.objects.active, arm.mode
    if previous is not None and previous is not arm and previous.mode != "OBJECT":
        bpy.ops.object.mode_set(mode="OBJECT")
    view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        _write_rest(arm.data.edit_bones, rest, index)
        for name, ob in bone_obs.items():
            if name in index:
                ob.matrix_parent_inverse = Matrix(rest.tail_inverses[index[name]])
        for n, p in zip(names, landmarks):
            ob = lm_obs[n]
            ob.matrix_parent_inverse = Matrix(rest.tail_inverses[index[ob.parent_bone]])
            ob.location = tuple(p)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    data["applied"] = z
    follow_presets(arm, z)
    view_layer.objects.active = previous if previous is not None else arm
    if previous is arm and previous_mode != "OBJECT":
        bpy.ops.object.mode_set(mode=previous_mode)
    return True


def follow_presets(arm, z) -> bool:
    """Give the finger controls the presets' tuning of the shape ``z`` (the model's, as the backend's
    ``preset_fit.ModelPresets.at`` gives it) when it differs from theirs; True when the drivers were refitted."""
    from ..backend import preset_fit
    from ..backend.control_drivers import Tuning
    from .properties import controls_on, has_controls, install_controls, switch_controls

    tuning = preset_fit.ModelPresets.from_record(json.loads(arm[SHAPE_PROP].get("presets", "{}"))).at(z)
    current = Tuning.from_record(json.loads(arm[TUNING_PROP]) if TUNING_PROP in arm else None)
    if tuning == current:
        return False
    if tuning == Tuning():
        del arm[TUNING_PROP]
    else:
        arm[TUNING_PROP] = json.dumps(tuning.record())      # a hand given its controls later reads it there
    if not has_controls(arm):
        return False
    on = controls_on(arm)            # off while a muscle bake's Action moves the digits: kept off
    install_controls(arm)
    switch_controls(arm, on)
    return True


def _write_rest(edit_bones, rest, index):
    """Set head, tail and rest matrix of every edit bone that ``rest`` names (the others keep theirs), in that
    order: the matrix keeps the length from head to tail and sets the roll. Edit mode."""
    import numpy as np

    n = len(edit_bones)
    heads, tails = np.empty((n, 3), np.float32), np.empty((n, 3), np.float32)
    matrices = np.empty((n, 4, 4), np.float32)            # Blender's flat layout: column after column
    edit_bones.foreach_get("head", heads.ravel())
    edit_bones.foreach_get("tail", tails.ravel())
    edit_bones.foreach_get("matrix", matrices.ravel())
    ours = [(k, index[eb.name]) for k, eb in enumerate(edit_bones) if eb.name in index]
    if not ours:
        return
    k, i = (np.array(c) for c in zip(*ours))
    heads[k], tails[k] = rest.heads[i], rest.tails[i]
    matrices[k] = rest.matrices[i].transpose(0, 2, 1)
    edit_bones.foreach_set("head", heads.ravel())
    edit_bones.foreach_set("tail", tails.ravel())
    edit_bones.foreach_set("matrix", matrices.ravel())


def shaped_armatures(scene):
    return [ob for ob in scene.objects if ob.type == "ARMATURE" and SHAPE_PROP in ob]


_pending = {"scheduled": False}


def _deferred_sync():
    _pending["scheduled"] = False
    context = bpy.context
    if context.scene is None:
        return None
    for arm in shaped_armatures(context.scene):
        try:
            sync_rig(context, arm)
        except (AnatomicHandError, RuntimeError):
            pass  # the armature is in a state that cannot be edited now; the next change tries again
    return None


@persistent
def on_depsgraph_update(scene, depsgraph):
    """Schedule a rig rebuild when a shape slider has moved (see the module docstring)."""
    if _pending["scheduled"] or bpy.app.background:
        return
    for arm in shaped_armatures(scene):
        try:
            changed = list(arm[SHAPE_PROP]["applied"]) != shape_values(arm)
        except (AnatomicHandError, KeyError, AttributeError):
            continue
        if changed:
            _pending["scheduled"] = True
            bpy.app.timers.register(_deferred_sync, first_interval=0.05)
            return


def register():
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)


def unregister():
    if on_depsgraph_update in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.remove(on_depsgraph_update)


def fit_shape_to_mesh(context, arm, mesh_object):
    """Set the sliders to a mesh in the reference topology (its projection onto the shape keys, after a rigid
    alignment) and rebuild the rig; returns the backend's Projection (residual in metres)."""
    import numpy as np

    from ..backend import shape_model

    skin, _, _ = hand_parts(arm)
    me = mesh_object.data
    n = len(skin.data.vertices)
    if len(me.vertices) != n:
        raise AnatomicHandError(f"{mesh_object.name} has {len(me.vertices)} vertices; a registered mesh of this "
                                f"hand has {n} (registered.ply or normalised.ply from anatomic-hand fit)")
    blocks = skin.data.shape_keys.key_blocks
    names = arm[SHAPE_PROP]["key_names"]
    basis = np.empty(3 * n, np.float32)
    blocks["Basis"].data.foreach_get("co", basis)
    keys = np.empty((len(names), 3 * n), np.float32)
    for k, name in enumerate(names):
        blocks[name].data.foreach_get("co", keys[k])
    co = np.empty(3 * n, np.float32)
    me.vertices.foreach_get("co", co)
    world = np.array(mesh_object.matrix_world)
    p = shape_model.project_from_keys(basis.reshape(n, 3), keys.reshape(len(names), n, 3), co.reshape(n, 3), world)
    set_shape_values(arm, p.z.tolist())
    sync_rig(context, arm)
    return p
