"""The whole fit of one scan: initialisation, articulated LM, elastic stage, pose normalisation, metrics."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .. import geometry, kinematics, naming, skinning
from ..hand_features import find_digits
from ..anatomy.reference import Reference
from ..errors import MeshError
from ..rotations import rotvec_to_matrix
from .articulated import DIGIT_STARTS, State, fit_articulated, hand_vertices, hierarchy, without_elbow
from .correspond import ScanIndex
from .elastic import elastic
from .init import check_required, initial_pose


@dataclass(frozen=True, eq=False)
class FitResult:
    reference: Reference          # the reference that was fitted (the mirrored one when the scan showed the other side)
    pose: kinematics.Pose
    groups: dict
    articulated: np.ndarray       # (n, 3) reference topology, scan frame, after the LM stage
    registered: np.ndarray        # after the elastic stage
    normalised: np.ndarray        # pose-normalised, centred at its centre of gravity
    rest_shape: skinning.RestShape  # the same with the subject's skeleton (what the shape model learns)
    observed: np.ndarray          # (n,) bool: registered vertices the scan saw (matched in the elastic stage)
    joints: dict
    landmarks: dict
    report: dict


def _distances(ref, registered, index: ScanIndex):
    """Surface distances scan -> model and model -> scan: mean, median, 95th percentile, per region."""
    faces = ref.skin_faces
    q_model = geometry.MeshQuery(registered, faces)
    _, d_sm, _, _ = q_model.closest(index.vertices)
    _, d_ms, _, _ = index.query.closest(registered)

    def stats(d):
        return {"mean": round(float(d.mean()), 4), "median": round(float(np.median(d)), 4),
                "p95": round(float(np.percentile(d, 95)), 4)}

    dom = ref.dominant_bones()
    region = np.array([naming.collection_of(ref.skeleton.base_names[b]) for b in dom])
    per_region = {r: stats(d_ms[region == r]) for r in np.unique(region)}
    return {"scan_to_model": stats(d_sm), "model_to_scan": stats(d_ms), "model_to_scan_by_region": per_region}


LANDMARK_MAX_OFF_SCAN_MM = 15.0
HAND_MATCH_MM = 3.0           # a fitted hand's surface lies this close to the scan ...
HAND_MIN_MATCHED = 0.5        # ... over at least this share of the hand (not the arm, which may be cut)


def _check_landmarks_on_scan(index, landmarks):
    for name, p in landmarks.items():
        d = float(index.tree.query(np.asarray(p, float))[0])
        if d > LANDMARK_MAX_OFF_SCAN_MM:
            raise MeshError(f"landmark {name} is {d:.0f} mm from the scan: the landmarks and the scan must share "
                            f"units and frame (check --units)")


def hand_match_fraction(ref, index, vertices, to_surface=False):
    """Share of the fitted hand (not the arm) within HAND_MATCH_MM of the scan's vertices, or of its surface
    (``to_surface``: fair to coarse meshes, whose vertices lie far apart, but lenient with a mirror image)."""
    hand = hand_vertices(ref)
    if to_surface:
        _, d, _, _ = index.query.closest(vertices[hand], max_dist=HAND_MATCH_MM)
    else:
        d, _ = index.tree.query(vertices[hand], k=1)
    return float((d <= HAND_MATCH_MM).mean())


def _check_is_a_hand(ref, index, articulated, landmarks):
    matched = hand_match_fraction(ref, index, articulated)
    if matched >= HAND_MIN_MATCHED:
        return
    # a mirror-image hand fits the other side's reference far better: say so. The probe is a short fit;
    # if it cannot even start (implausible landmarks for the mirrored hand, a degenerate solve) the scan is
    # simply no hand of either side
    other = ref.mirrored()
    try:
        pose_m, _ = initial_pose(other, landmarks, index.vertices, index.normals)
        st = State(pose_m.angles.copy(), {}, rotvec_to_matrix(pose_m.root_rotation), pose_m.root_translation,
                   pose_m.global_scale)
        mirrored, _ = fit_articulated(other, index, st, outer_iterations=1, max_nfev=10)
        vm = skinning.pose_vertices(kinematics.forward(other.skeleton, mirrored.pose(other.skeleton)), other.binding,
                                    other.skin_vertices)
        other_fits = hand_match_fraction(other, index, vm) >= HAND_MIN_MATCHED
    except (ValueError, np.linalg.LinAlgError):   # AnatomicHandError is a ValueError
        other_fits = False
    if other_fits:
        raise MeshError(f"this looks like a {other.side} hand, not a {ref.side} one: pass --side {other.side}")
    raise MeshError(f"the scan does not look like a hand: after fitting, only {100 * matched:.0f}% of the reference "
                    f"hand lies within {HAND_MATCH_MM:.0f} mm of it (check the landmarks and --side)")


SIDE_PROBE_MARGIN = 0.1       # the other side's palm must match this much more of its palm ...
SIDE_PROBE_RATIO = 0.8        # ... and lie this much nearer (median) to be taken for the scan's side
# not a hand: the better side's palm probe matches less than this share and lies farther than this (median).
# Hands of both sides and families gave 0.53-0.92 and 0.7-2.9 mm (the MakeHuman hand 0.57, 2.6 mm); a sphere
# 0.39, 4.8 mm; a cylinder 0.27, 5.5 mm
NOT_A_HAND_PALM = (0.45, 4.0)


def initial_state(ref: Reference, index: ScanIndex, landmarks, faces) -> State:
    """The articulated fit's first state: the initialisation (:func:`.init.initial_pose`) from the landmarks on
    the scan (its points, normals and triangles)."""
    pose0, groups0 = initial_pose(ref, landmarks, index.vertices, index.normals, faces)
    return State(angles=pose0.angles.copy(), groups=dict(groups0), rotation=rotvec_to_matrix(pose0.root_rotation),
                 translation=pose0.root_translation.copy(), global_scale=pose0.global_scale)


@dataclass(frozen=True, eq=False)
class PalmProbe:
    """The hierarchy's first group (the wrist's search and the palm) fitted briefly from the landmark start:
    ``matched`` the share of the palm within HAND_MATCH_MM of the scan, ``median_mm`` the palm's median
    distance, ``state`` and ``levels`` the fit's end and its per-level report, ``seconds`` its time. The fit
    goes on from the fitted side's probe: the first group is then this short fit (one correspondence refresh a
    level, ten evaluations, without the landmark terms), which the first pass's second fit of the group makes
    good."""

    matched: float
    median_mm: float
    state: State | None
    levels: list
    seconds: float = 0.0

    @property
    def found(self) -> bool:
        """Whether the palm lies on the scan (:data:`NOT_A_HAND_PALM`)."""
        return palm_found(self.matched, self.median_mm)


def palm_found(matched, median_mm) -> bool:
    """Whether a palm placed on the scan lies on it: not both under :data:`NOT_A_HAND_PALM`'s share and beyond
    its distance."""
    return not (matched < NOT_A_HAND_PALM[0] and median_mm > NOT_A_HAND_PALM[1])


def palm_probe(ref: Reference, index: ScanIndex, landmarks, faces) -> PalmProbe:
    """:class:`PalmProbe` of ``ref`` on the scan: 0.5-0.9 s. A mirror-image hand's palm ends 2-4 times farther
    than the right side's (on synthetic scans of both sides and the MakeHuman hand)."""
    t0 = time.perf_counter()
    st, levels = fit_articulated(ref, index, initial_state(ref, index, landmarks, faces), outer_iterations=1,
                                 max_nfev=10, groups_run=1)
    return PalmProbe(*palm_match(ref, index, st), st, levels, time.perf_counter() - t0)


