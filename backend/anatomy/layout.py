"""Rest-pose layout of the procedural reference (right hand), in millimetres. Source: "design" in
:mod:`.tables` (a modelling choice; tests check it against the published sizes).

World frame (ISB global frame, anatomical position): x anterior (the palm faces +x), y up (proximal),
z to the right, which is radial for the right hand. The wrist joint centre is the origin.

Finger segment lengths are the MyoHand joint-centre figures of ANATOMY.md; the metacarpal, thumb and arm
positions are chosen so that the hand length, breadth and forearm length land in the published ranges.
"""
from __future__ import annotations

import numpy as np

WRIST = np.array([0.0, 0.0, 0.0])
ELBOW = np.array([-1.5, 255.0, -3.0])        # a slight carrying angle: no bone exactly vertical
HUMERUS_TOP = np.array([-2.0, 312.0, -9.0])  # end of the upper-arm stub's bone (carrying angle ~6 deg)
ULNA_HEAD = np.array([-4.0, 12.0, -19.0])    # distal ulna, on the pronation axis
ULNA_TOP = np.array([-8.0, 268.0, -8.0])     # olecranon end
RADIUS_DISTAL = np.array([0.0, 7.0, 9.0])    # centre of the distal radius
RADIUS_HEAD = np.array([0.0, 247.0, 15.0])   # proximal radius, on the pronation axis

# digit -> carpometacarpal joint centre (metacarpal base)
CMC = {
    1: np.array([8.0, -18.0, 22.0]),
    2: np.array([0.0, -24.0, 14.0]),
    3: np.array([0.0, -23.0, 4.0]),
    4: np.array([0.0, -22.0, -8.0]),
    5: np.array([1.0, -20.0, -16.0]),
}
# digit -> metacarpophalangeal joint centre (metacarpal head); the thumb's is computed below
MCP = {
    2: np.array([0.0, -86.0, 31.0]),
    3: np.array([-1.0, -89.0, 10.0]),
    4: np.array([0.0, -85.0, -10.0]),
    5: np.array([2.0, -78.0, -28.0]),
}
# finger direction in the rest pose: angle from -y toward +z (radial), degrees
FINGER_SPREAD_DEG = {2: 9.0, 3: 2.0, 4: -5.0, 5: -13.0}
# DIP joint centre to skin fingertip along the distal phalanx, mm
FINGER_TIP_MM = {2: 22.0, 3: 24.0, 4: 23.0, 5: 20.0}

# thumb: unit directions of M1, PP1, PD1 and their joint-centre lengths (CMC->MCP, MCP->IP, IP->tip)
THUMB_DIRS = (np.array([0.35, -0.78, 0.52]), np.array([0.25, -0.88, 0.40]), np.array([0.15, -0.93, 0.33]))
THUMB_LENGTHS_MM = (44.0, 31.0, 26.0)
# the direction the thumb pad faces (the thumb's volar x axis before orthogonalisation)
THUMB_VOLAR = np.array([0.5, 0.0, -0.87])

# carpal bones: centre and semi-axes (x, y, z), mm; their frames are that of the third metacarpal
CARPALS = {
    "scaphoid": ((1.0, 2.0, 13.0), (5.0, 7.5, 4.5)),
    "lunate": ((0.0, 4.0, 2.5), (5.0, 4.5, 4.5)),
    "triquetrum": ((-1.0, 2.5, -8.5), (4.5, 4.5, 4.0)),
    "pisiform": ((7.5, 0.0, -12.0), (3.0, 3.5, 3.0)),
    "trapezium": ((6.0, -12.0, 19.0), (5.0, 4.5, 4.5)),
    "trapezoid": ((1.0, -12.5, 11.0), (4.5, 4.5, 3.5)),
    "capitate": ((0.0, -11.0, 1.5), (5.5, 7.0, 4.5)),
    "hamate": ((0.0, -12.0, -9.0), (5.5, 6.5, 4.5)),
}


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def finger_direction(d: int) -> np.ndarray:
    a = np.radians(FINGER_SPREAD_DEG[d])
    return np.array([0.0, -np.cos(a), np.sin(a)])


def digit_joints(d: int) -> list[np.ndarray]:
    """Joint centres of digit ``d`` from the CMC to the skin tip: [CMC, MCP, (PIP,) DIP/IP, tip]."""
    if d == 1:
        pts = [CMC[1]]
        for direction, length in zip(THUMB_DIRS, THUMB_LENGTHS_MM):
            pts.append(pts[-1] + length * unit(direction))
        return pts
    from .tables import FINGER_SEGMENTS_MM

    direction = finger_direction(d)
    pip = MCP[d] + FINGER_SEGMENTS_MM[d][0] * direction
    dip = pip + FINGER_SEGMENTS_MM[d][1] * direction
    tip = dip + FINGER_TIP_MM[d] * direction
    return [CMC[d], MCP[d], pip, dip, tip]
