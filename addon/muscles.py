"""Muscles in Blender: one keyframeable contraction slider per pseudo muscle (``Object.anatomic_hand_muscles``),
and "Bake Muscles", which simulates the keyed contractions with the backend (:mod:`..backend.muscles`) and
writes the bones' rotations as keyframes into an Action and the skin into a point cache read by a Mesh Cache
modifier.

:class:`MuscleBake` does the work frame by frame, so the modal operator can show progress and be cancelled
(nothing is left behind then); :func:`bake_muscles` runs it to the end (headless use).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy

from ..backend import naming
from ..backend.errors import AnatomicHandError
from ..backend.muscles import table
from ..backend.muscles.keys import MAX_FRAMES
from .files import CACHE_MODIFIER, cache_folder
from .record import (BAKE_PROP, CORRECTIVES_PROP, GRIDS_PROP, MUSCLE_PROP, hand_reference,
                     refuse_rigged_mesh)

GROUPS = ("Wrist",) + tuple(naming.DIGIT_NAMES[d].capitalize() for d in naming.DIGITS)


def group_of(m) -> str:
    return "Wrist" if m.digit is None else naming.DIGIT_NAMES[m.digit].capitalize()


def _make_group_class():
    annotations = {m.id: bpy.props.FloatProperty(
        name=m.name, min=0.0, max=1.0, default=0.0, subtype="FACTOR",
        description=f"Contraction of the {m.name} (0 relaxed, 1 fully contracted); keyframe it to animate")
        for m in table.PSEUDO_MUSCLES}
    return type("AnatomicHandMuscles", (bpy.types.PropertyGroup,), {"__annotations__": annotations})


AnatomicHandMuscles = _make_group_class()


def keyed_contractions(arm) -> dict:
    """``{muscle id: [(frame, value), ...]}`` from the sliders' F-curves; unkeyed sliders that are not 0 count
    as one key at the scene's start frame."""
    out = {}
    action = arm.animation_data.action if arm.animation_data else None
    fcurves = _fcurves(action) if action is not None else []
    prefix = f"{MUSCLE_PROP}."
    for fc in fcurves:
        if fc.data_path.startswith(prefix):
            mid = fc.data_path[len(prefix):]
            out[mid] = [(float(k.co[0]), float(min(max(k.co[1], 0.0), 1.0))) for k in fc.keyframe_points]
    props = getattr(arm, MUSCLE_PROP)
    start = bpy.context.scene.frame_start
    for m in table.PSEUDO_MUSCLES:
        if m.id not in out and getattr(props, m.id) > 0:
            out[m.id] = [(float(start), float(getattr(props, m.id)))]
    return out


def _fcurves(action):
    """F-curves of an action (Blender 4.4+ layered actions keep them in channel bags)."""
    if hasattr(action, "fcurves") and len(action.fcurves):
        return list(action.fcurves)
    out = []
    for layer in getattr(action, "layers", []):
        for strip in layer.strips:
            for bag in getattr(strip, "channelbags", []):
                out.extend(bag.fcurves)
    return out


def painted_grids(arm) -> dict:
    """The muscles painted on this hand: id -> grid document (geometric.MuscleGrid.to_dict)."""
    data = arm.get(GRIDS_PROP)
    return {} if data is None else {k: dict(v) for k, v in data.items()}


def muscle_grids(arm, ref, grids):
    """The hand's geometric muscles: its reference's (or the built-in nine), with painted ones replacing or
    adding to them."""
    from ..backend.muscles import geometric

    base = list(grids) if grids else list(geometric.reference_grids(ref.skeleton, ref.low_vertices, ref.low_faces))
    painted = painted_grids(arm)
    names = ref.skeleton.base_names + ref.skeleton.names
    extra = [geometric.grid_from_dict(k, {kk: (list(map(list, vv)) if kk == "grid" else vv) for kk, vv in d.items()},
                                      len(ref.low_vertices), names) for k, d in painted.items()]
    return tuple([g for g in base if g.id not in painted] + extra)


def paint_muscle(context, arm, skin, muscle_id, rows=6, cols=3, thickness_mm=(2.0, 6.0), skin_distance_mm=1.0):
    """Make the selected skin vertices a geometric muscle driven by the pseudo muscle ``muscle_id``. Object or
    Edit mode on the skin; stores the grid on the armature (replacing one of the same id)."""
    import numpy as np

    from ..backend import rig
    from ..backend.muscles import animate, geometric

    if muscle_id not in table.BY_ID:
        raise AnatomicHandError(f"unknown muscle {muscle_id!r}")
    was_edit = skin.mode == "EDIT"
    if was_edit:
        bpy.ops.object.mode_set(mode="OBJECT")
    sel = np.zeros(len(skin.data.vertices), bool)
    skin.data.vertices.foreach_get("select", sel)
    co = np.empty(3 * len(skin.data.vertices))
    skin.data.vertices.foreach_get("co", co)
    if was_edit:
        bpy.ops.object.mode_set(mode="EDIT")
    if sel.sum() < 3:
        raise AnatomicHandError("select at least three vertices of the hand's skin (Edit mode) to paint a muscle")
    ref, _ = hand_reference(arm)
    mech = animate.mechanical_skin(ref)
    pts = rig.from_blender(co.reshape(-1, 3)[sel])
    g = geometric.grid_from_selection(muscle_id, mech.vertices, mech.faces, pts, mech.weights, ref.skeleton, rows,
                                      cols, thickness_mm, skin_distance_mm)
    data = painted_grids(arm)
    data[muscle_id] = g.to_dict()
    arm[GRIDS_PROP] = data
    return g


