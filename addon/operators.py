"""Operators (``anatomic_hand.*``). Each supports undo and reports problems in the status bar."""
import functools
from contextlib import contextmanager
from pathlib import Path

import bpy

from ..backend.errors import AnatomicHandError
from ..backend.warp import MAX_RULER_MM, MAX_SMOOTHING
from .build import build_hand
from .record import (BAKE_PROP, MEASURED_PROP, RIGGED_MESH_PROP, REFERENCE_PROP, WARP_REPORT_PROP, hand_reference,
                     is_hand, is_rigged_mesh)

SIDE_ITEMS = (("right", "Right", "A right hand (bones named .R)"), ("left", "Left", "A left hand (.L)"))
POSE_ITEMS = tuple((p.upper(), p.capitalize(), f"The {p} pose") for p in ("rest", "fist", "point", "pinch", "spread"))


def reports_errors(*errors):
    """Decorate an operator's ``execute``: an :class:`AnatomicHandError` (or one of ``errors``) raised in it
    becomes an ERROR report in the status bar and ``{'CANCELLED'}``. Blender does not undo what the operator
    changed before the error, so operators check their input before they change the scene. Anything else is
    a bug and propagates."""
    caught = (AnatomicHandError,) + errors

    def decorate(execute):
        @functools.wraps(execute)
        def wrapper(self, context, *args):
            try:
                return execute(self, context, *args)
            except caught as e:
                self.report({"ERROR"}, f"Anatomic Hand: {e}")
                return {"CANCELLED"}

        return wrapper

    return decorate


@contextmanager
def progress_bar(context):
    """The window's progress bar around a long step; yields its update function (fraction 0..1)."""
    wm = context.window_manager
    wm.progress_begin(0.0, 1.0)
    try:
        yield wm.progress_update
    finally:
        wm.progress_end()


def hand_armature(context):
    """The active object if it is an armature made by this add-on, else ``None``."""
    ob = context.object
    return ob if is_hand(ob) else None


def why_not_a_hand(context, reference_topology=False, modes=("OBJECT", "POSE")):
    """Why an operator on the active hand armature cannot run here, or ``None`` when it can. With
    ``reference_topology`` a Rig Selected Mesh armature is refused too (its mesh is the artist's own)."""
    ob = context.object
    if ob is None:
        return "Select a hand armature (Add > Anatomic Hand, or Rig Selected Mesh)"
    if not is_hand(ob):
        # the skin (what a click in the viewport selects) or another mesh a hand deforms: name its armature
        owner = next((m.object for m in getattr(ob, "modifiers", ()) if m.type == "ARMATURE" and m.object is not None
                      and is_hand(m.object)), None)
        if owner is not None:
            return f"{ob.name} is the mesh of the hand {owner.name}: select the armature {owner.name} instead"
        kind = "armature" if ob.type == "ARMATURE" else ob.type.lower().replace("_", " ")
        return f"The active object ({ob.name}, {kind}) is not an Anatomic Hand armature"
    if ob.mode not in modes:
        return f"Switch {ob.name} to {' or '.join(m.capitalize() for m in modes)} mode"
    if reference_topology and is_rigged_mesh(ob):
        return (f"{ob.name} rigs an artist's mesh ({ob[RIGGED_MESH_PROP]}), not the reference hand: shape sliders and "
                f"muscles need the reference's topology")
    return None


def poll_hand(cls, context, **kw) -> bool:
    """``poll`` for operators on the active hand armature: says why not in the status bar (poll_message_set)."""
    reason = why_not_a_hand(context, **kw)
    if reason is not None:
        cls.poll_message_set(reason)
    return reason is None


def correctives_property():
    """The operators' *Pose Correctives* option (Add Hand, Warp Hand to Photo, Hand from Measurements)."""
    return bpy.props.BoolProperty(name="Pose Correctives", default=False,
                                  description="Experimental: shape keys driven by the bones that keep the skin's "
                                              "volume at a bent joint (each joint alone, the Fist and the Point; "
                                              "other curled poses may still fold). The first use builds them: "
                                              "about 4 minutes, with no progress shown until they are done")


