"""Landmark-based initialisation (paper 1 sec. 2.2): global scale and alignment from the two wrist
landmarks and the middle fingertip, the arm length from the elbow pit when it is there."""
from __future__ import annotations

import numpy as np

from .. import geometry, naming
from ..anatomy.reference import Reference
from ..errors import AnatomicHandError
from ..kinematics import Pose, bone_scales
from ..rotations import matrix_to_rotvec

REQUIRED = ("wrist_radial", "wrist_ulnar", "tip3")


def forearm_axis(points, normals, wrist_mid, distal_hint, reach=(25.0, 110.0)):
    """Unit direction from the wrist toward the elbow, from the scan on the proximal side of the wrist:
    a tube's normals are perpendicular to its axis, so the axis is the normals' direction of least variance.
    ``None`` when too little of the forearm is there."""
    p = np.asarray(points, float) - wrist_mid
    d = np.linalg.norm(p, axis=1)
    hint = distal_hint / np.linalg.norm(distal_hint)
    sel = (d > reach[0]) & (d < reach[1]) & (p @ hint < -0.3 * d)
    if sel.sum() < 50:
        return None
    n = np.asarray(normals, float)[sel]
    axis = np.linalg.eigh(n.T @ n)[1][:, 0]
    return axis if axis @ p[sel].mean(0) > 0 else -axis


def _frame(first, second):
    """Rotation whose columns are ``first`` (normalised), the part of ``second`` orthogonal to it, and their
    cross product."""
    a = first / np.linalg.norm(first)
    b = second - (second @ a) * a
    b /= np.linalg.norm(b)
    return np.column_stack([a, b, np.cross(a, b)])


ARM_LENGTH_RANGE = (0.7, 1.4)      # forearm length factors the elbow pit may set


def _scale_cues(ref: Reference, landmarks: dict, src, dst) -> dict:
    """Estimates of the global scale, each the scan's distance over the reference's: ``width`` (the wrist
    width), ``length`` (the wrist to the middle fingertip) and ``pit`` (to the elbow pit, when there). Posed,
    each comes out short more than long: a flexed middle finger brings its tip nearer; the radial wrist
    landmark moves with the thumb (its skin is half the first metacarpal's), narrowing the wrist; a flexed
    elbow's pit sinks toward the wrist. Measured on 52 synthetic scans in random poses, the ratio to the true
    scale averaged 0.90 (sd 0.07) for the width, 0.78 for the length, 0.95 (sd 0.04) for the pit; the
    largest of them 0.94 (sd 0.05)."""
    mid_ref, mid_scan = 0.5 * (src[0] + src[1]), 0.5 * (dst[0] + dst[1])
    cues = {"width": np.linalg.norm(dst[0] - dst[1]) / np.linalg.norm(src[0] - src[1]),
            "length": np.linalg.norm(dst[2] - mid_scan) / np.linalg.norm(src[2] - mid_ref)}
    if "elbow_pit" in landmarks:
        cues["pit"] = (np.linalg.norm(np.asarray(landmarks["elbow_pit"], float) - mid_scan)
                       / np.linalg.norm(ref.landmarks["elbow_pit"] - mid_ref))
    return cues


def check_required(landmarks: dict, file="the landmark file"):
    missing = [n for n in REQUIRED if n not in landmarks]
    if missing:
        raise AnatomicHandError(f"{file} lacks {', '.join(missing)}; the fit needs "
                                f"{', '.join(REQUIRED)} (and elbow_pit when the elbow was scanned)")


