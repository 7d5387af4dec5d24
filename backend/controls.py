"""Finger controls artists expect: one curl value per digit spread over its joints with anatomical coupling,
a spread value, and named poses. All results stay inside the joint ranges.

Coupling (not an equal split): the distal joint follows the proximal interphalangeal joint at about two
thirds of its angle (Rijpkema and Girard 1991, "Computer animation of knowledge-based human grasping";
confirmed in vivo by Hahn et al. 1995), and the MCP leads slightly less than the PIP in a closing fist
(Hume et al. 1990, functional range of motion: fist MCP ~85, PIP ~100-105, DIP ~65-80 degrees). A finger
MCP's ab/adduction narrows as it flexes (anatomy/tables.py ``MCP_LATERAL_SHARE_AT_FULL_FLEXION``, as in the
muscle model), and the thumb CMC's roll follows its palmar abduction (:func:`with_conjunct_roll`). A curled
finger's MCP roll is 0 (no muscle of paper 2's table 1 turns it). Curling, the thumb passes over the closing
fingers (:data:`THUMB_LIFT_DEG`), and spreading narrows with flexion.

Angles are anatomical: on a rig fitted to an artist's mesh, whose rest is the mesh as modelled, the controls
undo the fit's bend of the digits (:func:`fitted_angles`), so a curl or a preset is the same hand pose on every
rig; the wrist, forearm and elbow stay where they are.

The named poses and the ends of the curl and spread controls leave no digit's skin more than 1 mm inside
another digit or the palm, on the reference hands and on the built-in shape model's +-3 SD shapes of its first
two modes (issue 18, measured by :mod:`.contact` in tests/test_presets.py; the figures are in its docstring).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import kinematics, naming
from .anatomy import tables
from .anatomy.skeleton import BONE_TABLE
from .rotations import axis_angle
from .skeleton import Skeleton

DIP_PIP_RATIO = 2.0 / 3.0         # Rijpkema & Girard 1991
# full-curl joint angles, degrees: finger MCP and PIP (Hume et al. 1990: fist MCP ~85, PIP ~100-105; the PIP a
# little less, so that the fingertips rest on the palm's skin without sinking into it) and the fifth
# metacarpal's flexion that cups the palm (inside the El-Shennawy et al. 2001 range); the thumb's (the fist's
# thumb, lying over the index's and middle finger's middle phalanges): CMC opposition (flexion across the palm)
# and palmar abduction (negative), MCP and IP flexion, inside the Eaton ranges
FIST_DEG = {"mcp": 89.0, "pip": 97.0, "cmc5": 4.5}
THUMB_CURL_DEG = {"cmc": 8.0, "abduction": -19.0, "mcp": 55.0, "ip": 79.0}
# On its way the thumb passes over the closing fingers, not through them: its MCP and IP follow the square of
# the curl (the thumb wraps last, as in a closing fist) and its palmar abduction gains this much at half curl,
# none at the ends (a sine of the curl), degrees; design
THUMB_LIFT_DEG = -20.0
# curling fingers converge toward the scaphoid: MCP ulnar deviation at full curl (index ulnar, ring and little
# radial), degrees, inside what the flexed MCP allows (with_mcp_lateral_limit)
CONVERGENCE_DEG = {2: 2.0, 3: 0.0, 4: -1.5, 5: -1.5}
# MCP ulnar deviation at spread = +1 (negative = radial; the thumb: CMC flexion, negative = radial abduction)
# and at spread = -1 (the fingers side by side, touching), degrees; design, inside the +/-20 range
SPREAD_DEG = {1: -35.0, 2: -15.0, 3: -3.0, 4: 10.0, 5: 18.0}
CLOSE_DEG = {1: 10.0, 2: 11.0, 3: 2.0, 4: -6.0, 5: -15.0}
# the pinch: thumb and index pads meet (tip-to-tip), the other fingers in a relaxed cascade, degrees. The thumb's
# IP 25.5 (session 18; was 27): the pads 0.37 mm apart on the linear-blend skin and 0.17 on the pose correctives'
# fuller one (at 27: 0.25 mm, and the corrected pads crossed each other in 4 face pairs; at 24: 0.53 and 0.49,
# but the muscle bake's pinch then ended with its pads 2.95 mm apart, at the 3 mm limit; at 25.5: 2.67)
PINCH_INDEX_DEG = {"mcp": 64.0, "pip": 51.0}
PINCH_THUMB_DEG = {"cmc": 1.0, "abduction": -24.0, "mcp": 34.0, "ip": 25.5}
PINCH_REST_DEG = {3: (25.0, 30.0), 4: (30.0, 35.0), 5: (35.0, 40.0)}      # digit: (MCP, PIP)
# A curl value above 1 bends a finger past the designed full curl, until its MCP (90 degrees) and PIP (100)
# reach the ends of their ranges at 1.01 and 1.03: only a preset fitted to a hand's skin asks for it
# (``control_drivers.Tuning.reach``: short fingers on a long palm)
CURL_MAX = 1.04


def with_conjunct_roll(skel: Skeleton, angles) -> np.ndarray:
    """``angles (D,)`` with the thumb CMC's roll set by its palmar abduction (anatomy/tables.py,
    ``THUMB_CONJUNCT_ROLL``), inside its range. Every pose this module makes, and the muscle model, use it."""
    out = np.array(angles, float)
    cmc = naming.metacarpal(1)
    roll, abduction = skel.dof(cmc, "axial_rotation"), skel.dof(cmc, "ulnar_deviation")
    out[roll] = np.clip(-tables.THUMB_CONJUNCT_ROLL * out[abduction], skel.dof_min[roll], skel.dof_max[roll])
    return out


def mcp_lateral_limits(skel: Skeleton, angles) -> tuple[np.ndarray, np.ndarray]:
    """The ranges ``lo, hi (D,)`` at ``angles``: the skeleton's, with each finger MCP's ab/adduction range
    narrowed by the MCP's flexion, to ``MCP_LATERAL_SHARE_AT_FULL_FLEXION`` of it at full flexion (anatomy/
    tables.py). The muscle model's joint limits (``pseudo.joint_limits``) are these."""
    lo, hi = skel.dof_min.copy(), skel.dof_max.copy()
    for d in naming.FINGERS:
        side, share = skel.dof(naming.proximal(d), "ulnar_deviation"), _lateral_share(skel, angles, d)
        lo[side] *= share
        hi[side] *= share
    return lo, hi