def make_hand(context, side="right", with_bones=True, with_landmarks=True, progress=None, folder=None,
              correctives=False):
    """Build the reference hand, or the hand of a reference folder (``reference --out``, ``warp --out``), into
    the scene (the operator and ``anatomic-hand blend`` both call this); ``correctives``: with the pose
    correctives as bone-driven shape keys (backend ``correctives.for_hand``), else plain linear blend skinning."""
    from ..backend import correctives as C
    from ..backend import rig
    from ..backend.reference_files import read_presets, resolve_reference

    ref, _ = resolve_reference(folder or None, None if folder else side)    # a folder's hand has its own side
    plan = rig.build_plan(ref, with_bones=with_bones, with_landmarks=with_landmarks,
                          correctives=C.for_hand(ref) if correctives else None,
                          tuning=read_presets(folder) if folder else None)     # a personal hand's fitted presets
    arm = build_hand(context, plan, progress=progress)
    if folder:
        arm[REFERENCE_PROP] = str(Path(folder).resolve())
    return arm


class ANATOMIC_HAND_OT_add_hand(bpy.types.Operator):
    """Add an anatomically rigged hand and forearm (ISB skeleton, joint limits, heat-diffusion weights)"""

    bl_idname = "anatomic_hand.add_hand"
    bl_label = "Anatomic Hand"
    bl_options = {"REGISTER", "UNDO"}

    side: bpy.props.EnumProperty(name="Side", items=SIDE_ITEMS, default="right")
    with_bones: bpy.props.BoolProperty(name="Bone Meshes", default=True,
                                       description="Add the 29 bone meshes and the humerus stub")
    with_landmarks: bpy.props.BoolProperty(name="Landmarks", default=False,
                                           description="Add the 22 anatomical landmarks as empties")
    folder: bpy.props.StringProperty(name="Hand Folder", subtype="DIR_PATH", default="",
                                     description="A personal hand (anatomic-hand warp --out) or a reference folder; "
                                                 "empty for the built-in reference")
    correctives: correctives_property()

    @reports_errors(ImportError, RuntimeError)
    def execute(self, context):
        with progress_bar(context) as step:
            arm = make_hand(context, self.side, self.with_bones, self.with_landmarks, progress=step,
                            folder=bpy.path.abspath(self.folder) if self.folder else None,
                            correctives=self.correctives)
        arm.location = context.scene.cursor.location      # where Blender's Add menu puts every new object
        return {"FINISHED"}


class ANATOMIC_HAND_OT_apply_pose(bpy.types.Operator):
    """Pose the active Anatomic Hand armature (inside the joint limits)"""

    bl_idname = "anatomic_hand.apply_pose"
    bl_label = "Apply Hand Pose"
    bl_options = {"REGISTER", "UNDO"}

    pose: bpy.props.EnumProperty(name="Pose", items=POSE_ITEMS, default="REST")

    @classmethod
    def poll(cls, context):
        return poll_hand(cls, context)

    @reports_errors()
    def execute(self, context):
        from ..backend import control_drivers
        from .properties import ensure_controls, set_controls
        from .record import hand_skeleton

        arm = hand_armature(context)
        ensure_controls(arm)
        set_controls(arm, control_drivers.preset_controls(self.pose.lower()))
        missing = [n for n in hand_skeleton(arm).names if n not in arm.pose.bones]
        if missing:          # an artist deleted bones: the rest is posed, and the pose is not what it should be
            self.report({"WARNING"}, f"Posed {arm.name}, but it lacks {len(missing)} of its bones ({missing[0]}"
                                     f"{', ...' if len(missing) > 1 else ''}): those stay where they were")
        return {"FINISHED"}


class ANATOMIC_HAND_OT_finger_controls(bpy.types.Operator):
    """Let the finger controls move the digits, or switch them off so that the bones follow their own keys (a
    muscle bake switches them off)"""

    bl_idname = "anatomic_hand.finger_controls"
    bl_label = "Finger Controls"
    bl_options = {"REGISTER", "UNDO"}

    on: bpy.props.BoolProperty(name="On", default=True)

    @classmethod
    def poll(cls, context):
        return poll_hand(cls, context)

    @reports_errors()
    def execute(self, context):
        from .properties import ensure_controls, switch_controls

        arm = hand_armature(context)
        ensure_controls(arm)
        switch_controls(arm, self.on)
        return {"FINISHED"}


def menu_add(self, context):
    self.layout.operator(ANATOMIC_HAND_OT_add_hand.bl_idname, icon="VIEW_PAN")


_classes = (ANATOMIC_HAND_OT_add_hand, ANATOMIC_HAND_OT_apply_pose, ANATOMIC_HAND_OT_finger_controls)