def hand_area(vertices, faces, wrist_mid, to_elbow) -> float:
    """Surface area (mm^2) of the triangles whose centroids lie on the hand's side of the plane through the
    wrist's midpoint across the forearm's axis (``to_elbow``, a unit vector).

    Its square root over the reference's is a scale estimate that no pose shortens (skin area barely changes
    with the pose; holes make it a little small). Against the true scale on synthetic scans with holes:
    0.994 (sd 0.030, lowest 0.949) over the 20 of `make eval`, 0.964 (sd 0.059, lowest 0.841) over 12 poses
    drawn over the full ranges, where the largest landmark estimate came to 0.914 (sd 0.086, lowest 0.768).
    With it among the estimates those 12 poses fit to 1.63 mm landmark error instead of 3.15, none over
    3 mm (was 2: fits from starts 19% and 23% too small, now 0.88 and 1.98 mm)."""
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)
    distal = (v[f].mean(axis=1) - wrist_mid) @ to_elbow < 0.0
    return float(geometry.face_areas(v, f[distal]).sum())


def initial_pose(ref: Reference, landmarks: dict, scan_points=None, scan_normals=None,
                 scan_faces=None) -> tuple[Pose, dict]:
    """Pose (rigid + global scale) and scaling-group values from the scan's landmarks.

    With the scan's points, the orientation comes from the forearm (its axis from the points proximal to
    the wrist, the radial-ulnar axis from the wrist landmarks), which a flexed middle finger cannot tilt,
    and the scale is the largest of the landmarks' estimates (:func:`_scale_cues`); with its triangles too,
    of those and the hand's surface area (:func:`hand_area`).
    """
    check_required(landmarks)
    skel = ref.skeleton
    src = np.array([ref.landmarks[n] for n in REQUIRED])
    dst = np.array([landmarks[n] for n in REQUIRED], float)
    wrist_ref = np.linalg.norm(src[0] - src[1])
    wrist_scan = np.linalg.norm(dst[0] - dst[1])
    if not 0.4 < wrist_scan / wrist_ref < 2.5:
        raise AnatomicHandError(f"the wrist landmarks are {wrist_scan:.1f} mm apart, implausible for a hand "
                                f"(the reference's are {wrist_ref:.1f} mm): check the landmark units")
    s, R, t = geometry.similarity(src, dst)
    cues = _scale_cues(ref, landmarks, src, dst)
    if scan_points is not None and scan_normals is not None:
        mid_ref, mid_scan = 0.5 * (src[0] + src[1]), 0.5 * (dst[0] + dst[1])
        axis_scan = forearm_axis(scan_points, scan_normals, mid_scan, dst[2] - mid_scan)
        if axis_scan is not None:
            r = skel.bone(naming.RADIUS)
            axis_ref = ref.skeleton.frames[r][1]                     # toward the elbow
            ru_ref, ru_scan = src[0] - src[1], dst[0] - dst[1]       # ulnar -> radial
            R = _frame(axis_scan, ru_scan) @ _frame(axis_ref, ru_ref).T
            if scan_faces is not None:
                cues["area"] = np.sqrt(hand_area(scan_points, scan_faces, mid_scan, axis_scan)
                                       / hand_area(ref.skin_vertices, ref.skin_faces, mid_ref, axis_ref))
            # (raising it for a posed hand, by 0.4 of the length cue's shortfall against the largest, made it
            # unbiased, 0.96-1.00 of the truth on 72 posed scans, and the fits of hard scans better, 1.23 mm
            # against 1.46; but the five poses of one person then ended 2-4% apart in global scale, whose
            # valley against the scale factors is flat: pose leakage 1.12% against 0.49%)
            s = min(max(cues.values()), 1.3 * cues["width"])     # a misplaced landmark cannot blow the hand up
            t = mid_scan - s * R @ mid_ref
    h = skel.heads[skel.bone(naming.WRIST)]
    groups = {}
    if "pit" in cues:
        groups[naming.along(naming.FOREARM)] = float(np.clip(cues["pit"] / s, *ARM_LENGTH_RANGE))
    pose = Pose(angles=np.zeros(skel.n_dofs), root_rotation=matrix_to_rotvec(R),
                root_translation=t + s * R @ h - h, scales=bone_scales(skel, groups), global_scale=float(s))
    return pose, groups