def _cache_path(arm) -> Path:
    """A new point cache's file: each bake its own (another file's bake, or the bake an undo goes back to,
    keeps its cache; :mod:`.files` keeps them beside the .blend)."""
    import uuid

    return cache_folder() / f"{bpy.path.clean_name(arm.name)}_{uuid.uuid4().hex[:8]}_skin.pc2"


def _drop_earlier_bake(arm, bone_names, first: float, last: float):
    """Remove the keys an earlier bake left on the bones' rotations outside this bake's frames ``first`` to
    ``last`` (a re-bake over a shorter range kept them, and the bones went on moving where the new cache
    ended): only on the frames the earlier bake keyed (its record), and only in the Action it keyed them in,
    so an artist's keys on other frames, or in an Action assigned since, stay. A baked key the artist edited
    on those frames goes with the bake it belonged to."""
    before = arm.get(BAKE_PROP)
    action = arm.animation_data.action
    if not before or "frame_start" not in before or before.get("action") != action.name:
        return
    baked = {float(f) for f in range(round(before["frame_start"]), round(before["frame_end"]) + 1)}
    paths = {f'pose.bones["{name}"].rotation_euler' for name in bone_names}
    for fc in _fcurves(action):
        if fc.data_path in paths:
            stale = [k for k in fc.keyframe_points if k.co[0] in baked and not first <= k.co[0] <= last]
            for k in reversed(stale):
                fc.keyframe_points.remove(k, fast=True)
            if stale:
                fc.update()


MAX_BAKE_FRAMES = MAX_FRAMES          # the longest bake (frames), as the command line's animate


@dataclass(frozen=True)
class BakedFrame:
    """What a bake keeps of a simulated frame: its number, joint angles, and its skin (mm) only when the
    contact measure reads it (the rest went to the point cache's file)."""

    frame: float
    angles: object
    high: object = None