# ---------------------------------------------------------------------------------------------------------
# Shape model
# ---------------------------------------------------------------------------------------------------------
def poll_shaped(cls, context) -> bool:
    """``poll`` for the shape sliders' operators: a hand of the reference's topology with a model loaded."""
    if not poll_hand(cls, context, reference_topology=True):
        return False
    if shaped_hand(context) is None:
        cls.poll_message_set("Load a shape model onto the hand first (Shape Model > Built-in Model)")
        return False
    return True


def shaped_hand(context):
    """The active Anatomic Hand armature if a shape model is loaded on it."""
    from .shape import SHAPE_PROP

    arm = hand_armature(context)
    return arm if arm is not None and SHAPE_PROP in arm else None


class ANATOMIC_HAND_OT_add_shape_model(bpy.types.Operator):
    """Load a PCA shape model (model.npz from anatomic-hand model) onto the hand as shape-key sliders whose
    skeleton follows the shape; without a file, the built-in model of the synthetic population"""

    bl_idname = "anatomic_hand.add_shape_model"
    bl_label = "Add Shape Model"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(name="Model", subtype="FILE_PATH", default="",
                                       description="model.npz; empty for the built-in model")
    filter_glob: bpy.props.StringProperty(default="*.npz", options={"HIDDEN"})
    builtin: bpy.props.BoolProperty(name="Built-in Model", default=False,
                                    description="Use the built-in model instead of a file", options={"SKIP_SAVE"})

    @classmethod
    def poll(cls, context):
        if not poll_hand(cls, context, reference_topology=True):
            return False
        if context.object.get(REFERENCE_PROP):
            cls.poll_message_set(f"{context.object.name} is a personal hand: shape sliders would replace its own "
                                 f"shape by the model's mean hand")
            return False
        return True

    def invoke(self, context, event):
        if self.builtin:
            return self.execute(context)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    @reports_errors(OSError)
    def execute(self, context):
        from .shape import add_shape_model

        arm = hand_armature(context)
        with progress_bar(context):
            add_shape_model(context, arm, None if self.builtin or not self.filepath else self.filepath)
        return {"FINISHED"}


class ANATOMIC_HAND_OT_reset_shape(bpy.types.Operator):
    """Set every shape slider to 0 (the model's mean hand)"""

    bl_idname = "anatomic_hand.reset_shape"
    bl_label = "Reset"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return poll_shaped(cls, context)

    @reports_errors()
    def execute(self, context):
        from .shape import refuse_library_hand, set_shape_values, sync_rig

        arm = shaped_hand(context)
        refuse_library_hand(arm, "move the sliders in the library's own file")
        set_shape_values(arm, [])
        sync_rig(context, arm)
        return {"FINISHED"}


class ANATOMIC_HAND_OT_random_shape(bpy.types.Operator):
    """Set the shape sliders to a random plausible hand (independent normals, within +-3 SD)"""

    bl_idname = "anatomic_hand.random_shape"
    bl_label = "Random Hand"
    bl_options = {"REGISTER", "UNDO"}

    seed: bpy.props.IntProperty(name="Seed", default=0, min=0)
    modes: bpy.props.IntProperty(name="Modes", default=10, min=1, description="Vary only the first modes")

    @classmethod
    def poll(cls, context):
        return poll_shaped(cls, context)

    @reports_errors()
    def execute(self, context):
        from ..backend import shape_model
        from .shape import SHAPE_PROP, refuse_library_hand, set_shape_values, sync_rig

        arm = shaped_hand(context)
        refuse_library_hand(arm, "move the sliders in the library's own file")
        K = len(arm[SHAPE_PROP]["key_names"])
        z = shape_model.truncated_normal(1, min(self.modes, K), self.seed)[0]
        set_shape_values(arm, z.tolist())
        sync_rig(context, arm)
        return {"FINISHED"}