def palm_match(ref: Reference, index: ScanIndex, state: State) -> tuple[float, float]:
    """The palm of ``ref`` posed by ``state``: the share within HAND_MATCH_MM of the scan, its median distance."""
    v = skinning.pose_vertices(kinematics.forward(ref.skeleton, state.pose(ref.skeleton)), ref.binding,
                               ref.skin_vertices)
    names = ref.skeleton.base_names
    palm = np.isin(ref.dominant_bones(), [b for b, n in enumerate(names) if n.startswith("metacarpal")])
    _, d, _, _ = index.query.closest(v[palm])
    return float((d <= HAND_MATCH_MM).mean()), float(np.median(d))


def other_side(ref: Reference) -> Reference:
    """The reference of the other side: the built-in one (cached) for the built-in reference, else the mirror."""
    from ..anatomy.reference import reference

    other = "left" if ref.side == "right" else "right"
    return reference(other) if ref is reference(ref.side) else ref.mirrored()


def _has_five_digits(index: ScanIndex) -> bool:
    """Whether the scan's own geometry shows a hand's five digits (:func:`..hand_features.find_digits`, about
    1 s on a 45k-vertex scan). Asked only when no palm is found on the scan (:func:`palm_found`): by neither
    side's probe, nor again after the palm's full fit (:data:`PALM_RECHECK_AFTER`). A sphere or a rod has no
    five digits. A scan let through here is still checked after the fit (:func:`_check_is_a_hand`)."""
    try:
        find_digits(index.vertices, index.faces)
    except MeshError:
        return False
    return True


