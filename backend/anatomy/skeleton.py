"""The reference's skeleton table: its bones, parents, ISB rest frames, joint centres and degrees of freedom
(the datatype is :class:`..skeleton.Skeleton`).

The tree is wrist-rooted (paper 1 fig. 1b): an artificial root ``wrist`` with the orientation of the third
metacarpal; the hand branch (``metacarpal3`` carries global hand motion, the carpals are rigid with it,
the other metacarpals hang from it, then the phalanges) and the arm branch (``radius`` -> ``ulna``, which
rotates about the ulna-head-to-radius-head axis for pronation-supination, -> ``humerus`` for the elbow).
"""
from __future__ import annotations

import numpy as np

from .. import naming
from ..skeleton import Skeleton
from . import layout, tables

# (base name, parent base name, DOFs, deforms the skin)
_HAND_TABLE: list[tuple[str, str | None, tuple, bool]] = [
    ("wrist", None, (), False),
    ("metacarpal3", "wrist", tables.WRIST, True),
    *[(c, "metacarpal3", (), False) for c in naming.CARPALS],
    ("metacarpal1", "metacarpal3", tables.THUMB_CMC, True),
    ("metacarpal2", "metacarpal3", (), True),
    ("metacarpal4", "metacarpal3", tables.RING_CMC, True),
    ("metacarpal5", "metacarpal3", tables.LITTLE_CMC, True),
    ("proximal1", "metacarpal1", tables.THUMB_MCP, True),
    ("distal1", "proximal1", tables.THUMB_IP, True),
]
for _d in (2, 3, 4, 5):
    _HAND_TABLE += [
        (naming.proximal(_d), naming.metacarpal(_d), tables.FINGER_MCP, True),
        (naming.middle(_d), naming.proximal(_d), tables.FINGER_PIP, True),
        (naming.distal(_d), naming.middle(_d), tables.FINGER_DIP, True),
    ]
_HAND_TABLE += [
    ("radius", "wrist", tables.RADIUS, True),
    ("ulna", "radius", tables.FOREARM, True),
    ("humerus", "ulna", tables.ELBOW, True),
]
BONE_TABLE = tuple(_HAND_TABLE)
BASE_NAMES = tuple(row[0] for row in BONE_TABLE)

def frame_from(y_axis, x_hint) -> np.ndarray:
    """World-to-bone rotation with the given y axis and x as close to ``x_hint`` as possible."""
    y = layout.unit(y_axis)
    x = np.asarray(x_hint, dtype=float) - np.dot(x_hint, y) * y
    x = x / np.linalg.norm(x)
    z = np.cross(x, y)
    return np.array([x, y, z])


def _reference_geometry():
    """Joint centres, tails and frames of the right reference, keyed by base name."""
    volar = np.array([1.0, 0.0, 0.0])
    geo = {}
    j3 = layout.digit_joints(3)
    m3_frame = frame_from(layout.WRIST - j3[1], volar)
    # the root's bone points dorsally, at right angles to both branches (a bone antiparallel to its child
    # is the singular case of Blender's roll math); its frame is that of the third metacarpal
    geo["wrist"] = (layout.WRIST, layout.WRIST - 20.0 * m3_frame[0], m3_frame)
    geo["metacarpal3"] = (layout.WRIST, j3[1], m3_frame)
    for name, (centre, semi) in layout.CARPALS.items():
        c = np.array(centre)
        geo[name] = (c + semi[1] * m3_frame[1], c - semi[1] * m3_frame[1], m3_frame)
    for d in naming.DIGITS:
        joints = layout.digit_joints(d)
        bones = (naming.metacarpal(d),) + naming.phalanges(d)
        for k, bone in enumerate(bones):
            if bone == "metacarpal3":
                continue
            hint = layout.THUMB_VOLAR if d == 1 else volar
            geo[bone] = (joints[k], joints[k + 1], frame_from(joints[k] - joints[k + 1], hint))
    geo["radius"] = (layout.WRIST, layout.ELBOW, frame_from(layout.ELBOW - layout.WRIST, volar))
    # the ulna's kinematic bone lies on the pronation axis (ulna head -> radius head), so pronation is a
    # rotation about its own shaft axis; the ulna's bone mesh keeps its anatomical shape
    geo["ulna"] = (layout.ULNA_HEAD, layout.RADIUS_HEAD,
                   frame_from(layout.RADIUS_HEAD - layout.ULNA_HEAD, volar))
    geo["humerus"] = (layout.ELBOW, layout.HUMERUS_TOP, frame_from(layout.HUMERUS_TOP - layout.ELBOW, volar))
    return geo


def build_reference_skeleton(side: str = "right") -> Skeleton:
    """The reference skeleton (deterministic). Left is the mirror image of right."""
    naming.check_side(side)
    geo = _reference_geometry()
    pos = {b: i for i, b in enumerate(BASE_NAMES)}
    heads = np.array([geo[b][0] for b in BASE_NAMES], dtype=float)
    tails = np.array([geo[b][1] for b in BASE_NAMES], dtype=float)
    frames = np.array([geo[b][2] for b in BASE_NAMES], dtype=float)
    dof_bone, axis, lo, hi, labels, sources = [], [], [], [], [], []
    for b, (name, _parent, dofs, _deform) in enumerate(BONE_TABLE):
        for dof in dofs:
            a = np.array(dof.axis, dtype=float)
            dof_bone.append(b)
            axis.append(a / np.linalg.norm(a))
            lo.append(np.radians(dof.min_deg))
            hi.append(np.radians(dof.max_deg))
            labels.append(dof.name)
            sources.append(dof.source)
    right = Skeleton(
        side="right", base_names=BASE_NAMES,
        parents=np.array([pos[p] if p else -1 for _, p, _, _ in BONE_TABLE], dtype=np.int64),
        heads=heads, tails=tails, frames=frames,
        deform=np.array([row[3] for row in BONE_TABLE]),
        dof_bone=np.array(dof_bone, dtype=np.int64), dof_axis=np.array(axis),
        dof_min=np.array(lo), dof_max=np.array(hi), dof_labels=tuple(labels), dof_sources=tuple(sources),
    )
    return right if side == "right" else right.mirrored()
