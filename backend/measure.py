"""The hand measurements of the ANSUR II survey taken on a hand mesh (``anatomic-hand measure``).

The survey (Gordon et al. 2014, NATICK/TR-15/007; its columns in ``shared/data/ansur2_hand``) measures a
living hand with calipers and a tape. Here the same quantities are taken on a mesh, in millimetres:

- lengths are distances between two levels along the hand's long axis (the survey's calipers lie along
  it with the hand flat), so they match the survey only for a flat hand with straight fingers;
- the breadth is the skin's extent across the palm, in the plane of the metacarpal heads II-V;
- a circumference is the perimeter of the convex hull of the skin's cross-section by a plane (a tape spans
  the hollows of the skin, which is what the hull does), the loop around the level's axis point only.

Where the levels lie comes from the reference's skeleton and landmarks. A mesh in the reference's topology
(``model-sample``, ``synth``, a fit's ``registered.ply``) carries them directly: the landmarks by their
barycentric coordinates, the joint centres by a regressor of nearby skin vertices (:func:`point_regressor`).
Any other mesh gets them from the reference fitted onto it (:func:`.rigging.fit_skeleton`), and is then measured
on its own surface. ``docs/measure.md`` says what each number means and how far to trust it.
"""
from __future__ import annotations

import functools

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull
from scipy.spatial import QhullError

from . import geometry, naming
from .errors import AnatomicHandError, MeshError


class MeasureError(AnatomicHandError):
    """A mesh on which the survey's measurements cannot be taken."""


# --------------------------------------------------------------------------------------------- the survey
# The ANSUR II columns taken here: what the survey measured (its README in shared/data/ansur2_hand, after
# Gordon et al. 2014) and where this module takes it.
MEASURES = {
    "handlength": "wrist crease at the stylion level to the tip of the middle finger, along the hand's axis",
    "handbreadth": "across the palm at the metacarpal heads II-V: the skin's extent across the hand's axis",
    "handcircumference": "around the palm at the metacarpal heads II-V (tape: convex hull of the palm's loop, "
                         "the thumb's left out)",
    "palmlength": "wrist crease to the proximal crease of the middle finger, along the hand's axis",
    "wristcircumference": "around the wrist at the styloid processes (tape: convex hull)",
    "radialestylionlength": "radiale (proximal radius) to stylion (styloid level), along the forearm's axis",
    "forearmcircumferenceflexed": "largest forearm circumference (tape: convex hull), relaxed mesh",
}
# The survey's columns that a hand mesh cannot give, and why.
OMITTED = {
    "forearmhandlength": "measured from the back of the flexed elbow (olecranon), which a hand mesh does not hold",
    "shoulderelbowlength": "the upper arm, from the acromion: not on a hand mesh",
    "stature": "standing height: not on a hand mesh",
}

# The proximal (palmar) digital crease lies 14-20 mm distal of the MCP joint (Bugbee & Botte 1993, Clin
# Orthop Relat Res 296:122-126, radiographs of 53 hands); its middle, 17 mm, as a share of the middle finger's
# MCP-PIP joint-centre length of the MyoHand model (44.7 mm, ANATOMY.md), so that it scales with the finger.
# The share, 0.38, agrees with "the proximal third of the proximal phalanx" of descriptive anatomy.
PROXIMAL_CREASE_MM = 17.0
MIDDLE_PROXIMAL_SEGMENT_MM = 44.7
PROXIMAL_CREASE_FRACTION = PROXIMAL_CREASE_MM / MIDDLE_PROXIMAL_SEGMENT_MM

# The largest forearm circumference is searched between these fractions of the styloid-to-elbow distance: the
# elbow's own bulk (epicondyles, and the upper arm of a straight arm) is left out (a modelling choice).
FOREARM_SEARCH = (0.10, 0.85)
FOREARM_LEVELS = 16
# A forearm measure needs the mesh to reach this share of the styloid-to-elbow distance above the wrist (the
# circumference), or the elbow itself less this margin (the radiale-stylion length).
FOREARM_MIN_REACH = 0.5
ELBOW_REACH_MARGIN_MM = 10.0
# A middle finger more than this far from the hand's axis is not straight: its lengths read short of the survey's.
STRAIGHT_FINGER_DEG = 15.0

