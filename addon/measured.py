"""The survey's measurements in Blender. *Hand from Measurements*: the built-in shape model's most likely hand
given the survey measurements a person typed (:mod:`..backend.from_measurements`), built rigged and weighted
like "Add > Anatomic Hand" from its personal reference, which Bake Muscles then simulates. *Measure Hand*:
the measurements of a hand in the scene (:mod:`..backend.measure`), as ``anatomic-hand measure`` takes them.

Contract: call with a scene, in any mode (the build switches the active object to Object mode first);
the backend solves and refuses before anything in the scene changes. Adds one hand collection.
"""
from __future__ import annotations

import bpy

from .record import MEASURED_PROP, PROP_OWNER, is_hand


def hand_from_measurements(context, asked: dict, side="right", with_bones=True, correctives=False):
    """Build the hand of the columns ``asked`` (column -> mm); returns ``(armature, backend MeasuredHand)``.
    ``correctives``: as :func:`.build.build_personal_hand` takes them."""
    from ..backend import from_measurements
    from .build import build_personal_hand, presets_record

    hand, ref = from_measurements.measured_hand(asked, side)
    arm, presets = build_personal_hand(context, ref, with_bones, correctives)
    arm[MEASURED_PROP] = {"asked": dict(hand.asked), "measured": dict(hand.measured),
                          "distance_from_mean_sd": hand.norm_sd, "presets": presets_record(presets)}
    return arm, hand


def measured_mesh(context, ob):
    """The mesh a Measure Hand measures for the active object ``ob``: a hand armature's skin (or the artist's
    mesh it rigs), or a mesh object itself; with the hand's side (None: found from the mesh)."""
    from ..backend.errors import AnatomicHandError
    from .shape import hand_parts

    if is_hand(ob):
        # the skin, or the artist's mesh it rigs: the mesh its Armature modifier deforms (whatever its name now)
        try:
            mesh = hand_parts(ob)[0]
        except AnatomicHandError:
            mesh = next((o for o in bpy.data.objects if o.type == "MESH" and
                         any(m.type == "ARMATURE" and m.object == ob for m in o.modifiers)), None)
        if mesh is None:
            raise AnatomicHandError(f"{ob.name} deforms no mesh (none has an Armature modifier for it): select the "
                                    f"hand mesh to measure it")
        return mesh, ob, str(ob[PROP_OWNER])
    if ob is not None and ob.type == "MESH":
        arm = ob.find_armature()
        return ob, arm, (str(arm[PROP_OWNER]) if arm is not None and is_hand(arm) else None)
    raise AnatomicHandError("select a hand armature or a hand mesh to measure")


def measure_hand(context, ob) -> dict:
    """The survey's measurements (``anatomic-hand measure``'s document) of the hand of the active object
    ``ob`` in its rest pose with its current shape (shape keys), the armature's pose left out; stored on the
    object as MEASURED_PROP's ``"measure"`` entry when anything could be measured."""
    from ..backend import measure
    from .files import CACHE_MODIFIER
    from .rigging import mesh_points_mm

    mesh, arm, side = measured_mesh(context, ob)
    rest = arm is not None and arm.data.pose_position != "REST"
    # a muscle bake's cache replaces the posed skin frame by frame: off while the rest pose is measured
    baked = [m for m in mesh.modifiers if m.name == CACHE_MODIFIER and m.show_viewport]
    for m in baked:
        m.show_viewport = False
    if rest:
        arm.data.pose_position = "REST"
    if rest or baked:
        context.view_layer.update()
    try:
        evaluated = mesh.evaluated_get(context.evaluated_depsgraph_get())
        try:
            vertices, tris = mesh_points_mm(context, mesh, evaluated.to_mesh())
        finally:
            evaluated.to_mesh_clear()
    finally:
        for m in baked:
            m.show_viewport = True
        if rest:
            arm.data.pose_position = "POSE"
        if rest or baked:
            context.view_layer.update()
    m = measure.measure(vertices, tris, side=side or "auto")
    doc = measure.document(m, mesh.name)
    if not doc["measurements"]:
        return doc                      # the operator says why; nothing is stored
    old = ob.get(MEASURED_PROP)
    record = old.to_dict() if hasattr(old, "to_dict") else {}
    record["measure"] = {"units": "mm", "values": doc["measurements"], "not_measured": doc["not_measured"],
                         "notes": "; ".join(doc["notes"]), "landmarks_from": doc["landmarks_from"],
                         "side": doc["side"]}
    ob[MEASURED_PROP] = record
    return doc