def _lateral_share(skel: Skeleton, angles, d: int) -> float:
    """The share of finger ``d``'s MCP ab/adduction range left at its flexion in ``angles``."""
    flex = skel.dof(naming.proximal(d), "flexion")
    bent = float(np.clip(angles[flex] / skel.dof_max[flex], 0.0, 1.0))
    return 1.0 - (1.0 - tables.MCP_LATERAL_SHARE_AT_FULL_FLEXION) * bent


def with_mcp_lateral_limit(skel: Skeleton, angles) -> np.ndarray:
    """``angles (D,)`` with each finger MCP's ab/adduction inside its range narrowed by the MCP's flexion
    (:func:`mcp_lateral_limits`)."""
    out = np.array(angles, float)
    lo, hi = mcp_lateral_limits(skel, out)
    for d in naming.FINGERS:
        side = skel.dof(naming.proximal(d), "ulnar_deviation")
        out[side] = np.clip(out[side], lo[side], hi[side])
    return out


def fitted_angles(skel: Skeleton) -> np.ndarray:
    """``(D,)`` the anatomical angles at which a skeleton's rest pose holds its digits (the thumb's, ring's and
    little finger's CMC and every digit's phalanges): zero for the reference's and the shape model's slider
    skeletons; for a rig fitted to an artist's mesh (``rigging.rest_skeleton``: rest = the mesh as modelled)
    the angles of its fit, and for a personal hand (``kinematics.with_rest_bend``: a photo's pose, a measured
    hand's) the bend of its rest, by which each range was moved, read off the ranges against the bone table's.
    The wrist, forearm and elbow get 0: the controls leave them where they are."""
    out = np.zeros(skel.n_dofs)
    for i in np.flatnonzero(skel.digit_dofs):
        lo = _TABLE_MIN_DEG.get((skel.base_names[skel.dof_bone[i]], skel.dof_labels[i]))
        if lo is not None:
            out[i] = np.radians(lo) - skel.dof_min[i]
    return out


