"""Anatomy as data: one table per concept, each number beside its source (STYLE.md item 8).

Angles are in degrees, lengths in millimetres. Sign conventions of joint angles (right hand; the left hand
uses the same numbers, its axes are mirrored in :mod:`.skeleton`):

* ``flexion``: rotation about the bone's z axis, positive toward the palm (ISB flexion).
* ``ulnar_deviation``: rotation about the bone's x axis, positive toward the little-finger side. For the
  fingers this is ab/adduction measured the same way on every digit (positive = ulnar).
* ``axial_rotation``: roll about the bone's y axis (the shaft).
* ``pronation``: forearm rotation about the ulna-head-to-radius-head axis, positive = pronation.
* ``elbow_flexion``: positive = elbow flexion.

Zero of every angle is the reference rest pose, which is built as the anatomical neutral position
(fingers straight and in line, wrist neutral, forearm in the anatomical position, elbow extended).
"""
from __future__ import annotations

from dataclasses import dataclass

from .. import naming

# --------------------------------------------------------------------------------------------------------
# Sources (short keys used in the tables below)
# --------------------------------------------------------------------------------------------------------
SOURCES = {
    "eaton": "C. Eaton, Electronic Textbook of Hand Surgery, normal active range of motion (via shared/ANATOMY.md)",
    "aaos": "American Academy of Orthopaedic Surgeons, Joint Motion: Method of Measuring and Recording (1965)",
    "myohand": "OpenSim MoBL-ARMS hand / MyoHand model, joint-centre segment lengths and MCP abduction limits",
    "albrecht2003": "Albrecht, Haber, Seidel 2003, sec. 3: CMC2/3 fixed, CMC4/5 two DOFs with a very small range; "
                    "the thumb CMC's rotation depends on its flexion / extension",
    "elshennawy2001": "El-Shennawy et al. 2001, J Hand Surg Am 26:1030-1035 (4th/5th CMC mobility) - "
                      "order of magnitude only",
    "estimate": "modelling estimate, no single published figure; chosen small and stated here so it can be replaced",
    "ibeachu2011": "Ibeachu et al. 2011, Asian J Med Sci 3(8): right-hand length men 190.2 / women 176.2 mm",
    "pheasant": "Pheasant, Bodyspace: hand breadth at the metacarpal heads, men P50 85 mm, women P50 75 mm",
    "winter2009": "D. A. Winter, Biomechanics and Motor Control of Human Movement, 4th ed. (2009), Table 4.1 "
                  "(after Dempster 1955): segment densities hand 1.16, forearm 1.13, upper arm 1.07 g/cm^3",
    "design": "this project's reference-hand layout (a modelling choice, checked against the size table by tests)",
    "kapandji": "I. A. Kapandji, The Physiology of the Joints, vol. 1 (upper limb): the finger MCP joints' "
                "collateral ligaments are slack in extension and taut in flexion, so that lateral movement is "
                "free with the finger straight and all but impossible in full flexion",
}


@dataclass(frozen=True)
class Dof:
    """One rotational degree of freedom of a joint, in the child bone's rest frame (right hand)."""

    name: str
    axis: tuple[float, float, float]
    min_deg: float
    max_deg: float
    source: str


def _dof(name, axis, lo, hi, source):
    return Dof(name, axis, float(lo), float(hi), source)


Z = (0.0, 0.0, 1.0)
X = (1.0, 0.0, 0.0)
Y = (0.0, 1.0, 0.0)
NEG_Z = (0.0, 0.0, -1.0)
NEG_X = (-1.0, 0.0, 0.0)