# The skin vertices that carry each joint centre in the reference topology: (head or tail, of which bone, the
# bones whose skin carries it). Only the skin of the joint's own bones, so a neighbouring finger's pose never
# moves it.
SKELETON_POINTS = {
    "wrist": ("head", naming.WRIST, (naming.RADIUS, naming.ULNA, *[naming.metacarpal(d) for d in naming.DIGITS])),
    **{naming.mcp(d): ("head", naming.proximal(d), (naming.metacarpal(d), naming.proximal(d)))
       for d in naming.FINGERS},
    "pip3": ("head", naming.middle(3), (naming.proximal(3), naming.middle(3))),
    "dip3": ("head", naming.distal(3), (naming.middle(3), naming.distal(3))),
    "elbow": ("head", naming.HUMERUS, (naming.RADIUS, naming.ULNA, naming.HUMERUS)),
    # the proximal radius on the pronation axis: the ulna's kinematic bone ends there (anatomy.skeleton)
    "radiale": ("tail", naming.ULNA, (naming.RADIUS, naming.ULNA, naming.HUMERUS)),
}
# A joint centre is carried by its bones' skin vertices lying within this factor of the nearest one's distance
# (a thin shell of skin around it: about two rings of a finger, the near half of the forearm at the elbow), at
# least REGRESSOR_MIN_VERTICES. On synthetic people in random poses (synth.make_subject) 1.3 carried every joint
# within 5 mm of its truth (3.7 mm at the MCPs), 1.0-2.1 mm at rest; thicker shells bend with a bent joint.
REGRESSOR_SHELL = 1.3
REGRESSOR_MIN_VERTICES = 16
SURFACE_LANDMARKS = ("wrist_radial", "wrist_ulnar", "tip3")


# ------------------------------------------------------------------------------------------ plane sections
@dataclass(frozen=True, eq=False)
class Loop:
    """One connected piece of a plane section: ``points (k, 3)`` where the mesh's edges cross the plane,
    ``perimeter`` the length of the skin's outline (mm), ``closed`` whether it closes on itself (an open
    mesh's cut gives open pieces)."""

    points: np.ndarray
    perimeter: float
    closed: bool


def plane_section(vertices, faces, origin, normal) -> list[Loop]:
    """The loops where the plane through ``origin`` with ``normal`` cuts the mesh ``(vertices (n, 3), faces
    (m, 3))``: the connected pieces of :func:`.geometry.section_graph` (a point on every crossed edge, a
    segment across every crossed triangle)."""
    graph = geometry.section_graph(vertices, faces, origin, normal)
    if graph is None:
        return []
    pts, seg = graph
    k = len(pts)
    adjacency = sp.coo_matrix((np.ones(len(seg)), (seg[:, 0], seg[:, 1])), shape=(k, k))
    count, label = connected_components(adjacency, directed=False)
    degree = np.bincount(seg.ravel(), minlength=k)
    length = np.linalg.norm(pts[seg[:, 0]] - pts[seg[:, 1]], axis=1)
    per_loop = np.bincount(label[seg[:, 0]], weights=length, minlength=count)
    return [Loop(points=pts[label == c], perimeter=float(per_loop[c]), closed=bool((degree[label == c] == 2).all()))
            for c in range(count)]


def _hull(points_2d):
    """The convex hull of in-plane points, or None when they span no area."""
    if len(points_2d) < 3:
        return None
    try:
        return ConvexHull(points_2d)
    except QhullError:
        return None


def hull_perimeter(points, normal) -> float:
    """Perimeter (mm) of the convex hull of ``points (k, 3)`` lying in a plane of ``normal``: what a tape
    laid around them measures."""
    hull = _hull(np.asarray(points, float) @ geometry.plane_basis(normal).T)
    return float(hull.area) if hull is not None else 0.0      # a 2-D hull's "area" is its perimeter