_TABLE_MIN_DEG = {(row[0], dof.name): dof.min_deg for row in BONE_TABLE for dof in row[2]}


def _anatomical(skel: Skeleton, angles=None):
    """``(skeleton with the anatomical ranges, the skeleton's own angles (D,) as anatomical ones, the fitted
    angles)``: the controls work in anatomical angles and hand back the skeleton's own (:func:`fitted_angles`)."""
    fitted = fitted_angles(skel)
    own = np.zeros(skel.n_dofs) if angles is None else np.array(angles, float)
    if not fitted.any():
        return skel, own, fitted
    anat = replace(skel, dof_min=skel.dof_min + fitted, dof_max=skel.dof_max + fitted)
    return anat, _compose(skel, fitted, own, +1), fitted


def _compose(skel: Skeleton, fitted, angles, sign: int) -> np.ndarray:
    """A fitted rig's joint turns from its rest, the fitted pose: anatomical angles of the rig's own
    (``sign`` +1: ``J(a) = J(fitted) J(own)``) or its own of anatomical ones (-1: ``J(own) = J(fitted)^T J(a)``),
    joint by joint (exact for a joint's orthogonal axes, where adding and subtracting angles is not)."""
    out = np.array(angles, float)
    for b in np.unique(skel.dof_bone[fitted != 0]):
        dofs = skel.dofs_of(b)
        axes = skel.dof_axis[dofs]
        J_fit, J = np.eye(3), np.eye(3)
        for axis, f, a in zip(axes, fitted[dofs], out[dofs]):
            J_fit, J = J_fit @ axis_angle(axis, f), J @ axis_angle(axis, a)
        out[dofs] = kinematics.decompose_joint(J_fit @ J if sign > 0 else J_fit.T @ J, axes)
    return out


def _finish(anat: Skeleton, angles, fitted) -> np.ndarray:
    """Anatomical ``angles (D,)`` inside the ranges, with the flexed MCPs' narrower ab/adduction and the thumb's
    conjunct roll, as the skeleton's own angles (inside its own ranges)."""
    a = with_conjunct_roll(anat, with_mcp_lateral_limit(anat, np.clip(angles, anat.dof_min, anat.dof_max)))
    if not fitted.any():
        return a
    return np.clip(_compose(anat, fitted, a, -1), anat.dof_min - fitted, anat.dof_max - fitted)


def _bend_finger(skel: Skeleton, angles, d: int, mcp_deg: float, pip_deg: float):
    """Set finger ``d``'s MCP and PIP flexion in ``angles`` (in place), its DIP at :data:`DIP_PIP_RATIO` of the PIP
    (of the PIP inside its range: a curl past 1 does not bend the DIP on alone)."""
    angles[skel.dof(naming.proximal(d), "flexion")] = np.radians(mcp_deg)
    angles[skel.dof(naming.middle(d), "flexion")] = np.radians(pip_deg)
    angles[skel.dof(naming.distal(d), "flexion")] = np.radians(DIP_PIP_RATIO * min(pip_deg, _PIP_MAX_DEG))


_PIP_MAX_DEG = tables.FINGER_PIP[0].max_deg


def _set_thumb(skel: Skeleton, angles, deg: dict):
    """Set the thumb's CMC flexion and palmar abduction, MCP and IP flexion (``deg`` as THUMB_CURL_DEG)."""
    cmc = naming.metacarpal(1)
    angles[skel.dof(cmc, "flexion")] = np.radians(deg["cmc"])
    angles[skel.dof(cmc, "ulnar_deviation")] = np.radians(deg["abduction"])
    angles[skel.dof(naming.proximal(1), "flexion")] = np.radians(deg["mcp"])
    angles[skel.dof(naming.distal(1), "flexion")] = np.radians(deg["ip"])


