"""What the add-on stores on the Blender data it makes, and the one way to read a hand back.

Every custom property the add-on writes has its key here, so that a reader of a .blend (or a script) finds
them in one list. :func:`hand_skeleton` is the skeleton every control, preset and shape sync poses (the one
stored on the armature); :func:`hand_reference` the reference the muscle operators and the bake simulate.
"""
from __future__ import annotations

import functools

# --- custom properties on the armature ---------------------------------------------------------------------
PROP_OWNER = "anatomic_hand_side"             # marks an armature made by this add-on; its value is the side
REFERENCE_PROP = "anatomic_hand_reference"    # folder of a personal hand's reference layout (warp --out)
SHAPE_PROP = "anatomic_hand_shape"            # the shape model's arrays and applied slider values
MUSCLE_PROP = "anatomic_hand_muscles"         # the muscle contraction sliders (a PointerProperty)
GRIDS_PROP = "anatomic_hand_muscle_grids"     # the artist's painted muscles
BAKE_PROP = "anatomic_hand_bake"              # the last muscle bake's report
RIGGED_MESH_PROP = "anatomic_hand_rigged_mesh"   # the artist mesh a Rig Selected Mesh armature deforms
WARP_REPORT_PROP = "anatomic_hand_warp"       # the photo warp's report (a personal hand)
MEASURED_PROP = "anatomic_hand_measured"      # Hand from Measurements: the columns asked and measured (mm)
SKELETON_PROP = "anatomic_hand_skeleton"      # the hand's own skeleton (backend io.skeleton_record, JSON text)
CONTROLS_PROP = "anatomic_hand_controls"      # the finger controls' driven channels (properties.py), JSON text
TUNING_PROP = "anatomic_hand_preset_tuning"   # presets fitted to a rigged mesh's or personal hand's skin (JSON)
CORRECTIVES_PROP = "anatomic_hand_correctives"  # the names of the skin's pose-corrective shape keys
# the finger controls themselves are plain custom properties: curl_thumb ... curl_little, spread, pinch
# --- on other objects -------------------------------------------------------------------------------------
PHOTO_PROP = "anatomic_hand_photo"            # an image empty holding a photo to personalise from
MARKER_PROP = "anatomic_hand_marker"          # a feature-point marker's name, on its empty
VARIANCE_ATTRIBUTE = "anatomic_hand_variance"  # float point attribute of the skin in model renders
CACHE_FOLDER = "anatomic_hand_cache"          # the bakes' point caches, beside the .blend or in the temp folder


def is_hand(ob) -> bool:
    """Whether ``ob`` is an armature this add-on made."""
    return ob is not None and ob.type == "ARMATURE" and PROP_OWNER in ob


def is_rigged_mesh(arm) -> bool:
    """Whether a hand armature rigs an artist's mesh (Rig Selected Mesh), whose topology is not the
    reference's: the shape model and the muscles' mechanical skin do not apply to it."""
    return RIGGED_MESH_PROP in arm


def refuse_rigged_mesh(arm, what: str):
    """Raise :class:`AnatomicHandError` for a Rig Selected Mesh armature: ``what`` needs the reference's
    topology, and writing it onto the artist's mesh would destroy that mesh."""
    from ..backend.errors import AnatomicHandError

    if is_rigged_mesh(arm):
        raise AnatomicHandError(f"{arm.name} rigs an artist's mesh ({arm[RIGGED_MESH_PROP]}): {what} needs a hand "
                                f"built by Anatomic Hand (the reference's topology); nothing was changed")


def refuse_personal_shape(arm):
    """Raise :class:`AnatomicHandError` for a personal hand (built from a reference folder): the shape
    model's sliders start from the model's mean hand, which would replace the hand's own shape."""
    from ..backend.errors import AnatomicHandError

    if arm.get(REFERENCE_PROP):
        raise AnatomicHandError(f"{arm.name} is a personal hand: shape sliders would replace its own shape by the "
                                f"model's mean hand; add the built-in hand (Add > Anatomic Hand) for the sliders")


def hand_reference(arm):
    """``(reference, muscle grids or None)`` of a hand armature: the personal reference folder it was built
    from (a warped hand) if it has one, else the built-in reference of its side."""
    from ..backend.reference_files import resolve_reference
    from .files import resolved

    folder = arm.get(REFERENCE_PROP)
    return resolve_reference(str(resolved(folder, arm)) if folder else None, arm[PROP_OWNER])


def hand_skeleton(arm):
    """The skeleton a hand armature's controls, presets and shape sync pose: the one stored on the armature
    when it was built (joint centres, frames and ranges of *this* rig: the built-in reference's, a personal
    hand's, or the one fitted into an artist's mesh); for a hand from an older version, its reference's."""
    text = arm.get(SKELETON_PROP)
    if not text:
        return hand_reference(arm)[0].skeleton
    return _skeleton_from_record(text)


@functools.lru_cache(maxsize=32)
def _skeleton_from_record(text):
    from ..backend import io

    return io.read_skeleton_record(text)