class MuscleBake:
    """One bake of an armature's keyed contractions over the scene's frame range (see the module doc)."""

    def __init__(self, context, arm, frames=None):
        from ..backend import io
        from ..backend.muscles import animate, keys

        from .shape import hand_parts, refuse_library_hand

        refuse_rigged_mesh(arm, "a muscle bake")
        refuse_library_hand(arm, "bake it in the library's own file")
        self.arm = arm
        self.scene = context.scene
        pairs = keyed_contractions(arm)
        if not pairs:
            raise AnatomicHandError("no muscle is contracted or keyed: set some sliders in the Muscles panel first")
        fps = self.scene.render.fps / self.scene.render.fps_base
        doc = keys.keys_document(fps, pairs)
        k = keys.parse_keys(doc, [m.id for m in table.PSEUDO_MUSCLES])
        start, end = self.scene.frame_start, self.scene.frame_end
        self.ref, grids = hand_reference(arm)
        self.skin, _, _ = hand_parts(arm)
        if len(self.skin.data.vertices) != len(self.ref.skin_vertices):
            raise AnatomicHandError("the skin's vertex count differs from the reference's: bake needs the hand's "
                                    "own skin")
        # the simulation starts at rest at the scene's first frame
        # a hand built with pose correctives bakes with them (the point cache replaces the keys' deformation)
        corr = None
        if arm.get(CORRECTIVES_PROP):
            from ..backend.correctives import for_hand

            # the keys the skin still has and uses (an artist may have deleted or muted some)
            blocks = self.skin.data.shape_keys.key_blocks if self.skin.data.shape_keys else {}
            in_use = [name for name in arm[CORRECTIVES_PROP] if name in blocks and not blocks[name].mute]
            corr = for_hand(self.ref) if in_use else None
            if corr is not None:
                corr = corr.only(in_use)
        count = frames or (end - start + 1)
        if count > MAX_BAKE_FRAMES:
            gb = MAX_BAKE_FRAMES * 12 * len(self.ref.skin_vertices) / 1e9      # float32 x, y, z a vertex
            raise AnatomicHandError(f"the scene's frame range holds {count} frames; a bake takes at most "
                                    f"{MAX_BAKE_FRAMES} at a time (about {gb:.1f} GB of skin cache): bake a "
                                    f"shorter range (Output properties > Frame Range)")
        self.sim = animate.Simulator(self.ref, k, frames=count, start=start,
                                     grids=muscle_grids(arm, self.ref, grids), correctives=corr)
        # each frame's skin goes straight to the point cache's file: a long bake keeps only the joint angles and
        # the few skins the contact measure reads
        self.writer = io.PC2Writer(_cache_path(arm), len(self.ref.skin_vertices), len(self.sim), start_frame=start)
        self.measured = set(animate.contact_frames(len(self.sim)).tolist())
        self.frames = []
        self.missing_bones = []

    @property
    def total(self) -> int:
        return len(self.sim)

    def step(self) -> float:
        """Simulate the next frame; returns the fraction done."""
        from ..backend import rig

        try:
            fr = next(self.sim)
            self.writer.add(rig.to_blender(fr.high))
        except BaseException:
            self.writer.abort()              # no half-written cache left behind
            raise
        self.frames.append(BakedFrame(fr.frame, fr.angles, fr.high if len(self.frames) in self.measured else None))
        return len(self.frames) / self.total

    def finish(self):
        """Write the Action, the point cache and the Mesh Cache modifier."""
        from ..backend import rig
        from ..backend.muscles import animate

        skel = self.ref.skeleton
        arm = self.arm
        path = self.writer.close()          # the cache first: nothing is changed in the scene if it fails
        if arm.animation_data is None:
            arm.animation_data_create()
        if arm.animation_data.action is None:
            arm.animation_data.action = bpy.data.actions.new(f"{arm.name} muscles")
        from .properties import switch_controls

        switch_controls(arm, False)         # the bake's keys move the digits, not the finger controls' drivers
        # bones an artist deleted get no keys (the skin's cache is the whole hand's all the same)
        self.missing_bones = [name for name in skel.names if name not in arm.pose.bones]
        _drop_earlier_bake(arm, skel.names, self.frames[0].frame, self.frames[-1].frame)
        for fr in self.frames:
            for name, e in rig.euler_from_angles(skel, fr.angles).items():
                pb = arm.pose.bones.get(name)
                if pb is None:
                    continue
                pb.rotation_mode = rig.EULER_MODE
                pb.rotation_euler = e
                pb.keyframe_insert("rotation_euler", frame=fr.frame, group=name)
        mods = self.skin.modifiers
        mod = mods.get(CACHE_MODIFIER) or mods.new(CACHE_MODIFIER, "MESH_CACHE")
        # right after the Armature modifier: the cache replaces its skin, vertex for vertex, before anything that
        # changes the vertex count (an artist's Subdivision after it would make the cache miss every vertex)
        here, armature = list(mods).index(mod), next((i for i, m in enumerate(mods) if m.type == "ARMATURE"), -1)
        mods.move(here, min(armature if here < armature else armature + 1, len(mods) - 1))
        mod.cache_format = "PC2"
        mod.filepath = bpy.path.relpath(str(path)) if bpy.data.filepath else str(path)
        mod.frame_start = self.frames[0].frame
        mod.frame_scale = 1.0
        mod.deform_mode = "OVERWRITE"
        mod.interpolation = "LINEAR"
        measured = [fr for fr in self.frames if fr.high is not None]
        contact = animate.interpenetration(self.ref, [fr.frame for fr in measured], [fr.high for fr in measured],
                                           most=len(measured))
        arm[BAKE_PROP] = {"frames": len(self.frames), "cache": str(path), "action": arm.animation_data.action.name,
                          "frame_start": float(self.frames[0].frame), "frame_end": float(self.frames[-1].frame),
                          "max_spring_strain": float(self.sim.max_strain),
                          "max_range_violation_deg": float(self.sim.max_violation),
                          "deepest_digit_in_another_mm": contact["deepest_mm"],
                          "deepest_at_frame": contact["frame"] or 0.0,
                          "frames_measured_for_contact": contact["frames_measured"],
                          "finger_controls": "off (the bake's keys pose the digits; Finger Controls: On gives "
                                             "them back to the controls)"}
        return path

    def cancel(self):
        self.writer.abort()
        self.frames = []


def bake_muscles(context, arm, frames=None, progress=None) -> Path:
    """Bake to the end (headless); ``progress(fraction)`` after each frame."""
    bake = MuscleBake(context, arm, frames)
    for _ in range(bake.total):
        f = bake.step()
        if progress:
            progress(f)
    return bake.finish()


def set_contractions(arm, values: dict, frame=None):
    """Write contraction values onto the sliders (and key them at ``frame`` when given)."""
    props = getattr(arm, MUSCLE_PROP)
    for m in table.PSEUDO_MUSCLES:
        setattr(props, m.id, float(values.get(m.id, 0.0)))
        if frame is not None:
            arm.keyframe_insert(f'{MUSCLE_PROP}.{m.id}', frame=frame, group="Muscles")


def register():
    bpy.utils.register_class(AnatomicHandMuscles)
    setattr(bpy.types.Object, MUSCLE_PROP, bpy.props.PointerProperty(type=AnatomicHandMuscles))


def unregister():
    delattr(bpy.types.Object, MUSCLE_PROP)
    bpy.utils.unregister_class(AnatomicHandMuscles)

