"""The finger controls: plain custom properties on the armature object (``curl_index``, ``spread``, ``pinch``
...), which drivers on the digit bones read (:mod:`..backend.control_drivers`). Because they are plain
properties and the drivers simple expressions, they key, animate and render like any property, with the
add-on disabled too. The add-on only installs them, sets them (the presets) and switches the drivers off
while a muscle bake's Action moves the bones."""
import json

from ..backend import control_drivers as CD
from ..backend.rig import EULER_MODE
from .record import CONTROLS_PROP, TUNING_PROP, hand_skeleton

DIGIT_PROPS = CD.CURL_PROPS
CONTROL_PROPS = tuple(CD.CONTROL_RANGES)
CONTROL_LABELS = {**{p: p.split("_", 1)[1].capitalize() for p in DIGIT_PROPS.values()},
                  **{p: "Spread" for p in CD.DIGIT_SPREAD_PROPS.values()},
                  CD.SPREAD_PROP: "Spread", CD.PINCH_PROP: "Pinch"}
CONTROL_TIPS = {**{p: f"Curl of the {p.split('_', 1)[1]} (its joints together; keyable)" for p in DIGIT_PROPS.values()},
                CD.SPREAD_PROP: "Fingers apart (positive) or side by side (negative); keyable",
                **{p: f"The {p.split('_', 1)[1]} apart (positive) or toward its neighbours (negative), added to the "
                      "hand's spread; keyable" for p in CD.DIGIT_SPREAD_PROPS.values()},
                CD.PINCH_PROP: "From the curls and spread to the thumb-index pinch; keyable"}
# a driver's variables (control_drivers.Channel.expression) and the control property each reads
VARIABLES = (("c", lambda ch: ch.curl_prop), ("s", lambda ch: CD.SPREAD_PROP), ("t", lambda ch: ch.spread_prop),
             ("p", lambda ch: CD.PINCH_PROP))


def has_controls(arm) -> bool:
    """Whether the armature has the finger controls (hands built before they existed do not)."""
    return CONTROLS_PROP in arm


def ensure_controls(arm):
    """Give a hand built before the finger controls existed its controls (:func:`install_controls`)."""
    if not has_controls(arm):
        install_controls(arm)


def install_controls(arm):
    """Add the control properties and the drivers of every digit channel they move, fitted on the armature's
    own skeleton (:func:`.record.hand_skeleton`) with its presets' tuning (a rigged mesh's, fitted to its skin);
    replaces the drivers of an earlier install."""
    tuning = CD.Tuning.from_record(json.loads(arm[TUNING_PROP]) if TUNING_PROP in arm else None)
    channels = CD.fitted(hand_skeleton(arm), tuning)
    remove_controls(arm, keep_values=True)
    for prop in CONTROL_PROPS:
        lo, hi = CD.CONTROL_RANGES[prop]
        arm[prop] = float(arm.get(prop, 0.0))
        arm.id_properties_ui(prop).update(min=lo, max=hi, soft_min=lo, soft_max=hi, default=0.0,
                                          description=CONTROL_TIPS[prop])
    for ch in channels:
        pb = arm.pose.bones.get(ch.bone)
        if pb is None:
            continue
        pb.rotation_mode = EULER_MODE
        fc = pb.driver_add("rotation_euler", ch.index)
        for m in list(fc.modifiers):
            fc.modifiers.remove(m)
        drv = fc.driver
        drv.type = "SCRIPTED"
        for name, prop in VARIABLES:
            var = drv.variables.new()
            var.name, var.type = name, "SINGLE_PROP"
            var.targets[0].id_type = "OBJECT"
            var.targets[0].id = arm
            var.targets[0].data_path = f'["{prop(ch)}"]'
        drv.expression = ch.expression()
    arm[CONTROLS_PROP] = json.dumps(CD.record(channels))
    arm.update_tag()


def _driven(arm):
    """The control drivers' F-curves of the armature."""
    if not has_controls(arm) or arm.animation_data is None:
        return []
    wanted = {(f'pose.bones["{b}"].rotation_euler', k) for b, k in json.loads(arm[CONTROLS_PROP])["channels"]}
    return [fc for fc in arm.animation_data.drivers if (fc.data_path, fc.array_index) in wanted]


def remove_controls(arm, keep_values=False):
    """Remove the control drivers (and, unless ``keep_values``, the properties)."""
    for fc in _driven(arm):
        arm.animation_data.drivers.remove(fc)
    if CONTROLS_PROP in arm:
        del arm[CONTROLS_PROP]
    if not keep_values:
        for prop in CONTROL_PROPS:
            if prop in arm:
                del arm[prop]


def controls_on(arm) -> bool:
    """Whether the control drivers move the bones (off while a muscle bake's Action does)."""
    driven = _driven(arm)
    return bool(driven) and not any(fc.mute for fc in driven)


def switch_controls(arm, on: bool):
    """Let the controls move the digit bones (``on``) or leave them to their own keys (a muscle bake)."""
    for fc in _driven(arm):
        fc.mute = not on
    arm.update_tag()


def set_controls(arm, values: dict, frame=None):
    """Set control values (the rest unchanged) with the drivers on; key them at ``frame`` when given."""
    for prop, value in values.items():
        lo, hi = CD.CONTROL_RANGES[prop]
        arm[prop] = float(min(max(value, lo), hi))
        if frame is not None:
            arm.keyframe_insert(f'["{prop}"]', frame=frame, group="Finger controls")
    switch_controls(arm, True)