class ANATOMIC_HAND_OT_fit_shape(bpy.types.Operator):
    """Set the shape sliders to the selected registered mesh (registered.ply or normalised.ply of a fit,
    in the reference's topology): its projection onto the model, in any placement"""

    bl_idname = "anatomic_hand.fit_shape"
    bl_label = "Fit to Selected Registered Mesh"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if not poll_shaped(cls, context):
            return False
        if not any(o.type == "MESH" and o.parent is not context.object for o in context.selected_objects):
            cls.poll_message_set("Select a registered mesh (registered.ply of a fit) together with the hand")
            return False
        return True

    @reports_errors()
    def execute(self, context):
        from .shape import fit_shape_to_mesh

        arm = shaped_hand(context)
        targets = [o for o in context.selected_objects if o.type == "MESH" and o.parent is not arm]
        if not targets:
            self.report({"ERROR"}, "Select a registered mesh (not the hand's own skin) together with the hand")
            return {"CANCELLED"}
        p = fit_shape_to_mesh(context, arm, targets[0])
        self.report({"INFO"}, f"Fitted {targets[0].name}: residual {p.residual_mm * 1000:.2f} mm")
        return {"FINISHED"}


_classes = _classes + (ANATOMIC_HAND_OT_add_shape_model, ANATOMIC_HAND_OT_reset_shape, ANATOMIC_HAND_OT_random_shape,
                       ANATOMIC_HAND_OT_fit_shape)


# ---------------------------------------------------------------------------------------------------------
# Muscles
# ---------------------------------------------------------------------------------------------------------
def baked_message(bake, path) -> str:
    """What a finished bake tells the artist: frames, cache, how deep digits went into each other, and that the
    finger controls are off while the bake's keys pose the digits."""
    r = bake.arm[BAKE_PROP]
    gone = bake.missing_bones
    lacking = (f"; {bake.arm.name} lacks {len(gone)} of its bones ({gone[0]}{', ...' if len(gone) > 1 else ''}): "
               "they got no keys, the skin cache moves as if they were there") if gone else ""
    return (f"Baked {bake.total} frames; skin cache {path}; deepest digit inside another "
            f"{r['deepest_digit_in_another_mm']:.1f} mm (frame {r['deepest_at_frame']:.0f}); finger controls off "
            f"(Finger Controls: On gives the digits back to them){lacking}")


def bake_level(bake) -> set:
    """The report level of a finished bake: a warning when the armature lacks bones (:func:`baked_message`)."""
    return {"WARNING"} if bake.missing_bones else {"INFO"}


class ANATOMIC_HAND_OT_bake_muscles(bpy.types.Operator):
    """Simulate the keyed muscle contractions over the scene's frame range: bone rotations become keyframes in
    the armature's Action, the skin a point cache under a Mesh Cache modifier (Esc cancels)"""

    bl_idname = "anatomic_hand.bake_muscles"
    bl_label = "Bake Muscles"
    bl_options = {"REGISTER", "UNDO"}

    _timer = None
    _bake = None

    @classmethod
    def poll(cls, context):
        return poll_hand(cls, context, reference_topology=True)

    def _start(self, context):
        from .muscles import MuscleBake

        try:
            self._bake = MuscleBake(context, hand_armature(context))
        except AnatomicHandError as e:
            self.report({"ERROR"}, f"Anatomic Hand: {e}")
            return False
        return True

    def execute(self, context):            # headless / scripts: run to the end
        if not self._start(context):
            return {"CANCELLED"}
        for _ in range(self._bake.total):
            self._bake.step()
        path = self._bake.finish()
        self.report(bake_level(self._bake), baked_message(self._bake, path))
        return {"FINISHED"}

    def invoke(self, context, event):
        if not self._start(context):
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0.0, 1.0)
        self._timer = wm.event_timer_add(0.001, window=context.window)
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        wm = context.window_manager
        if event.type == "ESC":
            self._bake.cancel()
            self._end(context)
            self.report({"WARNING"}, "Muscle bake cancelled; nothing was changed")
            return {"CANCELLED"}
        if event.type == "TIMER":
            fraction = self._bake.step()
            wm.progress_update(fraction)
            context.workspace.status_text_set(f"Baking muscles: frame {len(self._bake.frames)}/{self._bake.total} "
                                              f"(Esc to cancel)")
            if fraction >= 1.0:
                path = self._bake.finish()
                self._end(context)
                self.report(bake_level(self._bake), baked_message(self._bake, path))
                return {"FINISHED"}
        return {"RUNNING_MODAL"}

    def cancel(self, context):               # Blender ends the modal bake itself (a file opened, quitting)
        if self._bake is not None:
            self._bake.cancel()              # its half-written point cache goes too
        self._end(context)

    def _end(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)