def _refuse_unless_five_digits(index: ScanIndex, matched: float, when: str, check: dict):
    check["five_digits"] = _has_five_digits(index)
    if not check["five_digits"]:
        raise MeshError(f"the scan does not look like a hand: {when}, only {100 * matched:.0f}% of the "
                        f"palm lies within {HAND_MATCH_MM:.0f} mm of it, and no five digits are found on its "
                        f"surface (check the landmarks and --units)")


# When the side's palm probe finds no palm, the fit asks again once it has fitted the palm in full: after the
# first pass's groups up to and including its second fit of the hand (the wrist and the palm, with the
# landmark terms, after the arm, the placement and the widths). A probe placed by the landmarks alone misses a
# hand whose middle finger is flexed (its tip landmark pulls the palm's start toward the palm): six posed
# MakeHuman scans gave 35-62% of the palm matched at the probe (two under the line's 45%, 4.3-4.4 mm at the
# median) and 58-69% (1.9-2.5 mm) at this point. Only a palm missed here too costs the five-digit test.
PALM_RECHECK_AFTER = ("hand", 2)      # (group, its occurrence in the hierarchy)


def _recheck_group(has_elbow: bool) -> int:
    """The number of the hierarchy's groups up to :data:`PALM_RECHECK_AFTER`."""
    name, nth = PALM_RECHECK_AFTER
    groups = hierarchy() if has_elbow else without_elbow(hierarchy())
    return [i for i, g in enumerate(groups) if g.name == name][nth - 1] + 1


def _palm_figures(matched, median_mm) -> dict:
    return {"matched": round(float(matched), 3), "median_mm": round(float(median_mm), 2),
            "found": palm_found(matched, median_mm)}


def check_side(ref: Reference, index: ScanIndex, landmarks, faces, follow=False) -> tuple[Reference, PalmProbe, bool]:
    """The reference of the scan's side, its :class:`PalmProbe`, and whether either side's probe found a palm
    on the scan (:attr:`PalmProbe.found`; :func:`fit` asks again later when neither did): ``ref``, or with
    ``follow`` its other side when the scan is clearly of that side (without ``follow`` that is an error
    naming the side)."""
    mine = palm_probe(ref, index, landmarks, faces)
    if mine.matched > 1.0 - SIDE_PROBE_MARGIN:
        return ref, mine, True      # no other side's palm can match SIDE_PROBE_MARGIN more of itself
    mirror = other_side(ref)
    try:
        theirs = palm_probe(mirror, index, landmarks, faces)
    except (ValueError, np.linalg.LinAlgError):     # the mirrored hand cannot even start: no match
        theirs = PalmProbe(0.0, np.inf, None, [])
    found = mine.found or theirs.found
    if theirs.matched > mine.matched + SIDE_PROBE_MARGIN and theirs.median_mm < SIDE_PROBE_RATIO * mine.median_mm:
        if not follow:
            raise MeshError(f"this looks like a {mirror.side} hand, not a {ref.side} one: pass --side {mirror.side}")
        return mirror, theirs, found
    return ref, mine, found


