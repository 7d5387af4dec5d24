"""Sidebar panel (3D View > Sidebar > Anatomic Hand)."""
import bpy

from ..backend.errors import AnatomicHandError
from .operators import POSE_ITEMS, hand_armature, shaped_hand
from ..backend.control_drivers import DIGIT_SPREAD_PROPS, PINCH_PROP, SPREAD_PROP
from .properties import CONTROL_LABELS, DIGIT_PROPS, controls_on, has_controls


class _Sidebar:
    """Where every panel of the add-on sits (a mixin, as Blender's own UI scripts do it)."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Anatomic Hand"


class _HandSubPanel(_Sidebar):
    """A sub-panel of the main one, shown when a hand is selected."""

    bl_parent_id = "ANATOMIC_HAND_PT_main"

    @classmethod
    def poll(cls, context):
        return hand_armature(context) is not None


class ANATOMIC_HAND_PT_main(_Sidebar, bpy.types.Panel):
    bl_label = "Anatomic Hand"

    def draw(self, context):
        layout = self.layout
        row = layout.row(align=True)
        for side in ("right", "left"):
            op = row.operator("anatomic_hand.add_hand", text=f"Add {side.capitalize()} Hand")
            op.side = side
        layout.operator("anatomic_hand.rig_selected", icon="ARMATURE_DATA")
        row = layout.row(align=True)
        row.operator("anatomic_hand.hand_from_measurements", icon="DRIVER_DISTANCE")
        row.operator("anatomic_hand.measure_hand", text="Measure", icon="DRIVER_DISTANCE")
        arm = hand_armature(context)
        if arm is None:
            layout.label(text="Select an Anatomic Hand armature to pose it")
            return
        box = layout.box()
        row = box.row()
        row.label(text="Finger controls (keyable)")
        if not has_controls(arm):
            row.operator("anatomic_hand.finger_controls", text="Add").on = True
        else:
            on = controls_on(arm)
            op = row.operator("anatomic_hand.finger_controls", text="On" if on else "Off (bones keyed)",
                              icon="DRIVER" if on else "HIDE_ON", depress=on)
            op.on = not on
            col = box.column(align=True)
            col.active = on
            for d, curl in DIGIT_PROPS.items():           # a row a digit: its curl and its own spread
                row = col.row(align=True)
                row.prop(arm, f'["{curl}"]', text=CONTROL_LABELS[curl], slider=True)
                row.prop(arm, f'["{DIGIT_SPREAD_PROPS[d]}"]', text="Spread", slider=True)
            for prop in (SPREAD_PROP, PINCH_PROP):
                col.prop(arm, f'["{prop}"]', text=CONTROL_LABELS[prop], slider=True)
        box = layout.box()
        box.label(text="Poses")
        grid = box.grid_flow(columns=3, align=True)
        for ident, label, _ in POSE_ITEMS:
            grid.operator("anatomic_hand.apply_pose", text=label).pose = ident


class ANATOMIC_HAND_UL_shape_modes(bpy.types.UIList):
    """The shape sliders: each mode's key with what it does (its label, from the backend's
    ``from_measurements.mode_labels``) and its share of the model's variance; the Basis and any other key
    with their names (and the others' sliders) as Blender's own list draws them. The pose correctives (driven
    by the bones, not sliders) are left out."""

    def filter_items(self, context, data, propname):
        from .record import CORRECTIVES_PROP

        blocks = getattr(data, propname)
        arm = shaped_hand(context)
        hidden = set(arm.get(CORRECTIVES_PROP, ())) if arm is not None else set()
        flags = [0 if kb.name in hidden else self.bitflag_filter_item for kb in blocks]
        return flags, []

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        from .shape import SHAPE_PROP

        shape = context.object.get(SHAPE_PROP) if context.object is not None else None
        names = list(shape["key_names"]) if shape is not None else []
        if item.name not in names:              # the Basis, or a key of the artist's own: its slider as Blender's
            row = layout.split(factor=0.62, align=True)
            row.label(text=item.name, icon="SHAPEKEY_DATA")
            if index > 0:
                row.prop(item, "value", text="", emboss=False)
            return
        k = names.index(item.name)
        labels, shares = list(shape.get("labels", [])), list(shape.get("shares", []))
        label = labels[k] if k < len(labels) else ""
        split = layout.split(factor=0.62, align=True)
        split.label(text=f"{item.name} ({label})" if label else item.name, icon="SHAPEKEY_DATA")
        row = split.row(align=True)
        if k < len(shares):
            row.label(text=f"{100 * shares[k]:.1f}%")
        row.prop(item, "value", text="", emboss=False)


class ANATOMIC_HAND_PT_shape(_HandSubPanel, bpy.types.Panel):
    """Shape-model sliders: one shape key per mode, in standard deviations."""

    bl_label = "Shape Model"

    def draw(self, context):
        from .shape import SHAPE_PROP, hand_parts

        layout = self.layout
        row = layout.row(align=True)
        row.operator("anatomic_hand.add_shape_model", text="Load Model...").builtin = False
        row.operator("anatomic_hand.add_shape_model", text="Built-in Model").builtin = True
        arm = shaped_hand(context)
        if arm is None:
            layout.label(text="No shape model on this hand yet")
            return
        try:
            skin, _, _ = hand_parts(arm)
        except AnatomicHandError as e:          # the skin's Armature modifier applied or removed: say so
            layout.label(text=str(e), icon="ERROR")
            return
        key = skin.data.shape_keys
        if key is None:
            layout.label(text=f"{skin.name} has no shape keys left: press Built-in Model again", icon="ERROR")
            return
        layout.label(text=f"{len(arm[SHAPE_PROP]['key_names'])} modes, from {arm[SHAPE_PROP]['source']}")
        layout.template_list("ANATOMIC_HAND_UL_shape_modes", "anatomic_hand_shape", key, "key_blocks", skin,
                             "active_shape_key_index", rows=8)
        row = layout.row(align=True)
        row.operator("anatomic_hand.reset_shape")
        row.operator("anatomic_hand.random_shape")
        layout.operator("anatomic_hand.fit_shape")


class ANATOMIC_HAND_PT_muscles(_HandSubPanel, bpy.types.Panel):
    """One keyframeable contraction slider per pseudo muscle, grouped by digit, and the bake."""

    bl_label = "Muscles"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        from ..backend.muscles import table
        from .muscles import GROUPS, MUSCLE_PROP, group_of

        layout = self.layout
        arm = hand_armature(context)
        props = getattr(arm, MUSCLE_PROP)
        row = layout.row(align=True)
        row.operator("anatomic_hand.bake_muscles", icon="REC")
        layout.label(text="Paint a muscle: select skin vertices, then Muscle from Selection (skin active)")
        grid = layout.grid_flow(columns=3, align=True)
        for ident, label, _ in POSE_ITEMS:
            grid.operator("anatomic_hand.muscle_preset", text=label).pose = ident
        for group in GROUPS:
            box = layout.box()
            box.label(text=group)
            col = box.column(align=True)
            for m in table.PSEUDO_MUSCLES:
                if group_of(m) == group:
                    col.prop(props, m.id, slider=True)


def photo_images():
    """The images of the .blend that can be a photo (not the render result or a viewer's), by name."""
    return sorted(im.name for im in bpy.data.images if im.type not in {"RENDER_RESULT", "COMPOSITING"})


class ANATOMIC_HAND_MT_photo_images(bpy.types.Menu):
    """The images already in the .blend, each a Load Hand Photo of that image."""

    bl_label = "Images in this File"

    def draw(self, context):
        for name in photo_images():
            self.layout.operator("anatomic_hand.load_photo", text=name, icon="IMAGE_DATA").image = name


class ANATOMIC_HAND_PT_photo(_Sidebar, bpy.types.Panel):
    """Personalise from Photo: load (a file or an image in the .blend), click, warp (with the outline found in
    the photo)."""

    bl_label = "Personalise from Photo"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        from .operators import active_photo
        from .photo import ORDER, markers, next_name

        layout = self.layout
        row = layout.row(align=True)
        row.operator("anatomic_hand.load_photo", icon="IMAGE_DATA")
        if photo_images():
            row.menu("ANATOMIC_HAND_MT_photo_images", text="", icon="DOWNARROW_HLT")
        photo = active_photo(context)
        if photo is None:
            layout.label(text="Load a photo, or select one")
            return
        placed = markers(photo)
        layout.label(text=f"{len(placed)} of {len(ORDER)} marks placed; next: {next_name(photo) or 'none'}")
        layout.operator("anatomic_hand.click_points", icon="RESTRICT_SELECT_OFF")
        layout.operator("anatomic_hand.warp_photo", icon="MOD_WARP")
        layout.operator("anatomic_hand.warp_photo", text="Warp to Clicks Only", icon="MOD_WARP").use_outline = False


_classes = (ANATOMIC_HAND_PT_main, ANATOMIC_HAND_UL_shape_modes, ANATOMIC_HAND_PT_shape, ANATOMIC_HAND_PT_muscles,
            ANATOMIC_HAND_MT_photo_images,
            ANATOMIC_HAND_PT_photo)


def register():
    for c in _classes:
        bpy.utils.register_class(c)


def unregister():
    for c in reversed(_classes):
        bpy.utils.unregister_class(c)