class ANATOMIC_HAND_OT_muscle_preset(bpy.types.Operator):
    """Set the muscle sliders to the minimal-effort contractions that hold a preset pose, and key them at the
    current frame"""

    bl_idname = "anatomic_hand.muscle_preset"
    bl_label = "Muscle Preset"
    bl_options = {"REGISTER", "UNDO"}

    pose: bpy.props.EnumProperty(name="Pose", items=POSE_ITEMS, default="FIST")
    key: bpy.props.BoolProperty(name="Insert Keyframes", default=True)

    @classmethod
    def poll(cls, context):
        return poll_hand(cls, context, reference_topology=True)

    @reports_errors()
    def execute(self, context):
        from ..backend import controls
        from ..backend.muscles import pseudo, solve
        from .muscles import set_contractions
        from .shape import refuse_library_hand

        arm = hand_armature(context)
        refuse_library_hand(arm, "set the muscles in the library's own file")
        ref, _ = hand_reference(arm)
        system = pseudo.build_system(ref.skeleton, ref.masses_kg)
        sol = solve.solve(system, controls.pose_angles(ref.skeleton, self.pose.lower()))
        set_contractions(arm, dict(zip(system.ids, sol.contraction.tolist())),
                         frame=context.scene.frame_current if self.key else None)
        self.report({"INFO"}, f"{self.pose.capitalize()}: the muscles hold it within {sol.mean_error_deg:.0f} deg "
                              f"on average")
        return {"FINISHED"}


_classes = _classes + (ANATOMIC_HAND_OT_bake_muscles, ANATOMIC_HAND_OT_muscle_preset)


# ---------------------------------------------------------------------------------------------------------
# Personalise from Photo
# ---------------------------------------------------------------------------------------------------------
def active_photo(context):
    from .photo import PHOTO_PROP

    ob = context.object
    if ob is not None and PHOTO_PROP not in ob and ob.parent is not None and PHOTO_PROP in ob.parent:
        ob = ob.parent
    return ob if ob is not None and PHOTO_PROP in ob else None


class ANATOMIC_HAND_OT_load_photo(bpy.types.Operator):
    """Load a photograph of a hand (lying flat, with a ruler beside it) as a reference image to click on"""

    bl_idname = "anatomic_hand.load_photo"
    bl_label = "Load Hand Photo"
    bl_options = {"REGISTER", "UNDO"}

    filepath: bpy.props.StringProperty(subtype="FILE_PATH")
    filter_image: bpy.props.BoolProperty(default=True, options={"HIDDEN"})
    image: bpy.props.StringProperty(name="Image", description="An image already in the .blend to use instead of "
                                                              "a file")

    def invoke(self, context, event):
        if self.image:
            return self.execute(context)
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    @reports_errors()
    def execute(self, context):
        from .photo import load_photo

        image = None
        if self.image:
            image = bpy.data.images.get(self.image)
            if image is None:
                raise AnatomicHandError(f"there is no image {self.image!r} in this .blend")
        load_photo(context, self.filepath, image=image)
        return {"FINISHED"}


class ANATOMIC_HAND_OT_click_points(bpy.types.Operator):
    """Click the feature points on the photo in the order shown in the header, then the ruler's two marks
    (S skips a point, Backspace removes the last, Enter or Esc stops; markers can be moved later with G)"""

    bl_idname = "anatomic_hand.click_points"
    bl_label = "Click Feature Points"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        if active_photo(context) is None:
            cls.poll_message_set("Select the photo (Load Hand Photo first)")
            return False
        if context.area is None or context.area.type != "VIEW_3D":
            cls.poll_message_set("Run it in a 3D Viewport")
            return False
        return True

    def invoke(self, context, event):
        self.photo = active_photo(context)
        self.skipped = []
        self.placed = []
        context.window_manager.modal_handler_add(self)
        self._prompt(context)
        return {"RUNNING_MODAL"}

    def _prompt(self, context):
        from .photo import next_name

        name = next_name(self.photo, self.skipped)
        text = (f"Click {name}  (S skip, Backspace undo, Enter finish)" if name else
                "All points placed: Enter to finish")
        context.area.header_text_set(f"Anatomic Hand: {text}")

    def modal(self, context, event):
        from bpy_extras import view3d_utils

        from ..backend import warp
        from .photo import next_name, place_marker

        if event.type in {"MIDDLEMOUSE", "WHEELUPMOUSE", "WHEELDOWNMOUSE"}:
            return {"PASS_THROUGH"}                      # navigate while clicking
        if event.value != "PRESS":
            return {"RUNNING_MODAL"}
        name = next_name(self.photo, self.skipped)
        if event.type == "LEFTMOUSE" and name is not None:
            region, rv3d = context.region, context.region_data
            xy = (event.mouse_region_x, event.mouse_region_y)
            origin = view3d_utils.region_2d_to_origin_3d(region, rv3d, xy)
            direction = view3d_utils.region_2d_to_vector_3d(region, rv3d, xy)
            local = warp.plane_hit(tuple(origin), tuple(direction), [list(r) for r in self.photo.matrix_world])
            if local is None:
                self.report({"WARNING"}, "Click on the photo")
            else:
                place_marker(self.photo, name, local)
                self.placed.append(name)
        elif event.type == "S" and name is not None:
            self.skipped.append(name)
        elif event.type == "BACK_SPACE" and self.placed:
            from .photo import markers

            ob = markers(self.photo).get(self.placed.pop())
            if ob is not None:
                bpy.data.objects.remove(ob)
        elif event.type in {"RET", "NUMPAD_ENTER", "ESC", "RIGHTMOUSE"}:
            context.area.header_text_set(None)
            return {"FINISHED"}
        self._prompt(context)
        return {"RUNNING_MODAL"}


