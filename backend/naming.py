"""One place for bone names, sides and mirroring (STYLE.md item 6).

Backend tables use *base names* (``"proximal2"``). Everything that leaves the backend as a file or a
Blender object uses *full names* with a side suffix (``"proximal2.R"``), so that Blender's mirror tools
pair left and right bones. No other module builds a name by pasting strings.
"""
from __future__ import annotations

SIDES = ("right", "left")
_SUFFIX = {"right": ".R", "left": ".L"}

DIGITS = (1, 2, 3, 4, 5)
DIGIT_NAMES = {1: "thumb", 2: "index", 3: "middle", 4: "ring", 5: "little"}
CARPALS = ("scaphoid", "lunate", "triquetrum", "pisiform", "trapezium", "trapezoid", "capitate", "hamate")


def check_side(side: str) -> str:
    """Return ``side`` if it is ``"right"`` or ``"left"``, else raise ``ValueError``."""
    if side not in SIDES:
        raise ValueError(f"side must be 'right' or 'left', not {side!r}")
    return side


def full_name(base: str, side: str) -> str:
    """``full_name("distal2", "left") == "distal2.L"``."""
    return base + _SUFFIX[check_side(side)]


def split_name(name: str) -> tuple[str, str | None]:
    """Inverse of :func:`full_name`; a name without a suffix returns side ``None``."""
    for side, suffix in _SUFFIX.items():
        if name.endswith(suffix):
            return name[: -len(suffix)], side
    return name, None


def mirror_name(name: str) -> str:
    """``"radius.R"`` <-> ``"radius.L"``; names without a side are returned unchanged."""
    base, side = split_name(name)
    if side is None:
        return name
    return full_name(base, "left" if side == "right" else "right")


# The arm's bones, and the bone that carries the wrist's angles (the hand's root in the kinematic tree).
RADIUS, ULNA, HUMERUS = "radius", "ulna", "humerus"
WRIST = "wrist"            # the skeleton's root: the wrist's centre, between the forearm and the hand
ARM_BONES = (HUMERUS, ULNA, RADIUS)
# Scaling groups (paper 1 sec. 2.1): a part of the skeleton scaled along its bones (``:par``), across
# them (``:perp``) or in its thickness alone (``:thick``); parts are bones, digits (``digit2``) or the regions
# below.
FOREARM, UPPER_ARM, PALM = "forearm", "upper_arm", "palm"


def along(part: str) -> str:
    """Scaling group of ``part`` along its bones: ``along("digit2") == "digit2:par"``."""
    return f"{part}:par"


def across(part: str) -> str:
    """Scaling group of ``part`` across its bones: ``across("palm") == "palm:perp"``."""
    return f"{part}:perp"


def thick(part: str) -> str:
    """Scaling group of ``part``'s thickness, palm to back (the bones' x axis) alone: ``"palm:thick"``."""
    return f"{part}:thick"


def digit(d: int) -> str:
    """The scaling part of a whole digit: ``"digit2"``."""
    return f"digit{d}"


def finger(d: int) -> str:
    """Name of a finger's group in the registration hierarchy: ``"finger2"``."""
    return f"finger{d}"


def metacarpal(d: int) -> str:
    return f"metacarpal{d}"


def proximal(d: int) -> str:
    return f"proximal{d}"


def middle(d: int) -> str:
    """Middle phalanx; the thumb (digit 1) has none."""
    if d == 1:
        raise ValueError("the thumb has no middle phalanx")
    return f"middle{d}"


def distal(d: int) -> str:
    return f"distal{d}"


# the hand's root: the third metacarpal carries the wrist's angles (flexion, deviation) in the hand's DOFs
HAND_ROOT = metacarpal(3)


def phalanges(d: int) -> tuple[str, ...]:
    """The phalanges of digit ``d``, proximal to distal."""
    if d == 1:
        return (proximal(1), distal(1))
    return (proximal(d), middle(d), distal(d))


