"""Synthetic population and scanner simulation: the ground truth for registration tests and the demo.

A subject is the reference hand with anthropometric scaling (men and women, ANATOMY.md sizes, per-digit
and per-phalanx variation, thickness), a smooth individual surface variation that bone scaling cannot
express, a pose (uniform over the central part of every joint range, the wrist's as one anatomical angle,
drawn again while two fingers would pass into each other) and a rigid placement. A scan of it is
re-triangulated (different vertex count, order and density), noisy along the normals, has holes (between
the fingers, random patches), a forearm cut at a random length (often above the elbow is missing), and a
few outliers.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import geometry, kinematics, naming, skinning
from .anatomy.reference import Reference
from .anatomy.tables import INIT_LANDMARKS
from .naming import across, along

# Population figures (ANATOMY.md): hand length men 190.2 / women 176.2 mm (Ibeachu 2011); breadth P50
# men 85 (SD 5) / women 75 (SD 4) mm (Pheasant). The hand-length SD is an estimate (about 5% of the mean,
# the usual coefficient of variation of hand length).
HAND_LENGTH = {"male": (190.2, 9.5), "female": (176.2, 8.8)}
HAND_BREADTH = {"male": (85.0, 5.0), "female": (75.0, 4.0)}
# relative variation of the remaining factors (modelling estimates, standard deviations)
VARIATION = {"digit:par": 0.03, "phalanx:par": 0.025, "metacarpal:par": 0.03, "digit:perp": 0.04,
             "forearm:par": 0.04, "forearm:perp": 0.06, "upper_arm:perp": 0.06}
SURFACE_BUMPS = 14            # smooth individual surface variation: Gaussian bumps along the normal ...
SURFACE_AMPLITUDE_MM = 1.2    # ... with this standard deviation of height


@dataclass(frozen=True, eq=False)
class Subject:
    """A synthetic person: the posed skin in reference topology (the noise-free truth) and its parameters."""

    sex: str
    pose: kinematics.Pose
    group_scales: dict
    rest_vertices: np.ndarray        # reference topology, rest pose, with scaling and surface variation
    posed_vertices: np.ndarray       # the true surface
    faces: np.ndarray
    landmarks: dict                  # all 22 on the true surface
    joints: dict                     # joint centres


def sample_scales(ref: Reference, sex: str, rng) -> tuple[dict, float]:
    """Scaling-group values and global scale of one subject."""
    skel = ref.skeleton
    length_ref = np.linalg.norm(ref.landmarks["tip3"] - skel.heads[skel.bone(naming.WRIST)])
    breadth_ref = 83.0   # the reference's breadth at the metacarpal heads (tests check 80-90 mm)
    g = rng.normal(*HAND_LENGTH[sex]) / length_ref
    perp = (rng.normal(*HAND_BREADTH[sex]) / breadth_ref) / g
    v = {}
    v[across(naming.PALM)] = perp
    for d in naming.DIGITS:
        v[along(naming.digit(d))] = rng.normal(1, VARIATION["digit:par"])
        v[across(naming.digit(d))] = perp * rng.normal(1, VARIATION["digit:perp"])
        v[along(naming.metacarpal(d))] = rng.normal(1, VARIATION["metacarpal:par"])
        for p in naming.phalanges(d):
            v[along(p)] = rng.normal(1, VARIATION["phalanx:par"])
    v[along(naming.FOREARM)] = rng.normal(1, VARIATION["forearm:par"])
    v[across(naming.FOREARM)] = rng.normal(1, VARIATION["forearm:perp"])
    v[across(naming.UPPER_ARM)] = rng.normal(1, VARIATION["upper_arm:perp"])
    return {k: float(np.clip(x, 0.75, 1.3)) for k, x in v.items()}, float(g)


# The wrist-rooted tree carries the anatomical wrist angle twice: the hand's (third metacarpal's) angle and
# the forearm's (radius's), seen from the root, add up to it (``anatomy.tables.RADIUS``). Each has the whole
# wrist range, so drawn independently their sum would reach twice the range.
WRIST_SPLIT = ((naming.HAND_ROOT, "flexion", naming.RADIUS, "flexion"),
               (naming.HAND_ROOT, "ulnar_deviation", naming.RADIUS, "ulnar_deviation"))


def sample_pose(skel, rng, kind="random", spread=0.6) -> np.ndarray:
    """Joint angles: zeros for ``rest``; for ``random``, uniform over the central ``spread`` of each range
    (a scanned hand is held, not forced to its limits). The wrist's angles are drawn as one anatomical angle
    in its range, split at random between the hand and the forearm (:data:`WRIST_SPLIT`)."""
    if kind == "rest":
        return np.zeros(skel.n_dofs)
    mid = 0.5 * (skel.dof_min + skel.dof_max)
    half = 0.5 * spread * (skel.dof_max - skel.dof_min)
    angles = rng.uniform(mid - half, mid + half)
    for hand_bone, hand_dof, arm_bone, arm_dof in WRIST_SPLIT:
        i, j = skel.dof(hand_bone, hand_dof), skel.dof(arm_bone, arm_dof)
        share = rng.uniform()
        angles[i], angles[j] = share * angles[i], (1.0 - share) * angles[i]
    return angles


# Two fingers interpenetrate when the axes of two of their phalanges come closer than this share of the
# sum of the phalanges' radii (neighbouring fingers at rest touch at about 1.0): independent random joint
# angles can push one finger through another, which no real hand (and no scan of one) does.
INTERPENETRATION_RATIO = 0.75
MAX_POSE_TRIES = 200


def _segment_distance(p0, p1, q0, q1, samples=12) -> float:
    t = np.linspace(0.0, 1.0, samples)[:, None]
    a, b = p0 + t * (p1 - p0), q0 + t * (q1 - q0)
    return float(np.sqrt(((a[:, None] - b[None]) ** 2).sum(axis=2).min()))


def skin_radii(ref: Reference, bones, percentile: float = 50.0) -> dict[int, float]:
    """Bone index -> a percentile (default the median) of the distances of the skin vertices each of ``bones``
    (base names) dominates from its axis, at rest (mm)."""
    skel = ref.skeleton
    dom = ref.dominant_bones()
    rest = kinematics.forward(skel, kinematics.Pose.rest(skel))
    tails = kinematics.tails(skel, rest)
    out = {}
    for name in bones:
        b = skel.bone(name)
        axis = (tails[b] - rest.heads[b]) / np.linalg.norm(tails[b] - rest.heads[b])
        w = ref.skin_vertices[dom == b] - rest.heads[b]
        out[b] = float(np.percentile(np.linalg.norm(w - np.outer(w @ axis, axis), axis=1), percentile))
    return out


def phalanx_radii(ref: Reference) -> dict[int, float]:
    """Bone index -> median distance of the skin vertices it dominates from its axis, at rest (mm)."""
    return skin_radii(ref, [name for d in naming.DIGITS for name in naming.phalanges(d)])


def fingers_interpenetrate(ref: Reference, pose: kinematics.Pose, radii=None) -> bool:
    """Whether two digits of the posed skeleton pass into each other (:data:`INTERPENETRATION_RATIO`)."""
    skel = ref.skeleton
    radii = radii or phalanx_radii(ref)
    st = kinematics.forward(skel, pose)
    tails = kinematics.tails(skel, st)
    # a phalanx's radius grows with its scaling across (z, the direction in which neighbouring digits meet)
    across = kinematics.axis_scales(skel, pose.scales)[:, 2]
    scale = pose.global_scale * across
    bones = {d: [skel.bone(n) for n in naming.phalanges(d)] for d in naming.DIGITS}
    for a in naming.DIGITS:
        for c in naming.DIGITS:
            if c <= a:
                continue
            for i in bones[a]:
                for j in bones[c]:
                    gap = _segment_distance(st.heads[i], tails[i], st.heads[j], tails[j])
                    if gap < INTERPENETRATION_RATIO * (radii[i] * scale[i] + radii[j] * scale[j]):
                        return True
    return False


def sample_hand_pose(ref: Reference, rng, kind="random", scales=None, global_scale=1.0) -> np.ndarray:
    """Joint angles as :func:`sample_pose`, drawn again while fingers interpenetrate."""
    skel = ref.skeleton
    if kind == "rest":
        return sample_pose(skel, rng, kind)
    radii = phalanx_radii(ref)
    scales = kinematics.bone_scales(skel, {}) if scales is None else scales
    for _ in range(MAX_POSE_TRIES):
        angles = sample_pose(skel, rng, kind)
        pose = kinematics.Pose(angles=angles, root_rotation=np.zeros(3), root_translation=np.zeros(3),
                               scales=scales, global_scale=global_scale)
        if not fingers_interpenetrate(ref, pose, radii):
            return angles
    raise RuntimeError(f"no pose without interpenetrating fingers in {MAX_POSE_TRIES} draws")


def surface_variation(ref: Reference, rng) -> np.ndarray:
    """Smooth displacement ``(n, 3)`` along the rest normals: a sum of Gaussian bumps."""
    v = ref.skin_vertices
    normals = geometry.vertex_normals(v, ref.skin_faces)
    centres = v[rng.choice(len(v), SURFACE_BUMPS, replace=False)]
    radii = rng.uniform(15.0, 40.0, SURFACE_BUMPS)
    heights = rng.normal(0.0, SURFACE_AMPLITUDE_MM, SURFACE_BUMPS)
    d2 = ((v[:, None, :] - centres[None]) ** 2).sum(axis=2)
    h = (heights * np.exp(-d2 / (2 * radii ** 2))).sum(axis=1)
    return h[:, None] * normals


def random_rotation(rng, max_angle=np.pi):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return axis * rng.uniform(0, max_angle)


def make_subject(ref: Reference, rng, pose="random", sex=None) -> Subject:
    skel = ref.skeleton
    sex = sex or ("male" if rng.random() < 0.5 else "female")
    groups, g = sample_scales(ref, sex, rng)
    scales = kinematics.bone_scales(skel, groups)
    angles = sample_hand_pose(ref, rng, pose, scales, g)
    p = kinematics.Pose(angles=angles, root_rotation=random_rotation(rng, 0.6),
                        root_translation=rng.normal(0, 30, 3), scales=scales, global_scale=g)
    rest = ref.skin_vertices + surface_variation(ref, rng)
    state = kinematics.forward(skel, p)
    binding = ref.binding
    posed = skinning.pose_vertices(state, binding, rest)
    lms = ref.landmarks_on(posed)
    joints = ref.joints_at(state.heads)
    return Subject(sex=sex, pose=p, group_scales=groups, rest_vertices=rest, posed_vertices=posed,
                   faces=ref.skin_faces, landmarks=lms, joints=joints)


def repose(ref: Reference, subject: Subject, angles, root_rotation=None) -> Subject:
    """The same person in another pose (joint angles ``(D,)``; the placement is kept unless given)."""
    p = subject.pose.with_(angles=np.asarray(angles, float),
                           **({} if root_rotation is None else {"root_rotation": np.asarray(root_rotation, float)}))
    state = kinematics.forward(ref.skeleton, p)
    posed = skinning.pose_vertices(state, ref.binding, subject.rest_vertices)
    return Subject(sex=subject.sex, pose=p, group_scales=subject.group_scales, rest_vertices=subject.rest_vertices,
                   posed_vertices=posed, faces=subject.faces,
                   landmarks=ref.landmarks_on(posed), joints=ref.joints_at(state.heads))


# Generating factors of a controlled population (:func:`population` with ``factors``): each moves a set of
# scaling groups together by a relative standard deviation (modelling choices, of the size of VARIATION).
GENERATING_FACTORS = {
    "size": ("global", 0.05),
    "breadth": ("perp", 0.05),
    "finger_length": ("digit_par", 0.04),
    "forearm_length": (along(naming.FOREARM), 0.05),
}


def _factor_scales(ref: Reference, factors, rng) -> tuple[dict, float]:
    g = 1.0
    v: dict[str, float] = {}
    for name in factors:
        try:
            what, sd = GENERATING_FACTORS[name]
        except KeyError:
            raise ValueError(f"unknown generating factor {name!r}; known: {', '.join(GENERATING_FACTORS)}") from None
        x = float(np.clip(rng.normal(1.0, sd), 0.8, 1.2))
        if what == "global":
            g = x
        elif what == "perp":
            v[across(naming.PALM)] = x
            v.update({across(naming.digit(d)): x for d in naming.DIGITS})
        elif what == "digit_par":
            v.update({along(naming.digit(d)): x for d in naming.DIGITS})
        else:
            v[what] = x
    return v, g


def population(ref: Reference, count: int, rng, factors=None) -> list:
    """Pose-normalised shapes (:class:`~.skinning.RestShape`) of ``count`` synthetic people: what a perfect
    fit of their scans gives, so the built-in shape model needs no fitting. With ``factors`` (names of
    :data:`GENERATING_FACTORS`) only those vary and there is no individual surface variation: a population
    with a known number of generating factors."""
    rng = np.random.default_rng(rng)
    skel = ref.skeleton
    binding = ref.binding
    out = []
    for _ in range(int(count)):
        if factors is None:
            groups, g = sample_scales(ref, "male" if rng.random() < 0.5 else "female", rng)
            rest = ref.skin_vertices + surface_variation(ref, rng)
        else:
            groups, g = _factor_scales(ref, factors, rng)
            rest = ref.skin_vertices
        out.append(skinning.rest_shape(skel, binding, rest, kinematics.bone_scales(skel, groups), g))
    return out


@dataclass(frozen=True, eq=False)
class Scan:
    vertices: np.ndarray
    faces: np.ndarray
    landmarks: dict          # the initialisation landmarks, with annotation noise
    has_elbow: bool


def simulate_scan(ref: Reference, subject: Subject, rng, noise_mm=0.2, holes=True,
                  target_vertices=None, outliers=20, landmark_noise_mm=2.0, cut_mm=None) -> Scan:
    """Scanner simulation of a subject (see module docstring). ``cut_mm``: where the arm is cut (rest-frame
    height; the elbow is at about 255 mm, a cut above 275 mm keeps it), random when ``None``."""

    import fast_simplification

    sv, sf = geometry.subdivide_to_quads(subject.posed_vertices, subject.faces)
    rv, _ = geometry.subdivide_to_quads(ref.skin_vertices, ref.skin_faces)          # rest positions, same topology
    target = int(target_vertices or rng.integers(30000, 50000))
    dv, df = fast_simplification.simplify(sv.astype(np.float64), sf.astype(np.int32),
                                          target_count=2 * target)
    dv = dv.astype(float)
    df = df.astype(np.int64)
    # where each scan vertex sits on the subject, in reference (rest) coordinates
    _, _, fid, bary = geometry.MeshQuery(sv, sf).closest(dv)
    rest_pos = geometry.points_on(rv, sf, fid, bary)
    keep_face = np.ones(len(df), bool)
    # forearm cut: keep the arm up to a random level (the elbow is at y ~ 255 mm in the rest frame)
    cut = rng.uniform(150.0, 340.0) if cut_mm is None else float(cut_mm)
    face_y = rest_pos[df].mean(axis=1)[:, 1]
    keep_face &= face_y < cut
    has_elbow = cut > 275.0
    if holes:
        rest_face = rest_pos[df].mean(axis=1)
        # between the fingers: the webs, where two digits share the skin (scanners do not see in there)
        web = _web_vertices(ref)
        web_pts = ref.skin_vertices[web]
        from scipy.spatial import cKDTree

        d_web, _ = cKDTree(web_pts).query(rest_face)
        keep_face &= ~((d_web < 2.5) & (rng.random(len(df)) < 0.9))
        # random patches
        for _ in range(int(rng.integers(2, 6))):
            c = rest_face[rng.integers(len(df))]
            keep_face &= np.linalg.norm(rest_face - c, axis=1) > rng.uniform(4.0, 9.0)
    dv, df = finish_scan(dv, df[keep_face], rng, noise_mm, outliers)
    names = list(INIT_LANDMARKS) + (["elbow_pit"] if has_elbow else [])
    lms = {n: subject.landmarks[n] + rng.normal(0, landmark_noise_mm / np.sqrt(3), 3) for n in names}
    return Scan(vertices=dv, faces=df, landmarks=lms, has_elbow=has_elbow)


def finish_scan(vertices, faces, rng, noise_mm, outliers):
    """A scanner's last steps on a kept surface: unused vertices dropped, noise along the normals, ``outliers``
    small stray triangles a few millimetres off the surface, a new vertex order. ``(vertices, faces)``."""
    used = np.unique(faces)
    remap = -np.ones(len(vertices), np.int64)
    remap[used] = np.arange(len(used))
    dv, df = np.asarray(vertices, float)[used], remap[faces]
    dv = dv + rng.normal(0.0, noise_mm, len(dv))[:, None] * geometry.vertex_normals(dv, df)
    if outliers:
        at = dv[rng.choice(len(dv), outliers)]
        off = at + rng.normal(0, 1, (outliers, 3)) * rng.uniform(4.0, 15.0, (outliers, 1))
        tri = off[:, None, :] + rng.normal(0, 0.7, (outliers, 3, 3))
        df = np.concatenate([df, len(dv) + np.arange(3 * outliers).reshape(-1, 3)])
        dv = np.concatenate([dv, tri.reshape(-1, 3)])
    order = rng.permutation(len(dv))           # scanners know nothing of our vertex order
    inv = np.empty_like(order)
    inv[order] = np.arange(len(order))
    return dv[order], inv[df]


def _web_vertices(ref: Reference) -> np.ndarray:
    """Skin vertices shared by the proximal phalanges of two neighbouring digits (the finger webs)."""
    skel = ref.skeleton
    W = sp.csc_matrix(ref.weights)
    out = []
    for a, b in ((1, 2), (2, 3), (3, 4), (4, 5)):
        wa = W[:, skel.bone(naming.proximal(a))].toarray().ravel()
        wb = W[:, skel.bone(naming.proximal(b))].toarray().ravel()
        out.append(np.flatnonzero((wa > 0.2) & (wb > 0.2)))
    return np.unique(np.concatenate(out))


def truth_dict(ref: Reference, subject: Subject, scan: Scan | None = None) -> dict:
    skel = ref.skeleton
    return {
        "units": "mm",
        "scan": {"has_elbow": bool(scan.has_elbow) if scan is not None else True},
        "landmarks": {k: np.round(v, 6).tolist() for k, v in subject.landmarks.items()},
        "joints": {k: np.round(v, 6).tolist() for k, v in subject.joints.items()},
        "params": {
            "sex": subject.sex,
            "angles_deg": {n: round(float(np.degrees(a)), 6) for n, a in zip(skel.dof_names, subject.pose.angles)},
            "scales": {k: round(v, 6) for k, v in subject.group_scales.items()},
            "global_scale": subject.pose.global_scale,
            "root_rotation": subject.pose.root_rotation.tolist(),
            "root_translation": subject.pose.root_translation.tolist(),
        },
    }