def _curled(skel: Skeleton, angles, curls: dict, spread: float):
    """Anatomical ``angles`` (in place) with the curls and the spread of :func:`finger_angles`."""
    dof = skel.dof
    for d, c in curls.items():
        c = float(np.clip(c, 0.0, 1.0 if d == 1 else CURL_MAX))     # the thumb's curl ends at its fist
        if d == 1:
            _set_thumb(skel, angles, {"cmc": THUMB_CURL_DEG["cmc"] * c, "mcp": THUMB_CURL_DEG["mcp"] * c * c,
                                      "abduction": THUMB_CURL_DEG["abduction"] * c + THUMB_LIFT_DEG * np.sin(np.pi * c),
                                      "ip": THUMB_CURL_DEG["ip"] * c * c})
        else:
            _bend_finger(skel, angles, d, FIST_DEG["mcp"] * c, FIST_DEG["pip"] * c)
            angles[dof(naming.proximal(d), "ulnar_deviation")] = np.radians(CONVERGENCE_DEG[d] * c)
            angles[dof(naming.proximal(d), "axial_rotation")] = 0.0       # no muscle rolls it (paper 2 table 1)
            if d == 5:
                angles[dof(naming.metacarpal(5), "flexion")] = np.radians(FIST_DEG["cmc5"] * c)
    s = float(np.clip(spread, -1.0, 1.0))
    if s:
        table = SPREAD_DEG if s > 0 else CLOSE_DEG
        for d in naming.FINGERS:       # a flexed MCP spreads less (its collateral ligaments are taut)
            share = _lateral_share(skel, angles, d)
            angles[dof(naming.proximal(d), "ulnar_deviation")] += np.radians(table[d] * abs(s)) * share
        thumb_free = 1.0 - float(np.clip(curls.get(1, 0.0), 0.0, 1.0))      # a curled thumb stays in the fist
        angles[dof(naming.metacarpal(1), "flexion")] += np.radians(table[1] * abs(s)) * thumb_free


def finger_angles(skel: Skeleton, curls: dict[int, float], spread: float = 0.0, base=None) -> np.ndarray:
    """Joint angles (D,) for curl values per digit (0 = straight, 1 = full curl; a finger's up to
    :data:`CURL_MAX`) and a spread in [-1, 1] (1 = fingers apart, -1 = side by side), on ``base`` angles (D,)
    (default the rest pose). Curl and spread are anatomical: on a rig fitted to a bent artist's mesh curl 0
    straightens the digit (:func:`fitted_angles`)."""
    anat, angles, fitted = _anatomical(skel, base)
    _curled(anat, angles, curls, spread)
    return _finish(anat, angles, fitted)


def _pose_pinch(skel: Skeleton, angles):
    _bend_finger(skel, angles, 2, PINCH_INDEX_DEG["mcp"], PINCH_INDEX_DEG["pip"])
    for d, (mcp, pip) in PINCH_REST_DEG.items():
        _bend_finger(skel, angles, d, mcp, pip)
        angles[skel.dof(naming.proximal(d), "ulnar_deviation")] = 0.0
    angles[skel.dof(naming.proximal(2), "ulnar_deviation")] = 0.0
    _set_thumb(skel, angles, PINCH_THUMB_DEG)        # the opposition roll follows the palmar abduction


POSES = ("rest", "fist", "point", "pinch", "spread")


def pose_angles(skel: Skeleton, name: str) -> np.ndarray:
    """Joint angles (D,) of a named pose: rest, fist, point, pinch or spread (anatomical, as
    :func:`finger_angles`; the wrist, forearm and elbow stay at rest)."""
    if name == "rest":
        return np.zeros(skel.n_dofs)
    if name not in POSES:
        raise ValueError(f"unknown pose {name!r}; choose one of {', '.join(POSES)}")
    anat, angles, fitted = _anatomical(skel)
    everything = {d: 0.0 for d in naming.DIGITS}
    if name == "fist":
        _curled(anat, angles, {d: 1.0 for d in naming.DIGITS}, 0.0)
    elif name == "point":
        _curled(anat, angles, {**everything, 1: 1.0, 3: 1.0, 4: 1.0, 5: 1.0}, 0.0)
    elif name == "pinch":
        _curled(anat, angles, everything, 0.0)
        _pose_pinch(anat, angles)
    else:
        _curled(anat, angles, everything, 1.0)
    return _finish(anat, angles, fitted)
