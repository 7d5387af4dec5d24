"""Finger controls stored on the armature object; changing one writes the coupled joint rotations."""
import logging

import bpy

from ..backend import naming
from ..backend.errors import AnatomicHandError
from .build import set_pose_euler
from .record import PROP_OWNER, hand_skeleton, is_hand

log = logging.getLogger(__name__)
DIGIT_PROPS = {d: f"curl_{naming.DIGIT_NAMES[d]}" for d in naming.DIGITS}


def apply_finger_controls(arm):
    """Write the coupled finger rotations of the armature's curl and spread values."""
    from ..backend import controls, rig

    skel = hand_skeleton(arm)
    c = arm.anatomic_hand
    curls = {d: getattr(c, prop) for d, prop in DIGIT_PROPS.items()}
    angles = controls.finger_angles(skel, curls, c.spread)
    digit_bones = {naming.full_name(b, arm[PROP_OWNER]) for d in naming.DIGITS
                   for b in (naming.metacarpal(d),) + naming.phalanges(d)}
    eulers = {k: v for k, v in rig.euler_from_angles(skel, angles).items() if k in digit_bones}
    set_pose_euler(arm, eulers)


def _update(self, context):
    arm = self.id_data
    if not is_hand(arm):          # the controls exist on every object; they pose only a hand armature
        log.warning("%s is not an Anatomic Hand armature; its finger controls move nothing", arm.name)
        return
    try:
        apply_finger_controls(arm)
    except AnatomicHandError as e:     # an update callback cannot report: say it in the console, change nothing
        log.warning("Anatomic Hand: %s", e)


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