def loop_around(loops, point, normal) -> Loop | None:
    """The closed loop whose convex hull holds ``point`` (projected into the plane), the largest when several
    do (the skin around an inner part); None when no loop goes around it."""
    basis = geometry.plane_basis(normal)
    p = basis @ np.asarray(point, float)
    best, best_len = None, 0.0
    for loop in loops:
        if not loop.closed:
            continue
        hull = _hull(loop.points @ basis.T)
        if hull is None or (hull.equations[:, :2] @ p + hull.equations[:, 2] > 1e-9).any():
            continue
        if hull.area > best_len:
            best, best_len = loop, float(hull.area)
    return best


def section_around(vertices, faces, origin, normal, point) -> Loop | None:
    """The closed loop of the plane section (``origin``, ``normal``) that goes around ``point``."""
    return loop_around(plane_section(vertices, faces, origin, normal), point, normal)


# ------------------------------------------------------------------------------------ where the levels are
@dataclass(frozen=True, eq=False)
class HandPoints:
    """The points the measurements start from, mm in the mesh's frame: ``joints`` (name -> (3,) joint centre,
    the names of :data:`SKELETON_POINTS`), ``landmarks`` (``wrist_radial``, ``wrist_ulnar``, ``tip3`` on the
    skin, ANATOMY.md), the ``side`` and where they came from (``method``)."""

    joints: dict
    landmarks: dict
    side: str
    method: str


def _support(ref, bones) -> np.ndarray:
    """Skin vertex ids of the reference whose heaviest weight is on one of ``bones`` (base names)."""
    ids = [ref.skeleton.bone(b) for b in bones]
    return np.flatnonzero(np.isin(ref.dominant_bones(), ids))


def point_regressor(rest_vertices, point, support, shell=REGRESSOR_SHELL) -> tuple[np.ndarray, np.ndarray]:
    """``(vertex ids (k,), weights (k,))`` with ``sum w = 1`` and ``sum w_i v_i = point`` on ``rest_vertices
    (n, 3)``: the vertices of ``support`` within ``shell`` times the nearest one's distance of ``point``,
    weighted as evenly as those two conditions allow (the least-norm weights). Weights that sum to 1 follow
    every affine map exactly, so the point moves with its skin when the hand is scaled, sheared or moved, and
    nearly so under a smooth change of shape."""
    rest = np.asarray(rest_vertices, float)
    support = np.asarray(support)
    dist = np.linalg.norm(rest[support] - point, axis=1)
    order = np.argsort(dist)
    count = max(int((dist <= shell * dist[order[0]]).sum()), REGRESSOR_MIN_VERTICES)
    ids = support[order[:count]]
    A = np.vstack([rest[ids].T, np.ones(len(ids))])     # (4, k)
    w0 = np.full(len(ids), 1.0 / len(ids))
    w = w0 + A.T @ np.linalg.solve(A @ A.T, np.append(point, 1.0) - A @ w0)
    return ids, w


def _reference_point(skel, where, bone):
    b = skel.bone(bone)
    return skel.heads[b] if where == "head" else skel.tails[b]


@functools.lru_cache(maxsize=4)
def regressors(ref) -> dict:
    """Joint name -> ``(skin vertex ids, weights)`` carrying the joint centre of :data:`SKELETON_POINTS`
    (:func:`point_regressor`) on ``ref``'s skin; computed once per reference (0.4 s)."""
    out = {}
    for name, (where, bone, carriers) in SKELETON_POINTS.items():
        centre = _reference_point(ref.skeleton, where, bone)
        out[name] = point_regressor(ref.skin_vertices, centre, _support(ref, carriers))
    return out


def points_from_topology(vertices, ref) -> HandPoints:
    """:class:`HandPoints` of a mesh in the reference's topology (its vertices ``(n, 3)`` in the reference's
    order): landmarks carried by their barycentric coordinates, joint centres by :func:`regressors`."""
    v = np.asarray(vertices, float)
    joints = {name: w @ v[ids] for name, (ids, w) in regressors(ref).items()}
    lms = ref.landmarks_on(v)
    return HandPoints(joints=joints, landmarks={k: lms[k] for k in SURFACE_LANDMARKS}, side=ref.side,
                      method="reference topology")


def skeleton_points(skel) -> dict:
    """The joint centres of :data:`SKELETON_POINTS` of a skeleton in the reference's layout (a fitted one)."""
    return {name: _reference_point(skel, where, bone) for name, (where, bone, _) in SKELETON_POINTS.items()}