class ANATOMIC_HAND_OT_warp_photo(bpy.types.Operator):
    """Warp the reference hand to the clicked feature points (ruler for the scale) and add it, rigged and
    weighted"""

    bl_idname = "anatomic_hand.warp_photo"
    bl_label = "Warp Hand to Photo"
    bl_options = {"REGISTER", "UNDO"}

    side: bpy.props.EnumProperty(name="Side", items=(("auto", "Auto", "Recognise the side from the points"),)
                                 + SIDE_ITEMS, default="auto")
    view: bpy.props.EnumProperty(name="Photo shows", items=(("dorsal", "Back of the Hand", ""),
                                                            ("palmar", "Palm", "")), default="dorsal")
    smoothing: bpy.props.FloatProperty(name="Smoothing", min=0.0, max=MAX_SMOOTHING, default=0.0,
                                       description="Relax the warp for noisy clicks (0: through every point)")
    ruler_mm: bpy.props.FloatProperty(name="Ruler Distance (mm)", min=1.0, max=MAX_RULER_MM, default=200.0,
                                      description="Distance between the two ruler clicks")
    use_outline: bpy.props.BoolProperty(name="Outline from Photo", default=True,
                                        description="Find the hand's outline in the photo (the hand on a plain "
                                                    "background it does not touch all round) and follow it: the "
                                                    "digits' widths, the thumb's base")
    correctives: correctives_property()

    @classmethod
    def poll(cls, context):
        if active_photo(context) is None:
            cls.poll_message_set("Select the photo with its clicked points (Load Hand Photo, Click Feature Points)")
            return False
        return True

    @reports_errors()
    def execute(self, context):
        from .photo import PHOTO_PROP, warp_from_photo

        photo = active_photo(context)
        photo[PHOTO_PROP]["ruler_mm"] = self.ruler_mm
        arm, res = warp_from_photo(context, photo, self.side, self.view, self.smoothing,
                                   use_outline=self.use_outline, correctives=self.correctives)
        arm.location = context.scene.cursor.location      # where Blender's Add menu puts every new object
        r = res.report
        presets = arm[WARP_REPORT_PROP]["presets"]
        self.report({"INFO"} if presets["meet_limits"] else {"WARNING"},
                    f"Personal {r['side']} hand, {len(r['points_used'])} points"
                    + (f", {r['outline_points']} outline constraints" if "outline_points" in r else "")
                    + f", length {r['hand_length_mm']:.0f} mm; {presets['said']}")
        return {"FINISHED"}


_classes = _classes + (ANATOMIC_HAND_OT_load_photo, ANATOMIC_HAND_OT_click_points, ANATOMIC_HAND_OT_warp_photo)


