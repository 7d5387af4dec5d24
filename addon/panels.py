"""Sidebar panel (3D View > Sidebar > Anatomic Hand)."""
import bpy

from .operators import POSE_ITEMS, hand_armature
from .properties import DIGIT_PROPS


class ANATOMIC_HAND_PT_main(bpy.types.Panel):
    bl_label = "Anatomic Hand"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Anatomic Hand"

    def draw(self, context):
        layout = self.layout
        row = layout.row(align=True)
        for side in ("right", "left"):
            op = row.operator("anatomic_hand.add_hand", text=f"Add {side.capitalize()} Hand")
            op.side = side
        arm = hand_armature(context)
        if arm is None:
            layout.label(text="Select an Anatomic Hand armature to pose it")
            return
        box = layout.box()
        box.label(text="Fingers")
        col = box.column(align=True)
        for prop in DIGIT_PROPS.values():
            col.prop(arm.anatomic_hand, prop, slider=True)
        box.prop(arm.anatomic_hand, "spread", slider=True)
        box = layout.box()
        box.label(text="Poses")
        grid = box.grid_flow(columns=3, align=True)
        for ident, label, _ in POSE_ITEMS:
            grid.operator("anatomic_hand.apply_pose", text=label).pose = ident


def register():
    bpy.utils.register_class(ANATOMIC_HAND_PT_main)


def unregister():
    bpy.utils.unregister_class(ANATOMIC_HAND_PT_main)
