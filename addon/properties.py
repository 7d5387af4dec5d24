"""Finger controls stored on the armature object; changing one writes the coupled joint rotations."""
import bpy

from ..backend import naming

DIGIT_PROPS = {d: f"curl_{naming.DIGIT_NAMES[d]}" for d in naming.DIGITS}


def _update(self, context):
    from .operators import apply_finger_controls

    apply_finger_controls(self.id_data)


class AnatomicHandControls(bpy.types.PropertyGroup):
    curl_thumb: bpy.props.FloatProperty(name="Thumb", min=0.0, max=1.0, update=_update,
                                        description="Curl of the thumb (CMC, MCP and IP together)")
    curl_index: bpy.props.FloatProperty(name="Index", min=0.0, max=1.0, update=_update,
                                        description="Curl of the index finger (MCP, PIP, DIP coupled)")
    curl_middle: bpy.props.FloatProperty(name="Middle", min=0.0, max=1.0, update=_update)
    curl_ring: bpy.props.FloatProperty(name="Ring", min=0.0, max=1.0, update=_update)
    curl_little: bpy.props.FloatProperty(name="Little", min=0.0, max=1.0, update=_update)
    spread: bpy.props.FloatProperty(name="Spread", min=-1.0, max=1.0, update=_update,
                                    description="Spread the fingers apart (positive) or together (negative)")


def register():
    bpy.utils.register_class(AnatomicHandControls)
    bpy.types.Object.anatomic_hand = bpy.props.PointerProperty(type=AnatomicHandControls)


def unregister():
    del bpy.types.Object.anatomic_hand
    bpy.utils.unregister_class(AnatomicHandControls)