class ANATOMIC_HAND_OT_rig_selected(bpy.types.Operator):
    """Fit the anatomical skeleton into the selected hand mesh, compute heat-diffusion weights on it and bind
    it to a new armature like "Add > Anatomic Hand" (any topology, scale, side; loose parts follow)"""

    bl_idname = "anatomic_hand.rig_selected"
    bl_label = "Rig Selected Mesh"
    bl_options = {"REGISTER", "UNDO"}

    side: bpy.props.EnumProperty(name="Side", items=(("auto", "Auto", "Find the side from the mesh"),) + SIDE_ITEMS,
                                 default="auto")

    @classmethod
    def poll(cls, context):
        ob = context.object
        if ob is None or ob.type != "MESH":
            cls.poll_message_set("Select the hand mesh to rig (a mesh object)")
            return False
        if ob.mode != "OBJECT":
            cls.poll_message_set(f"Switch {ob.name} to Object mode")
            return False
        if is_hand(ob.parent) and not is_rigged_mesh(ob.parent):
            cls.poll_message_set(f"{ob.name} is already the skin of {ob.parent.name}")
            return False
        return True

    @reports_errors()
    def execute(self, context):
        from ..backend import preset_fit
        from .rigging import rig_selected

        with progress_bar(context):
            arm, rigged, replaced = rig_selected(context, context.object, self.side)
        warnings = (rigged.report.get("fit_warnings", []) + ([replaced] if replaced else [])
                    + preset_fit.sentences(rigged.report["presets"]))
        if warnings:
            self.report({"WARNING"}, f"Rigged a {rigged.side} hand, but {'; '.join(warnings)}")
        else:
            self.report({"INFO"}, f"Rigged a {rigged.side} hand ({100 * rigged.report['hand_match_fraction']:.0f}% "
                                  f"of the fitted hand within 3 mm of the mesh)")
        return {"FINISHED"}


def menu_rig(self, context):
    self.layout.operator(ANATOMIC_HAND_OT_rig_selected.bl_idname, icon="ARMATURE_DATA")


_classes = _classes + (ANATOMIC_HAND_OT_rig_selected,)


# ---------------------------------------------------------------------------------------------------------
# Hand from Measurements
# ---------------------------------------------------------------------------------------------------------
def _column_property(column):
    from ..backend import from_measurements, measure

    return bpy.props.FloatProperty(name=f"{from_measurements.COLUMN_LABELS[column].capitalize()} (mm)", min=0.0,
                                   max=1000.0, default=0.0, precision=1,
                                   description=f"ANSUR II {column}: {measure.MEASURES[column]}; 0: not known")


class ANATOMIC_HAND_OT_hand_from_measurements(bpy.types.Operator):
    """Add the built-in shape model's most likely hand for the measurements you know (hand length, breadth, ...
    as the ANSUR II survey takes them, in mm; 0 for one you do not know), rigged and weighted"""

    bl_idname = "anatomic_hand.hand_from_measurements"
    bl_label = "Hand from Measurements"
    bl_options = {"REGISTER", "UNDO"}

    side: bpy.props.EnumProperty(name="Side", items=SIDE_ITEMS, default="right")
    handlength: _column_property("handlength")
    handbreadth: _column_property("handbreadth")
    handcircumference: _column_property("handcircumference")
    palmlength: _column_property("palmlength")
    wristcircumference: _column_property("wristcircumference")
    radialestylionlength: _column_property("radialestylionlength")
    forearmcircumferenceflexed: _column_property("forearmcircumferenceflexed")
    with_bones: bpy.props.BoolProperty(name="Bone Meshes", default=True,
                                       description="Add the 29 bone meshes and the humerus stub")
    correctives: correctives_property()

    def invoke(self, context, event):
        return context.window_manager.invoke_props_dialog(self, width=360)

    @reports_errors(ImportError, OSError)
    def execute(self, context):
        from ..backend import from_measurements
        from .measured import hand_from_measurements

        asked = {c: float(getattr(self, c)) for c in from_measurements.COLUMNS if getattr(self, c) > 0}
        if not asked:
            self.report({"ERROR"}, "Anatomic Hand: type at least one measurement (hand length, breadth, ...) in mm")
            return {"CANCELLED"}
        with progress_bar(context):
            arm, hand = hand_from_measurements(context, asked, self.side, self.with_bones, self.correctives)
        arm.location = context.scene.cursor.location      # where Blender's Add menu puts every new object
        presets = arm[MEASURED_PROP]["presets"]
        self.report({"INFO"} if presets["meet_limits"] else {"WARNING"},
                    f"{self.side.capitalize()} hand, {hand.norm_sd:.1f} SD from the mean: "
                    + ", ".join(f"{k} {hand.measured[k]:.1f} mm" for k in asked) + f"; {presets['said']}")
        return {"FINISHED"}