def landmarks_on_mesh(skel, vertices, faces, fallback) -> dict:
    """``wrist_radial``, ``wrist_ulnar`` and ``tip3`` on the mesh's own skin by the definitions of ANATOMY.md
    (as :func:`.anatomy.reference.place_landmarks` places them on the reference): the wrist's radial-ulnar
    line through its centre, the middle finger's distal phalanx axis. Where a ray misses the skin, the
    ``fallback`` point (a fitted landmark) moved to the nearest point of the skin."""
    ix = skel.bone
    wrist, radial = skel.heads[ix(naming.WRIST)], skel.frames[ix(naming.WRIST)][2]
    dist = ix(naming.distal(3))
    hits = {"wrist_radial": geometry.first_hit(wrist, radial, vertices, faces),
            "wrist_ulnar": geometry.first_hit(wrist, -radial, vertices, faces),
            "tip3": geometry.last_hit(skel.heads[dist], -skel.frames[dist][1], vertices, faces)}
    missed = [k for k, p in hits.items() if p is None]
    if missed:
        near, _, _, _ = geometry.MeshQuery(vertices, faces).closest(np.array([fallback[k] for k in missed]))
        hits.update(zip(missed, near))
    return hits


def points_from_fit(vertices, faces, side="auto", log=None, fitted=None) -> HandPoints:
    """:class:`HandPoints` of any hand mesh: the reference fitted onto it (:func:`.rigging.fit_skeleton`, the
    articulated fit, or ``fitted``, its result for this mesh), its joint centres, and the landmarks placed on
    the mesh's own skin."""
    from .rigging import fit_skeleton, largest_component

    rigged = fitted if fitted is not None else fit_skeleton(vertices, faces, side=side, log=log)
    keep, fk = largest_component(vertices, faces)
    lms = landmarks_on_mesh(rigged.skeleton, np.asarray(vertices, float)[keep], fk, rigged.landmarks)
    return HandPoints(joints=skeleton_points(rigged.skeleton), landmarks=lms, side=rigged.side,
                      method="fitted reference")


def in_reference_topology(faces, n_vertices, ref) -> bool:
    """Whether a mesh has the reference's vertices and triangles (either winding: the left hand's is reversed)."""
    f = np.asarray(faces)
    r = ref.skin_faces
    return n_vertices == len(ref.skin_vertices) and f.shape == r.shape and (
        np.array_equal(f, r) or np.array_equal(f, r[:, ::-1]))


SIDE_RATIO = 0.5     # a hand is of the other side when it aligns this much better with that side's reference


def topology_side(vertices, right, left, side="auto") -> str:
    """The side of a mesh in the reference topology: the side whose reference it aligns with better (a
    similarity), which must agree with a ``side`` the user gave."""
    res = {}
    for s, ref in (("right", right), ("left", left)):
        scale, R, t = geometry.similarity(vertices, ref.skin_vertices)
        res[s] = float(np.linalg.norm(scale * vertices @ R.T + t - ref.skin_vertices, axis=1).mean())
    found = min(res, key=res.get)
    other = "left" if found == "right" else "right"
    if side not in ("auto", found) and res[found] < SIDE_RATIO * res[other]:
        raise MeasureError(f"this looks like a {found} hand, not a {side} one (it lies {res[found]:.1f} mm from the "
                           f"{found} reference, {res[other]:.1f} mm from the {other}): pass --side {found}")
    return found if side == "auto" else side


def find_points(vertices, faces, side="auto", log=None, fitted=None) -> HandPoints:
    """The measuring points of a hand mesh (mm): from the reference topology when the mesh has it, else from
    a fit of the reference (about a minute; ``fitted``: :func:`.rigging.fit_skeleton`'s for this mesh)."""
    from .anatomy.reference import reference

    right = reference("right")
    if in_reference_topology(faces, len(vertices), right):
        return points_from_topology(vertices, reference(topology_side(vertices, right, reference("left"), side)))
    if log:
        log("not in the reference's topology: fitting the reference hand onto it (about a minute)")
    return points_from_fit(vertices, faces, side=side, log=log, fitted=fitted)


