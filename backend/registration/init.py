"""Landmark-based initialisation (paper 1 sec. 2.2): global scale and alignment from the two wrist
landmarks and the middle fingertip, the arm length from the elbow pit when it is there."""
from __future__ import annotations

import numpy as np

from ..anatomy.reference import Reference
from ..errors import AnatomicHandError
from ..kinematics import Pose, bone_scales
from ..rotations import matrix_to_rotvec

REQUIRED = ("wrist_radial", "wrist_ulnar", "tip3")


def similarity(src, dst):
    """Least-squares similarity (s, R, t) with dst ~ s R src + t (Umeyama 1991)."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (a ** 2).sum()
    return s, R, md - s * R @ ms


def initial_pose(ref: Reference, landmarks: dict) -> tuple[Pose, dict]:
    """Pose (rigid + global scale) and scaling-group values from the scan's landmarks."""
    missing = [n for n in REQUIRED if n not in landmarks]
    if missing:
        raise AnatomicHandError(f"the landmark file lacks {', '.join(missing)}; the fit needs "
                                f"{', '.join(REQUIRED)} (and elbow_pit when the elbow was scanned)")
    skel = ref.skeleton
    src = np.array([ref.landmarks[n] for n in REQUIRED])
    dst = np.array([landmarks[n] for n in REQUIRED], float)
    wrist_ref = np.linalg.norm(src[0] - src[1])
    wrist_scan = np.linalg.norm(dst[0] - dst[1])
    if not 0.4 < wrist_scan / wrist_ref < 2.5:
        raise AnatomicHandError(f"the wrist landmarks are {wrist_scan:.1f} mm apart, implausible for a hand "
                                f"(the reference's are {wrist_ref:.1f} mm): check the landmark units")
    s, R, t = similarity(src, dst)
    h = skel.heads[skel.bone("wrist")]
    groups = {}
    if "elbow_pit" in landmarks:
        mid_ref = 0.5 * (src[0] + src[1])
        mid_scan = 0.5 * (dst[0] + dst[1])
        arm_ref = np.linalg.norm(ref.landmarks["elbow_pit"] - mid_ref)
        arm_scan = np.linalg.norm(np.asarray(landmarks["elbow_pit"], float) - mid_scan)
        groups["forearm:par"] = float(np.clip(arm_scan / (s * arm_ref), 0.7, 1.4))
    pose = Pose(angles=np.zeros(skel.n_dofs), root_rotation=matrix_to_rotvec(R),
                root_translation=t + s * R @ h - h, scales=bone_scales(skel, groups), global_scale=float(s))
    return pose, groups
