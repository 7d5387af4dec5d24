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
    if base in ("radius", "ulna", "humerus"):
        return "Arm"
    d = digit_of(base)
    if d is None or (base == metacarpal(3)):
        return "Wrist"
    return DIGIT_NAMES[d].capitalize()


def shape_key(k: int) -> str:
    """Name of the shape key of shape-model mode k (0-based): ``"Shape 01"``."""
    return f"Shape {k + 1:02d}"