# --------------------------------------------------------------------------------------------- measuring
@dataclass(frozen=True, eq=False)
class Measurements:
    """``values`` (ANSUR II column -> mm), ``not_measured`` (column -> why), ``levels`` (name -> (3,) the
    points the levels were taken at, mm), ``notes`` (what makes a number less comparable to the survey's), and
    the ``side`` and ``method`` of :class:`HandPoints`."""

    values: dict
    not_measured: dict
    levels: dict
    notes: tuple
    side: str
    method: str


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@dataclass(frozen=True, eq=False)
class Frame:
    """The hand's directions: ``axis`` (wrist centre to the third metacarpal's head: distal), ``forearm``
    (wrist centre to elbow: proximal), ``wrist_level`` (the styloid level: midway between the wrist
    landmarks), and ``mcp`` (4, 3) the metacarpal heads II-V."""

    axis: np.ndarray
    forearm: np.ndarray
    wrist_level: np.ndarray
    mcp: np.ndarray


def hand_frame(pts: HandPoints) -> Frame:
    """The :class:`Frame` of a hand's measuring points."""
    j, lm = pts.joints, pts.landmarks
    return Frame(axis=_unit(j[naming.mcp(3)] - j["wrist"]), forearm=_unit(j["elbow"] - j["wrist"]),
                 wrist_level=0.5 * (lm["wrist_radial"] + lm["wrist_ulnar"]),
                 mcp=np.array([j[naming.mcp(d)] for d in naming.FINGERS]))


def knuckle_plane(frame: Frame) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(origin, normal, across)`` of the plane of the metacarpal heads, where a tape around the knuckles
    lies: through heads II and V (origin midway), holding the palm's normal, facing distally. ``across`` is
    the direction across the hand's axis in the palm's plane (V -> II), along which a caliper measures the
    breadth. The plane leans from square to the axis by the slope of the knuckle line: a square plane
    through the heads would cut the little finger's web on a hand whose knuckle line slopes much
    (docs/measure.md)."""
    line = _unit(frame.mcp[0] - frame.mcp[3])
    palm_normal = _unit(np.cross(frame.axis, line))
    normal = _unit(np.cross(line, palm_normal))
    if normal @ frame.axis < 0:
        normal = -normal
    across = _unit(np.cross(palm_normal, frame.axis))
    if across @ line < 0:
        across = -across
    return 0.5 * (frame.mcp[0] + frame.mcp[3]), normal, across


def hand_lengths(pts: HandPoints, frame: Frame) -> tuple[dict, dict]:
    """``handlength`` and ``palmlength`` (mm) along the hand's axis, and the levels they end at."""
    j = pts.joints
    crease = j[naming.mcp(3)] + PROXIMAL_CREASE_FRACTION * (j["pip3"] - j[naming.mcp(3)])
    tip = pts.landmarks["tip3"]
    values = {"handlength": float((tip - frame.wrist_level) @ frame.axis),
              "palmlength": float((crease - frame.wrist_level) @ frame.axis)}
    return values, {"stylion_level": frame.wrist_level, "tip3": tip, "proximal_crease3": crease}


def knuckle_measures(vertices, faces, frame: Frame) -> tuple[dict, dict]:
    """``handbreadth`` and ``handcircumference`` (mm) on the palm's loop in the plane of the metacarpal heads;
    ``({}, {column: why})`` when no loop goes around the palm there."""
    origin, normal, across = knuckle_plane(frame)
    loop = section_around(vertices, faces, origin, normal, origin)
    if loop is None:
        why = "no closed skin loop around the palm at the metacarpal heads (is the mesh open there?)"
        return {}, {"handbreadth": why, "handcircumference": why}
    s = loop.points @ across
    return {"handbreadth": float(s.max() - s.min()), "handcircumference": hull_perimeter(loop.points, normal)}, {}


def forearm_reach(vertices, frame: Frame) -> float:
    """How far (mm) the mesh goes up the forearm from the styloid level."""
    return float(((np.asarray(vertices) - frame.wrist_level) @ frame.forearm).max())