# Ranges of motion (active, adults). Extension / hyperextension are negative flexion.
WRIST = (
    _dof("flexion", Z, -70, 75, "eaton"),           # extension 70 / flexion 75
    _dof("ulnar_deviation", X, -20, 35, "eaton"),   # radial 20 / ulnar 35
)
FINGER_MCP = (
    _dof("flexion", Z, -45, 90, "eaton"),           # hyperextension up to 45 / flexion 90
    _dof("ulnar_deviation", X, -20, 20, "myohand"),  # ab/adduction about +/-15..20 (ANATOMY.md)
    _dof("axial_rotation", Y, -10, 10, "estimate"),  # the small coupled roll of paper 2 sec. 3
)
# The finger MCP's ab/adduction range narrows as the joint flexes (kapandji): the share of the range above
# that is left at full flexion, and linear in between (both estimates; the qualitative fact is kapandji's).
# Applied where the joints are moved by forces (the muscle model), which has no ligaments of its own.
MCP_LATERAL_SHARE_AT_FULL_FLEXION = 0.1
MCP_LATERAL_SOURCE = ("kapandji", "estimate")
FINGER_PIP = (_dof("flexion", Z, 0, 100, "eaton"),)
FINGER_DIP = (_dof("flexion", Z, 0, 80, "eaton"),)        # AAOS gives 90
THUMB_CMC = (
    _dof("flexion", Z, -60, 15, "eaton"),          # radial abduction 60 (as extension in the palm plane)
    _dof("ulnar_deviation", X, -45, 10, "eaton"),  # palmar abduction 45 (toward -x of the thumb frame)
    _dof("axial_rotation", Y, -15, 15, "estimate"),  # opposition roll; paper 2 models CMC1 with 3 DOFs
)
# The thumb CMC's roll is not free: it follows palmar abduction, the conjunct rotation of the saddle joint
# whose two axes are not perpendicular (paper 2 sec. 3, "dependencies between the flexion / extension and
# rotation axes"; kapandji: the thumb pronates as it moves into opposition). Roll = -THUMB_CONJUNCT_ROLL x
# ulnar_deviation (palmar abduction is negative): the whole roll range over the whole palmar abduction, 15 of
# 45 degrees (estimate).
THUMB_CONJUNCT_ROLL = 15.0 / 45.0
THUMB_CONJUNCT_SOURCE = ("albrecht2003", "kapandji", "estimate")
THUMB_MCP = (_dof("flexion", Z, -10, 55, "eaton"),)        # extension 10 / flexion 55
THUMB_IP = (_dof("flexion", Z, -15, 80, "eaton"),)         # hyperextension 15 / flexion 80
RING_CMC = (
    _dof("flexion", Z, 0, 10, "elshennawy2001"),
    _dof("ulnar_deviation", X, -5, 5, "estimate"),
)
LITTLE_CMC = (
    _dof("flexion", Z, 0, 15, "elshennawy2001"),
    _dof("ulnar_deviation", X, -5, 5, "estimate"),
)
# In the wrist-rooted tree the radius carries the wrist seen from the hand: the same anatomical angles,
# about the negated axes (flexing the hand toward the palm = turning the arm the other way about the wrist).
RADIUS = (
    _dof("flexion", NEG_Z, -70, 75, "eaton"),
    _dof("ulnar_deviation", NEG_X, -20, 35, "eaton"),
)
# Pronation-supination: the kinematic ulna lies on the pronation axis (ulna head -> radius head, paper 1),
# so the DOF turns about its shaft; the axis points distally, so positive = pronation. Supination 85 /
# pronation 70.
FOREARM = (_dof("pronation", (0.0, -1.0, 0.0), -85, 70, "eaton"),)
ELBOW = (_dof("elbow_flexion", NEG_Z, 0, 145, "eaton"),)


# --------------------------------------------------------------------------------------------------------
# Sizes (targets the reference hand is checked against)
# --------------------------------------------------------------------------------------------------------
# joint-centre segment lengths MCP->PIP and PIP->DIP, mm (myohand, via ANATOMY.md)
FINGER_SEGMENTS_MM = {
    2: (42.6, 25.1),
    3: (44.7, 29.1),
    4: (40.4, 24.9),
    5: (36.1, 21.0),
}
HAND_LENGTH_MM = (180.0, 195.0)        # wrist crease to middle fingertip, 50th-percentile adult (ibeachu2011)
HAND_BREADTH_MM = (80.0, 90.0)         # at the metacarpal heads (pheasant)
FOREARM_LENGTH_MM = (240.0, 270.0)     # wrist to elbow joint centre (design, see issue 2)

# Segment densities, g/cm^3 (winter2009). Bone-plus-tissue masses are volume x density.
DENSITY_G_PER_CM3 = {"hand": 1.16, naming.FOREARM: 1.13, naming.UPPER_ARM: 1.07}


def density_g_per_cm3(base: str) -> float:
    """The tissue density of the segment a bone belongs to (forearm, upper arm, or the hand)."""
    if base in (naming.RADIUS, naming.ULNA):
        return DENSITY_G_PER_CM3[naming.FOREARM]
    return DENSITY_G_PER_CM3[naming.UPPER_ARM if base == naming.HUMERUS else "hand"]


# --------------------------------------------------------------------------------------------------------
# Landmarks (ANATOMY.md) and photo feature points (paper 2 sec. 5.1)
# --------------------------------------------------------------------------------------------------------
LANDMARKS = (
    ("elbow_pit", "wrist_radial", "wrist_ulnar")
    + tuple(naming.tip(d) for d in naming.DIGITS)
    + tuple(naming.mcp(d) for d in naming.DIGITS)
    + (naming.THUMB_IP,)
    + tuple(naming.pip(d) for d in naming.FINGERS)
    + tuple(naming.dip(d) for d in naming.FINGERS)
)
INIT_LANDMARKS = ("wrist_radial", "wrist_ulnar", "tip3")
FEATURE_POINTS = (
    tuple(naming.tip(d) for d in naming.DIGITS)
    + tuple(naming.dip(d) for d in naming.FINGERS)
    + (naming.THUMB_IP,)
    + tuple(naming.pip(d) for d in naming.FINGERS)
    + tuple(naming.mcp(d) for d in naming.DIGITS)
    + tuple(naming.web(d) for d in (1, 2, 3, 4)) + ("wrist_radial", "wrist_ulnar", "ulna_head")
)
assert len(LANDMARKS) == 22 and len(FEATURE_POINTS) == 26