def fit(ref: Reference, scan_vertices, scan_faces, landmarks: dict, elastic_stage=True, articulated_stage=True,
        log=None, check_hand=True, landmark_term=True, digit_starts=DIGIT_STARTS, side="check") -> FitResult:
    """Register the reference onto a scan. ``landmarks`` holds at least wrist_radial, wrist_ulnar and tip3
    (elbow_pit when the elbow was scanned), in the scan's frame and units (mm). They initialise the fit and,
    with ``landmark_term``, stay in its energy as soft terms (not for guessed landmarks, which only start it).
    ``digit_starts``: candidates fitted in each digit's first search (1 for a quicker, less sure fit).
    ``side``: ``"check"`` refuses a scan of the other side (:func:`check_side`), ``"follow"`` fits the
    other side's reference then (``FitResult.reference``), ``None`` trusts ``ref``."""
    v = np.asarray(scan_vertices, float)
    f = np.asarray(scan_faces, np.int64)
    if len(v) < 100 or len(f) < 100:
        raise MeshError(f"the scan has only {len(v)} vertices and {len(f)} triangles: too little to fit")
    t_start = time.perf_counter()
    skel = ref.skeleton
    check_required(landmarks)
    index = ScanIndex.build(v, f)
    _check_landmarks_on_scan(index, landmarks)
    given = ref
    probe, found = None, True
    if side is not None:
        ref, probe, found = check_side(ref, index, landmarks, f, follow=side == "follow")
        skel = ref.skeleton
    report = {"stages": {}}
    t0 = time.perf_counter()
    if articulated_stage and probe is not None:
        # the side's palm probe ran the hierarchy's first group (the wrist's search and the palm) briefly: the
        # fit goes on from there (:class:`PalmProbe`)
        state, levels, done, before = probe.state, list(probe.levels), 1, probe.seconds
        for info in levels if log else ():
            log(info)
    else:
        state, levels, done, before = initial_state(ref, index, landmarks, f), [], 0, 0.0
    # how the scan was found to show a hand's palm (or its five digits): the report's "palm_check" (empty
    # when the side is not checked: side=None)
    check = {} if probe is None else {"probe": _palm_figures(probe.matched, probe.median_mm)}
    if not articulated_stage and not found:
        _refuse_unless_five_digits(index, probe.matched, "placed by its landmarks", check)
    if articulated_stage:
        has_elbow = "elbow_pit" in landmarks
        stops = [done, None]
        if not found:                                        # asked again after the palm's full fit
            stops.insert(1, _recheck_group(has_elbow))
        for start, stop in zip(stops, stops[1:]):
            state, more = fit_articulated(ref, index, state, log=log, has_elbow=has_elbow, groups_from=start,
                                          groups_run=stop, landmarks=landmarks if landmark_term else None,
                                          digit_starts=digit_starts)
            levels += more
            if stop is not None:
                matched, median_mm = palm_match(ref, index, state)
                check["after_palm_fit"] = _palm_figures(matched, median_mm)
                if not palm_found(matched, median_mm):
                    _refuse_unless_five_digits(index, matched, "with its palm fitted", check)
        report["stages"]["articulated"] = {"levels": levels, "iterations": sum(lv["evaluations"] for lv in levels),
                                           "rms_mm": levels[-1]["rms_mm"] if levels else None,
                                           "seconds": round(time.perf_counter() - t0 + before, 3)}
    pose = state.pose(skel)
    st = kinematics.forward(skel, pose)
    binding = ref.binding
    articulated = skinning.pose_vertices(st, binding, ref.skin_vertices)
    if articulated_stage and check_hand:
        _check_is_a_hand(ref, index, articulated, landmarks)
    registered = articulated
    observed = np.zeros(len(articulated), bool)
    if elastic_stage:
        ids = [ref.landmark_vertices[n] for n in landmarks if n in ref.landmark_vertices]
        tg = [landmarks[n] for n in landmarks if n in ref.landmark_vertices]
        registered, erep = elastic(articulated, ref.skin_faces, index, np.array(ids, int), np.array(tg, float))
        observed = erep.pop("observed")
        report["stages"]["elastic"] = erep
    # pose normalisation (sec. 2.4): undo articulation and placement, keep the subject's proportions
    unposed = skinning.unpose_vertices(st, binding, registered)
    shape = skinning.rest_shape(skel, binding, unposed, pose.scales, pose.global_scale)
    lms = ref.landmarks_on(registered)
    joints = ref.joints_at(st.heads)
    report["distances"] = _distances(ref, registered, index)
    report["side"] = ref.side
    report["palm_check"] = check
    report["side_from_scan"] = ref is not given        # the other side's reference was fitted
    report["seconds"] = round(time.perf_counter() - t_start, 3)
    return FitResult(reference=ref, pose=pose, groups=state.groups, articulated=articulated, registered=registered,
                     normalised=shape.vertices, rest_shape=shape, observed=observed, joints=joints, landmarks=lms,
                     report=report)