def wrist_circumference(vertices, faces, pts: HandPoints, frame: Frame) -> float | None:
    """The tape around the wrist at the styloid level, across the forearm's axis; None without a closed loop."""
    loop = section_around(vertices, faces, frame.wrist_level, frame.forearm, pts.joints["wrist"])
    return None if loop is None else hull_perimeter(loop.points, frame.forearm)


def forearm_circumference(vertices, faces, pts: HandPoints, frame: Frame, reach: float) -> tuple[float, float]:
    """``(largest circumference, its level as a share of the styloid-to-elbow distance)`` over the levels of
    :data:`FOREARM_SEARCH` that the mesh reaches; ``(0, nan)`` when no level gives a closed loop."""
    length = float((pts.joints["elbow"] - frame.wrist_level) @ frame.forearm)
    wrist = pts.joints["wrist"]
    best = (0.0, float("nan"))
    for share in np.linspace(*FOREARM_SEARCH, FOREARM_LEVELS):
        level = share * length
        if level > reach - 1.0:
            break
        origin = frame.wrist_level + level * frame.forearm
        axis_point = wrist + share * (pts.joints["elbow"] - wrist)
        loop = section_around(vertices, faces, origin, frame.forearm, axis_point)
        if loop is not None:
            c = hull_perimeter(loop.points, frame.forearm)
            if c > best[0]:
                best = (c, float(share))
    return best


def forearm_measures(vertices, faces, pts: HandPoints, frame: Frame, largest=True) -> tuple[dict, dict, dict]:
    """``wristcircumference``, ``forearmcircumferenceflexed`` (unless not ``largest``: its search over the
    forearm's levels is most of a measurement's time) and ``radialestylionlength`` where the mesh reaches far
    enough up the forearm: ``(values, not measured with why, levels)``."""
    reach = forearm_reach(vertices, frame)
    values, missing, levels = {}, {}, {}
    wrist = wrist_circumference(vertices, faces, pts, frame)
    if wrist:
        values["wristcircumference"] = wrist
    else:
        missing["wristcircumference"] = ("no closed skin loop around the wrist at the styloid level (is the mesh cut "
                                         "there?)")
    length = float((pts.joints["elbow"] - frame.wrist_level) @ frame.forearm)
    if not largest:
        missing["forearmcircumferenceflexed"] = "not asked for"
    elif reach < FOREARM_MIN_REACH * length:
        missing["forearmcircumferenceflexed"] = (f"the mesh ends {max(reach, 0):.0f} mm above the wrist: no forearm "
                                                 f"(the elbow is about {length:.0f} mm above it)")
    else:
        c, share = forearm_circumference(vertices, faces, pts, frame, reach)
        if c > 0:
            values["forearmcircumferenceflexed"] = c
            levels["forearm_largest"] = frame.wrist_level + share * length * frame.forearm
        else:
            missing["forearmcircumferenceflexed"] = "no closed skin loop around the forearm"
    radiale = float((pts.joints["radiale"] - frame.wrist_level) @ frame.forearm)
    if reach < radiale - ELBOW_REACH_MARGIN_MM:
        missing["radialestylionlength"] = (f"the mesh ends {max(reach, 0):.0f} mm above the wrist, short of the "
                                           f"radiale (about {radiale:.0f} mm)")
    else:
        values["radialestylionlength"] = radiale
        levels["radiale"] = pts.joints["radiale"]
    return values, missing, levels


def straightened_hand_length(pts: HandPoints, frame: Frame) -> float:
    """The hand length the mesh would have with its middle finger straight along the hand's axis (mm): the
    wrist-to-knuckle part along the axis plus the finger's segments MCP-PIP-DIP-tip laid end to end."""
    j = pts.joints
    chain = [j[naming.mcp(3)], j["pip3"], j["dip3"], pts.landmarks["tip3"]]
    return float((j[naming.mcp(3)] - frame.wrist_level) @ frame.axis
                 + sum(np.linalg.norm(b - a) for a, b in zip(chain, chain[1:])))


