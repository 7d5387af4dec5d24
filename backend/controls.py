"""Finger controls artists expect: one curl value per digit spread over its joints with anatomical coupling,
a spread value, and named poses. All results stay inside the joint ranges.

Coupling (not an equal split): the distal joint follows the proximal interphalangeal joint at about two
thirds of its angle (Rijpkema and Girard 1991, "Computer animation of knowledge-based human grasping";
confirmed in vivo by Hahn et al. 1995), and the MCP leads slightly less than the PIP in a closing fist
(Hume et al. 1990, functional range of motion: fist MCP ~85, PIP ~100-105, DIP ~65-80 degrees).
"""
from __future__ import annotations

import numpy as np

from . import naming
from .skeleton import Skeleton

DIP_PIP_RATIO = 2.0 / 3.0         # Rijpkema & Girard 1991
# full-curl joint angles, degrees: finger MCP and PIP (Hume et al. 1990), thumb CMC / MCP / IP (design,
# inside the Eaton ranges)
FIST_DEG = {"mcp": 85.0, "pip": 100.0}
THUMB_CURL_DEG = {"cmc": 12.0, "mcp": 50.0, "ip": 65.0}
# MCP ulnar deviation at spread = 1 (negative = radial), degrees; design, inside the +/-20 range
SPREAD_DEG = {1: -35.0, 2: -15.0, 3: -3.0, 4: 10.0, 5: 18.0}


def finger_angles(skel: Skeleton, curls: dict[int, float], spread: float = 0.0, base=None) -> np.ndarray:
    """Joint angles (D,) for curl values per digit (0 = straight, 1 = full curl) and a spread in [-1, 1]."""
    angles = np.zeros(skel.n_dofs) if base is None else np.array(base, float)
    dof = skel.dof
    for d, c in curls.items():
        c = float(np.clip(c, 0.0, 1.0))
        if d == 1:
            angles[dof(naming.metacarpal(1), "flexion")] = np.radians(THUMB_CURL_DEG["cmc"] * c)
            angles[dof(naming.proximal(1), "flexion")] = np.radians(THUMB_CURL_DEG["mcp"] * c)
            angles[dof(naming.distal(1), "flexion")] = np.radians(THUMB_CURL_DEG["ip"] * c)
        else:
            pip = FIST_DEG["pip"] * c
            angles[dof(naming.proximal(d), "flexion")] = np.radians(FIST_DEG["mcp"] * c)
            angles[dof(naming.middle(d), "flexion")] = np.radians(pip)
            angles[dof(naming.distal(d), "flexion")] = np.radians(DIP_PIP_RATIO * pip)
    s = float(np.clip(spread, -1.0, 1.0))
    if s:
        for d in (2, 3, 4, 5):
            angles[dof(naming.proximal(d), "ulnar_deviation")] += np.radians(SPREAD_DEG[d] * s)
        angles[dof(naming.metacarpal(1), "flexion")] += np.radians(SPREAD_DEG[1] * s)
    return np.clip(angles, skel.dof_min, skel.dof_max)


def _pose_pinch(skel):
    a = finger_angles(skel, {2: 0.42, 3: 0.15, 4: 0.1, 5: 0.1})
    a[skel.dof(naming.metacarpal(1), "ulnar_deviation")] = np.radians(-35)   # palmar abduction toward the index
    a[skel.dof(naming.metacarpal(1), "axial_rotation")] = np.radians(12)    # opposition roll
    a[skel.dof(naming.metacarpal(1), "flexion")] = np.radians(10)
    a[skel.dof(naming.proximal(1), "flexion")] = np.radians(25)
    a[skel.dof(naming.distal(1), "flexion")] = np.radians(20)
    return np.clip(a, skel.dof_min, skel.dof_max)


POSES = ("rest", "fist", "point", "pinch", "spread")


def pose_angles(skel: Skeleton, name: str) -> np.ndarray:
    """Joint angles (D,) of a named pose: rest, fist, point, pinch or spread."""
    if name == "rest":
        return np.zeros(skel.n_dofs)
    if name == "fist":
        return finger_angles(skel, {1: 0.8, 2: 1, 3: 1, 4: 1, 5: 1})
    if name == "point":
        return finger_angles(skel, {1: 0.7, 2: 0.0, 3: 1, 4: 1, 5: 1})
    if name == "pinch":
        return _pose_pinch(skel)
    if name == "spread":
        return finger_angles(skel, {}, spread=1.0)
    raise ValueError(f"unknown pose {name!r}; choose one of {', '.join(POSES)}")