def digit_of(base: str) -> int | None:
    """Digit number of a metacarpal or phalanx base name, else ``None``."""
    for prefix in ("metacarpal", "proximal", "middle", "distal"):
        if base.startswith(prefix) and base[len(prefix):].isdigit():
            return int(base[len(prefix):])
    return None


def collection_of(base: str) -> str:
    """Bone collection an artist sees in Blender (Arm, Wrist, Thumb, Index, Middle, Ring, Little)."""
    if base in ARM_BONES:
        return "Arm"
    d = digit_of(base)
    if d is None or base == HAND_ROOT:
        return "Wrist"
    return DIGIT_NAMES[d].capitalize()


# Blender objects and collections of a built hand (each also gets the side suffix, :func:`full_name`)
ARMATURE = "AnatomicHand"          # the armature, and the collection holding the hand's objects
SKIN = "HandSkin"
PERSONAL_ARMATURE, PERSONAL_SKIN = "PersonalHand", "PersonalSkin"    # the demo's second hand
BONE_MESHES, LANDMARK_EMPTIES = "HandBones", "HandLandmarks"         # child collections
_BONE_MESH, _LANDMARK = "bone_", "lm_"


def bone_mesh(base: str, side: str) -> str:
    """Name of a bone's mesh object: ``bone_mesh("radius", "right") == "bone_radius.R"``."""
    return full_name(_BONE_MESH + base, side)


def landmark_empty(name: str, side: str) -> str:
    """Name of a landmark's empty: ``landmark_empty("tip2", "right") == "lm_tip2.R"``."""
    return full_name(_LANDMARK + name, side)


def landmark_of_empty(name: str) -> str | None:
    """Inverse of :func:`landmark_empty`: the landmark's name, or ``None`` for another object."""
    base, _ = split_name(name)
    return base[len(_LANDMARK):] if base.startswith(_LANDMARK) else None


def photo_marker(name: str) -> str:
    """Name of the empty marking a clicked feature point or ruler mark on a photo: ``"fp_tip2"``."""
    return "fp_" + name


def shape_key(k: int) -> str:
    """Name of the shape key of shape-model mode k (0-based): ``"Shape 01"``."""
    return f"Shape {k + 1:02d}"


def corrective_key(bone: str, dof_label: str, angle_deg: float) -> str:
    """Name of the shape key of a pose corrective (:mod:`.correctives`): ``"corrective middle2.R flexion +100"``,
    the bone's full name, its DOF's label and the sample's angle in whole degrees."""
    return f"corrective {bone} {dof_label} {angle_deg:+.0f}"


def combination_key(pose: str, side: str, fraction: float) -> str:
    """Name of a combination corrective (:func:`.correctives.combined`): ``"corrective fist.R 60%"``, the
    named pose it was sampled on, its side's suffix and how far along the pose from rest."""
    return f"corrective {full_name(pose, side)} {100 * fraction:.0f}%"


# Landmark and feature-point names (ANATOMY.md): a joint's landmark is named after the joint and its digit.
def tip(d: int) -> str:
    """Fingertip landmark of digit ``d``: ``"tip2"``."""
    return f"tip{d}"


def mcp(d: int) -> str:
    """Metacarpophalangeal knuckle of digit ``d``: ``"mcp2"``."""
    return f"mcp{d}"


def pip(d: int) -> str:
    """Proximal interphalangeal joint of finger ``d`` (2-5; the thumb has :data:`THUMB_IP`)."""
    return f"pip{d}"


def dip(d: int) -> str:
    """Distal interphalangeal joint of finger ``d`` (2-5)."""
    return f"dip{d}"


def web(d: int) -> str:
    """The web between digit ``d`` and the next: ``web(1) == "web12"``."""
    return f"web{d}{d + 1}"


THUMB_IP = "ip1"           # the thumb's interphalangeal joint
FINGERS = (2, 3, 4, 5)


def digit_chain(d: int) -> tuple[str, ...]:
    """A digit's joint landmarks from the wrist outward to its tip."""
    if d == 1:
        return (mcp(1), THUMB_IP, tip(1))
    return (mcp(d), pip(d), dip(d), tip(d))