def straightness_notes(pts: HandPoints, frame: Frame) -> list:
    """Why the numbers may not be the survey's: a middle finger bent away from the hand's axis, a bent wrist."""
    j = pts.joints
    finger = _unit(pts.landmarks["tip3"] - j[naming.mcp(3)])
    bend = float(np.degrees(np.arccos(np.clip(finger @ frame.axis, -1.0, 1.0))))
    wrist = float(np.degrees(np.arccos(np.clip(-frame.forearm @ frame.axis, -1.0, 1.0))))
    notes = []
    if bend > STRAIGHT_FINGER_DEG:
        notes.append(f"the middle finger points {bend:.0f} deg away from the hand's axis: handlength reads short of "
                     f"a flat hand's (the survey measures the hand flat, fingers straight); straightened, it would be "
                     f"about {straightened_hand_length(pts, frame):.0f} mm")
    if wrist > 2 * STRAIGHT_FINGER_DEG:
        notes.append(f"the wrist is bent {wrist:.0f} deg: the wrist and forearm circumferences are taken across the "
                     f"forearm, the hand's measures across the hand")
    return notes


def measure_points(vertices, faces, pts: HandPoints, forearm_largest=True, one_piece=False) -> Measurements:
    """Every column of :data:`MEASURES` the mesh ``(vertices (n, 3) mm, faces (m, 3))`` allows, from its
    measuring points ``pts``; without ``forearm_largest``, all but the forearm's largest circumference. A mesh
    known to be ``one_piece`` (the reference topology) skips the search for its largest component."""
    from .rigging import largest_component

    if one_piece:
        v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)
    else:
        keep, f = largest_component(np.asarray(vertices, float), np.asarray(faces, np.int64))
        v = np.asarray(vertices, float)[keep]
    frame = hand_frame(pts)
    values, levels = hand_lengths(pts, frame)
    knuckles, missing = knuckle_measures(v, f, frame)
    values.update(knuckles)
    levels["knuckle_plane"] = knuckle_plane(frame)[0]
    arm_values, arm_missing, arm_levels = forearm_measures(v, f, pts, frame, largest=forearm_largest)
    values.update(arm_values)
    missing.update(arm_missing)
    levels.update(arm_levels)
    missing.update(OMITTED)
    for k in [k for k, x in values.items() if not np.isfinite(x)]:
        missing[k] = "the measuring points are degenerate here (no direction or level to measure along)"
        del values[k]
    order = list(MEASURES)
    return Measurements(values={k: values[k] for k in order if k in values},
                        not_measured={k: missing[k] for k in [*order, *OMITTED] if k in missing},
                        levels=levels, notes=tuple(straightness_notes(pts, frame)), side=pts.side, method=pts.method)


def check_mesh(vertices, faces):
    """Refuse at the door what cannot be measured: no triangles, NaN, indices out of range."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1:] != (3,) or f.ndim != 2 or f.shape[1:] != (3,) or not len(v) or not len(f):
        raise MeshError("the mesh has no triangles to measure")
    if not np.isfinite(v).all():
        raise MeshError("the mesh has NaN or infinite coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"the mesh's triangles name vertices outside its {len(v)} vertices")
    if np.ptp(v[np.unique(f)], axis=0).min() <= 0:
        raise MeshError("the mesh is flat or a point: it has no volume to measure")


def measure(vertices, faces, side="auto", log=None) -> Measurements:
    """The ANSUR II hand (and forearm) measurements of a hand mesh in millimetres (module docstring)."""
    check_mesh(vertices, faces)
    if side not in ("auto", *naming.SIDES):
        raise MeasureError(f"side must be auto, right or left, not {side!r}")
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    return measure_points(v, f, find_points(v, f, side=side, log=log))


def document(m: Measurements, mesh_name: str) -> dict:
    """The JSON document of :class:`Measurements` (``anatomic-hand measure``), millimetres rounded to 0.01."""
    return {"units": "mm", "mesh": mesh_name, "side": m.side, "landmarks_from": m.method,
            "measurements": {k: round(float(x), 2) for k, x in m.values.items()},
            "not_measured": dict(m.not_measured),
            "definitions": {k: MEASURES[k] for k in m.values},
            "levels": {k: np.round(np.asarray(p, float), 3).tolist() for k, p in m.levels.items()},
            "notes": list(m.notes)}