class ANATOMIC_HAND_OT_measure_hand(bpy.types.Operator):
    """Take the ANSUR II survey's measurements (hand length, breadth, circumferences, palm length, wrist and
    forearm) of the active hand in its rest pose with its current shape: a hand armature, the mesh it rigs, or
    any hand mesh (measured through a fit of the reference, tens of seconds)"""

    bl_idname = "anatomic_hand.measure_hand"
    bl_label = "Measure Hand"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        ob = context.object
        if ob is None or not (is_hand(ob) or ob.type == "MESH"):
            cls.poll_message_set("Select a hand armature or a hand mesh to measure")
            return False
        if ob.mode not in ("OBJECT", "POSE"):
            cls.poll_message_set(f"Switch {ob.name} to Object or Pose mode")
            return False
        return True

    @reports_errors(ImportError, OSError)
    def execute(self, context):
        from .measured import measure_hand

        with progress_bar(context):
            doc = measure_hand(context, context.object)
        values = doc["measurements"]
        if not values:
            self.report({"ERROR"}, "Anatomic Hand: nothing could be measured on this mesh: "
                                   + "; ".join(f"{k}: {v}" for k, v in doc["not_measured"].items()))
            return {"CANCELLED"}
        notes = f" (note: {'; '.join(doc['notes'])})" if doc["notes"] else ""
        shown = ", ".join(f"{k} {x:.1f}" for k, x in values.items())
        self.report({"INFO"}, f"{doc['side'].capitalize()} hand: {shown} mm{notes}")
        return {"FINISHED"}


_classes = _classes + (ANATOMIC_HAND_OT_hand_from_measurements, ANATOMIC_HAND_OT_measure_hand)





class ANATOMIC_HAND_OT_paint_muscle(bpy.types.Operator):
    """Make the selected vertices of the hand's skin a geometric muscle (a grid fitted between skin and bone
    that bulges when the chosen muscle contracts); select them in Edit mode"""

    bl_idname = "anatomic_hand.paint_muscle"
    bl_label = "Muscle from Selection"
    bl_options = {"REGISTER", "UNDO"}

    muscle: bpy.props.EnumProperty(name="Muscle", items=lambda self, context: [
        (m.id, m.name, f"Driven by the contraction of the {m.name}") for m in _muscle_table()])
    rows: bpy.props.IntProperty(name="Rows", default=6, min=2, max=20, description="Along the muscle")
    columns: bpy.props.IntProperty(name="Columns", default=3, min=1, max=10, description="Across the muscle")
    thickness_min: bpy.props.FloatProperty(name="Thickness at Rest (mm)", default=2.0, min=0.1)
    thickness_max: bpy.props.FloatProperty(name="Thickness Contracted (mm)", default=6.0, min=0.1)
    skin_distance: bpy.props.FloatProperty(name="Depth under the Skin (mm)", default=1.0, min=0.0,
                                           description="Larger for deeper layers")

    @classmethod
    def poll(cls, context):
        ob = context.object
        if ob is None or ob.type != "MESH" or not is_hand(ob.parent):
            cls.poll_message_set("Select the skin of an Anatomic Hand and its vertices to paint (Edit mode)")
            return False
        if is_rigged_mesh(ob.parent):
            cls.poll_message_set(f"{ob.name} is an artist's mesh (Rig Selected Mesh): muscles need the reference's "
                                 f"skin")
            return False
        return True

    @reports_errors()
    def execute(self, context):
        from .muscles import paint_muscle

        skin = context.object
        g = paint_muscle(context, skin.parent, skin, self.muscle, self.rows, self.columns,
                         (self.thickness_min, max(self.thickness_min, self.thickness_max)), self.skin_distance)
        self.report({"INFO"}, f"Muscle {g.id}: {len(g.grid)} x {len(g.grid[0])} grid on {', '.join(g.bones)}")
        return {"FINISHED"}


def _muscle_table():
    from ..backend.muscles import table

    return table.PSEUDO_MUSCLES


_classes = _classes + (ANATOMIC_HAND_OT_paint_muscle,)


def register():
    for c in _classes:
        bpy.utils.register_class(c)
    bpy.types.VIEW3D_MT_add.append(menu_add)
    bpy.types.VIEW3D_MT_object.append(menu_rig)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(menu_rig)
    bpy.types.VIEW3D_MT_add.remove(menu_add)
    for c in reversed(_classes):
        bpy.utils.unregister_class(c)
