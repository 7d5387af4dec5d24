"""Rig an artist's own hand mesh: register the reference onto it (the articulated fit), carry the fitted
skeleton into the mesh, and compute heat-diffusion weights on the mesh itself.

Without landmarks the fit starts from the hand's geometry (:mod:`.hand_features`): the five digits are the
geodesic extremities of the skin that are tubes, the wrist end is the cut (open or capped) or the forearm,
the thumb is the digit whose base lies nearest the wrist end, and the fingers follow along the knuckle line;
no pose, orientation or elongation is assumed. The wrist is the ring of the skin at the reference's palm
length (scaled by the fingers' lengths) from the fingers' bases toward the wrist end. The reference, placed
on the two wrist points and the knuckles' line (:func:`start_landmarks`) at a few wrist levels, and of the
side the fingers' curl shows (both sides when the hand is flat), is scored by how well it lies on the
mesh merely placed; the best start gets the articulated fit, the fingertips found held as soft landmark
terms (:data:`TIP_TERMS`). A mesh without five digits is refused with what was found; a hand found but
fitted badly says so in the report (``fit_warnings``: the share of the hand on the mesh, joint centres
outside the skin, fingertip bones outside their digits).

The rig's rest pose is the mesh as modelled: the fitted posed skeleton becomes the rest skeleton, and each
joint's range is moved by the angle it was fitted at, so the anatomical range of motion is kept.
"""
from __future__ import annotations

import copy
import functools
import hashlib
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp

from . import geometry, hand_features, kinematics, naming, preset_fit, skinning
from .anatomy.reference import Reference
from .control_drivers import Tuning
from .skeleton import Skeleton
from .errors import MeshError

PLACEMENT_STRIDE = 4        # every fourth hand vertex scores a placement
MIN_MATCH = 0.6             # a rigged hand lies within 3 mm of the mesh's surface over this share at least
# Wrist levels tried around the estimate, in the reference's palm lengths (scaled) along the surface: the
# estimate lay 2-16 mm from the true wrist on the rigging family (docs/rigging.md), a palm is ~90 mm.
WRIST_OFFSETS = (-0.3, -0.15, 0.0, 0.15, 0.3)
SIDE_SURE = 0.5             # a side_from_shape confidence from which only that side is fitted
# The fingertips found on the surface stay in the fit's energy as soft terms (each in its own digit's
# levels): they hold a curled digit in its own basin (measured in docs/rigging.md).
TIP_TERMS = True
GEOMETRY_DIGIT_STARTS = 1   # candidates fitted in each digit's first search when the tips are held ...
GEOMETRY_REFRESHES = 2      # ... and correspondence refreshes per level (the fit's default 3 gave the same joints)
# A fit from the geometry that lies poorly on the mesh is fitted again from the next best-placed wrist levels,
# and the best kept: the best-placed start can lead the fit into a wrong basin (the MakeHuman hand spread, from
# a start 0.3 palm lengths distal of the estimate, ended with its ring finger in the middle finger's skin, 67%
# on the mesh; the rigging family's good fits lie 83-100% on it; docs/rigging.md). At worst three fits.
RETRY_MATCH = 0.8
RETRY_LEVELS = 2
# The last rigs of this process, by what they were computed from: a rig is deterministic, so rigging the same
# mesh again with the same landmarks and side (Blender's Adjust Last Operation panel, a second Rig Selected to
# replace the first, undo and rig again) takes the earlier result at once instead of 10-20 s of fitting.
RIGS_KEPT = 2


@dataclass(frozen=True, eq=False)
class Rigged:
    """The result: ``skeleton`` (rest = the mesh's pose, mm, the mesh's frame), ``weights (n, B)`` CSR in the
    mesh's vertex order, the ``landmarks`` used, the fit's ``report`` and which ``side`` was found."""

    skeleton: Skeleton
    weights: sp.csr_matrix
    landmarks: dict
    side: str
    report: dict
    tuning: Tuning = Tuning()        # the presets fitted to the mesh's own skin (preset_fit)


@dataclass(frozen=True, eq=False)
class SkeletonFit:
    """The first part of a rig (:func:`fit_skeleton`): the fitted ``skeleton`` (rest = the mesh's pose), the
    ``landmarks`` used, which ``side`` was found and the fit's ``report``."""

    skeleton: Skeleton
    landmarks: dict
    side: str
    report: dict


def largest_component(vertices, faces):
    """Vertex ids and faces (renumbered) of the skin: the largest connected part by area, split seams
    joined (:func:`.hand_features.skin_part`)."""
    return hand_features.skin_part(vertices, faces)


@functools.lru_cache(maxsize=2)
def reference_proportions(side: str) -> hand_features.Proportions:
    """The built-in reference's :class:`~.hand_features.Proportions` (memoised: half a second each side)."""
    from .anatomy.reference import reference

    return hand_features.proportions(reference(side))


def start_landmarks(ref: Reference, found: hand_features.Digits, props: hand_features.Proportions,
                    level: float) -> dict:
    """The initialisation's three landmarks for a wrist ``level`` (mm from the wrist end along the surface):
    the wrist ring's radial and ulnar points, and the reference's middle fingertip where the similarity that
    maps the reference's wrist points and finger bases onto the mesh's puts it. That tip stands for the
    hand's length and direction (what the initialisation takes from it), not for the mesh's fingertip,
    which a curled finger carries anywhere."""
    _, radial, ulnar = hand_features.wrist_at(found, level, props)
    src = np.vstack([ref.landmarks["wrist_radial"], ref.landmarks["wrist_ulnar"], props.bases])
    dst = np.vstack([radial, ulnar] + [found.digits[d].base for d in naming.FINGERS])
    s, R, t = geometry.similarity(src, dst)
    return {"wrist_radial": radial, "wrist_ulnar": ulnar, "tip3": s * R @ ref.landmarks["tip3"] + t}


def find_landmarks(vertices, faces, side="right") -> dict:
    """``wrist_radial``, ``wrist_ulnar`` and the fingertips ``tip1``-``tip5`` of a hand mesh from its
    geometry (:mod:`.hand_features`; the wrist at the estimated level)."""
    keep, fk = largest_component(vertices, faces)
    found = hand_features.find_digits(np.asarray(vertices, float)[keep], fk)
    props = reference_proportions(side)
    _, radial, ulnar = hand_features.wrist_at(found, hand_features.wrist_level(found, props), props)
    return {"wrist_radial": radial, "wrist_ulnar": ulnar, **found.tips()}


def rest_skeleton(skel: Skeleton, pose: kinematics.Pose) -> Skeleton:
    """The skeleton in a fitted pose as a new rest skeleton: heads, tails and frames posed; every joint's
    range moved by the angle it was fitted at (angles of the new rig are zero at the mesh's pose)."""
    st = kinematics.forward(skel, pose)
    frames = np.transpose(st.frames, (0, 2, 1))          # world-to-bone C_b of the posed bones
    angles = np.asarray(pose.angles, float)
    return replace(skel, heads=st.heads.copy(), tails=kinematics.tails(skel, st), frames=frames,
                   dof_min=skel.dof_min - angles, dof_max=skel.dof_max - angles)


PLAUSIBLE_ARM_MM = 450.0     # about the size of a hand with forearm: what "auto" units scale a mesh toward


def auto_scale(vertices) -> float:
    """The power of ten that brings a mesh of unknown units to millimetres of a plausible hand."""
    extent = float(np.ptp(np.asarray(vertices, float), axis=0).max())
    if extent <= 0:
        raise MeshError("the mesh has zero size")
    return float(10.0 ** np.round(np.log10(PLAUSIBLE_ARM_MM / extent)))


def check_scene_size(vertices_mm, unit_scale: float):
    """Refuse a mesh that is no plausible hand at the scene's unit scale, naming the size measured and the
    unit scale (or object scale) that would make it one: a hand modelled in other units than the scene's
    is the usual cause, and the fit would fail later with a less helpful message."""
    from .errors import UnitsError
    from .io import PLAUSIBLE_EXTENT_MM

    extent = float(np.ptp(np.asarray(vertices_mm, float), axis=0).max())
    lo, hi = PLAUSIBLE_EXTENT_MM
    if lo <= extent <= hi:
        return
    if extent <= 0:
        raise UnitsError("the mesh has zero size")
    k = auto_scale(vertices_mm)
    raise UnitsError(f"the mesh measures {extent:.4g} mm across at this scene's unit scale ({unit_scale:g}), and a "
                     f"hand measures {lo:.0f}-{hi:.0f} mm: set the scene's Unit Scale to {unit_scale * k:g}, or "
                     f"scale the object by {k:g} and apply the scale")


def skeleton_document(skel: Skeleton, factor=1.0, units="mm") -> dict:
    """``skeleton.json`` (the reference's schema) with positions divided by ``factor`` (mm per mesh unit)."""
    d = replace(skel, heads=skel.heads / factor, tails=skel.tails / factor).to_dict()
    d["units"] = units
    d["mm_per_unit"] = factor
    return d


def joints_outside_skin(skel, vertices, faces) -> list | None:
    """The hand's joint centres (the heads of its deforming bones beyond the forearm) that lie outside a
    closed skin, by ray parity: a rig whose joints leave the skin bends the mesh wrong. ``None`` when the
    skin is not closed (an open cut at the wrist), where inside has no meaning."""
    if not geometry.mesh_topology_report(vertices, faces)["watertight"]:
        return None
    hand = [b for b, base in enumerate(skel.base_names)
            if skel.deform[b] and naming.collection_of(base) != "Arm" and base != naming.WRIST]
    inside = geometry.points_inside(skel.heads[hand], vertices, faces)
    return [skel.names[b] for b, ok in zip(hand, inside) if not ok]


def rig_mesh(vertices, faces, landmarks=None, side="auto", log=None, fitted=None) -> Rigged:
    """Rig a hand mesh (millimetres): the skeleton fitted into it (:func:`fit_skeleton`, or ``fitted``, its
    result for this mesh), heat weights, and the presets fitted to its skin (:mod:`.preset_fit`). A mesh
    rigged a moment ago with the same landmarks and side gets a copy of that rig (:data:`RIGS_KEPT`)."""
    from .weights import heat_weights, separate_digits

    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    key = None
    if fitted is None:
        key = _rig_key(v, f, landmarks, side)
        with _recent_lock:
            earlier = _recent_rigs.get(key)
            if earlier is not None:
                _recent_rigs.move_to_end(key)
        if earlier is not None:
            if log:
                log("the same mesh, landmarks and side as a rig a moment ago: its result is taken again")
            return copy.deepcopy(earlier)
        fitted = fit_skeleton(v, f, landmarks, side, log)
    skel = fitted.skeleton
    W = separate_digits(heat_weights(v, f, skel.heads, skel.tails, deform=skel.deform, parents=skel.parents), skel)
    tuning, presets = preset_fit.fit_tuning(skel, v, f, W)
    if log:
        log("presets fitted to the mesh's skin: " + ", ".join(
            f"{n} {'ok' if r['meets_limits'] else 'NOT within the limits'} (deepest {r['deepest_mm']:.1f} mm)"
            for n, r in presets["presets"].items()))
    rigged = Rigged(skeleton=skel, weights=W, landmarks=fitted.landmarks, side=fitted.side,
                    report={**fitted.report, "presets": presets}, tuning=tuning)
    if key is not None:
        with _recent_lock:
            _recent_rigs[key] = copy.deepcopy(rigged)
            while len(_recent_rigs) > RIGS_KEPT:
                _recent_rigs.popitem(last=False)
    return rigged


_recent_rigs: OrderedDict = OrderedDict()       # key (_rig_key) -> Rigged, the newest last
_recent_lock = threading.Lock()


def _rig_key(v, f, landmarks, side) -> str:
    """A digest of everything a rig is computed from: the mesh's coordinates and triangles, the landmarks
    (name and point) and the side."""
    h = hashlib.sha256()
    for a in (v, f):
        h.update(str(a.shape).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(str(side).encode())
    for name in sorted(landmarks or {}):
        h.update(name.encode())
        h.update(np.asarray(landmarks[name], float).tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class _Start:
    """One start of the fit: the reference of one ``side``, its initialisation ``landmarks`` and the soft
    ``terms`` (name -> point) held in the fit (``None``: landmarks from a file, which are their own terms),
    scored by its placement's median distance (mm)."""

    score: float
    side: str
    landmarks: dict
    terms: dict | None
    others: tuple = ()          # the same side's starts at the other wrist levels, best placed first


@dataclass(frozen=True, eq=False)
class _Fitted:
    """An articulated fit: its ``pose``, the posed reference skin (``articulated``), the reference's
    landmarks on it, the share of the hand on the mesh (``match``) and the fit's ``report``."""

    ref: Reference
    pose: kinematics.Pose
    articulated: np.ndarray
    landmarks: dict
    match: float
    report: dict


def _articulated_fit(ref, index, faces, start: _Start, digit_starts) -> _Fitted:
    """The articulated fit from ``start``: for landmarks from a file, :func:`.registration.fit` (which checks
    that they lie on the mesh and holds them as soft terms); for a start from the geometry, its hierarchy
    (:func:`.registration.articulated.fit_articulated`) from the start's landmarks with its ``terms`` held,
    without that check (the start's middle fingertip stands for the hand's length, off a curled finger)."""
    from .registration import fit
    from .registration.articulated import fit_articulated
    from .registration.fit import hand_match_fraction, initial_state

    if start.terms is None:
        res = fit(ref, index.vertices, faces, start.landmarks, elastic_stage=False, check_hand=False,
                  landmark_term=True, digit_starts=digit_starts, side=None)
        pose, posed, report = res.pose, res.articulated, res.report
    else:
        t0 = time.perf_counter()
        state, levels = fit_articulated(ref, index, initial_state(ref, index, start.landmarks, faces),
                                        has_elbow=False, landmarks=start.terms or None, digit_starts=digit_starts,
                                        outer_iterations=GEOMETRY_REFRESHES)
        pose = state.pose(ref.skeleton)
        posed = skinning.pose_vertices(kinematics.forward(ref.skeleton, pose), ref.binding, ref.skin_vertices)
        seconds = round(time.perf_counter() - t0, 3)
        report = {"stages": {"articulated": {"levels": levels, "iterations": sum(lv["evaluations"] for lv in levels),
                                             "rms_mm": levels[-1]["rms_mm"] if levels else None,
                                             "seconds": seconds}}}
    return _Fitted(ref, pose, posed, ref.landmarks_on(posed), hand_match_fraction(ref, index, posed, to_surface=True),
                   report)


def _fitted_again(index, faces, start: _Start, res: _Fitted, digit_starts, log) -> tuple[_Fitted, int]:
    """``res`` (the fit from ``start``), or where it lies on the mesh under :data:`RETRY_MATCH`, the best of it
    and the fits from the start's next :data:`RETRY_LEVELS` wrist levels; and how many levels were fitted."""
    fitted = 1
    for other in start.others[:RETRY_LEVELS]:
        if res.match >= RETRY_MATCH:
            break
        again = _articulated_fit(res.ref, index, faces, other, digit_starts)
        fitted += 1
        if log:
            log(f"only {100 * res.match:.0f}% of the fitted hand lies on the mesh: from another wrist level "
                f"{100 * again.match:.0f}%")
        if again.match > res.match:
            res = again
    return res, fitted


def _geometry_starts(skin_v, fk, index, sides, log):
    """The starts from the hand's geometry, per side the best-placed of the wrist levels tried (the others, best
    placed first, in its ``others``). ``sides``: the sides to try (``None``: what the shape says, both when it
    cannot tell). Returns ``(the digits found, starts, the side the shape says, how surely)``."""
    from .anatomy.reference import reference
    from .registration.articulated import hand_vertices

    found = hand_features.find_digits(skin_v, fk)
    props = reference_proportions("right")
    level = hand_features.wrist_level(found, props)
    palm = hand_features.palm_length(found, props)
    shape_side, sure = hand_features.side_from_shape(found, hand_features.wrist_at(found, level, props)[0])
    if log:
        log(f"found five digits and the wrist end ({found.end}); the fingers' curl says a {shape_side} hand "
            f"({100 * sure:.0f}% sure)")
    if sides is None:
        other = "left" if shape_side == "right" else "right"
        sides = (shape_side,) if sure >= SIDE_SURE else (shape_side, other)
    elif sure >= SIDE_SURE and shape_side not in sides:
        # a side given against what the shape surely says (as a fit refuses a scan of the other side)
        raise MeshError(f"the mesh looks like a {shape_side} hand, not a {sides[0]} one (its fingers curl that way, "
                        f"{100 * sure:.0f}% sure): rig it with side {shape_side} or auto")
    levels = [level + k * palm for k in WRIST_OFFSETS]
    terms = found.tips() if TIP_TERMS else {}
    placed = {}
    for s in sides:
        ref = reference(s)
        props_s = reference_proportions(s)
        hand = np.flatnonzero(hand_vertices(ref))[::PLACEMENT_STRIDE]
        hand_binding = skinning.subset(ref.binding, hand)
        for lv in levels:
            try:
                lms = start_landmarks(ref, found, props_s, lv)
                score = _placement_score(ref, index, lms, hand, hand_binding)
            except (ValueError, np.linalg.LinAlgError):     # a degenerate placement: not a start
                continue
            placed.setdefault(s, []).append(_Start(score, s, lms, terms))
    ranked = {s: sorted(starts, key=lambda st: st.score) for s, starts in placed.items()}
    return (found, [replace(ranked[s][0], others=tuple(ranked[s][1:])) for s in sides if s in ranked], shape_side,
            sure)


def _landmark_starts(index, landmarks, sides):
    """The starts from given landmarks: one per side, scored by its placement."""
    from .anatomy.reference import reference
    from .registration.articulated import hand_vertices

    out = []
    for s in sides:
        ref = reference(s)
        hand = np.flatnonzero(hand_vertices(ref))[::PLACEMENT_STRIDE]
        try:
            score = _placement_score(ref, index, landmarks, hand, skinning.subset(ref.binding, hand))
        except (ValueError, np.linalg.LinAlgError):
            continue
        out.append(_Start(score, s, dict(landmarks), None))
    return sorted(out, key=lambda st: st.score)


def fit_skeleton(vertices, faces, landmarks=None, side="auto", log=None) -> SkeletonFit:
    """The reference's skeleton fitted into a hand mesh (millimetres; the articulated fit, its rest the mesh's
    pose), without weights: what :func:`rig_mesh` and ``measure`` start from. Without ``landmarks`` the
    start comes from the geometry (module docstring); ``side`` "auto" fits the side the shape shows (both
    when it cannot tell, the better fit kept)."""
    from .anatomy.reference import reference
    from .registration.articulated import DIGIT_STARTS
    from .registration.correspond import ScanIndex
    from .registration.fit import SIDE_PROBE_RATIO, palm_probe

    t0 = time.perf_counter()
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    keep, fk = largest_component(v, f)
    skin_v = v[keep]
    if len(skin_v) < 100 or len(fk) < 100:
        raise MeshError(f"the mesh's largest part has only {len(skin_v)} vertices and {len(fk)} triangles: too "
                        f"little to fit a hand to")
    index = ScanIndex.build(skin_v, fk)
    found = None
    if landmarks:
        starts = _landmark_starts(index, landmarks, ("right", "left") if side == "auto" else (side,))
        digit_starts, shape = DIGIT_STARTS, {}
    else:
        found, starts, shape_side, sure = _geometry_starts(skin_v, fk, index, None if side == "auto" else (side,),
                                                           log)
        digit_starts, shape = GEOMETRY_DIGIT_STARTS, {"side_from_shape": shape_side, "side_sureness": round(sure, 3)}
    if not starts:
        raise MeshError("no placement of the reference hand fits the mesh: is it a hand? (or give landmarks)")
    if not landmarks and len(starts) > 1:
        # a flat hand: the side whose palm, after a short fit, lies clearly nearer; else both are fitted
        palms = [palm_probe(reference(st.side), index, st.landmarks, fk).median_mm for st in starts]
        shape["palm_probe_mm"] = dict(zip((st.side for st in starts), np.round(palms, 2).tolist()))
        if log:
            log("the palm after a short fit: " + ", ".join(f"{st.side} {p:.1f} mm" for st, p in zip(starts, palms)))
        k = int(np.argmin(palms))
        if palms[k] <= SIDE_PROBE_RATIO * palms[1 - k]:
            starts = [starts[k]]
    # with both sides to try, each gets the quicker fit (one start per digit); the winner a full one
    quick = len(starts) > 1 and digit_starts > 1
    best = None
    for st in starts:
        ref = reference(st.side)
        res = _articulated_fit(ref, index, fk, st, 1 if quick else digit_starts)
        if log:
            log(f"{st.side} hand: {100 * res.match:.0f}% of the fitted hand within 3 mm of the mesh")
        if best is None or res.match > best[1].match:
            best = (st, res)
    st, res = best
    if quick:
        res = _articulated_fit(res.ref, index, fk, st, digit_starts)
    res, levels_fitted = _fitted_again(index, fk, st, res, digit_starts, log)
    if landmarks and res.match < MIN_MATCH:
        raise MeshError(f"the mesh does not fit a right or a left hand (at best {100 * res.match:.0f}% of the "
                        f"fitted hand lies within 3 mm of it): check that it is a hand, and the landmarks")
    skel = rest_skeleton(res.ref.skeleton, res.pose)
    if found is not None:
        shape["wrist_levels_fitted"] = levels_fitted
    report = {**res.report, "side": st.side, **shape, "hand_match_fraction": res.match,
              "landmarks_from": "file" if landmarks else "geometry",
              "joints_outside_skin": joints_outside_skin(skel, *hand_features.closed_skin(skin_v, fk))}
    if found is not None:
        report["wrist_end"] = found.end
        report["distal_bones_off_their_digit"] = distal_bones_off(skel, found)
    report["fit_warnings"] = fit_warnings(report)
    report["seconds"] = round(time.perf_counter() - t0, 3)
    for w in report["fit_warnings"]:
        if log:
            log(f"warning: {w}")
    return SkeletonFit(skeleton=skel, landmarks=res.landmarks, side=st.side, report=report)


def distal_bones_off(skel: Skeleton, found: hand_features.Digits) -> list:
    """The distal phalanges whose tail (the fingertip's end of the bone) is nearer another digit's skin than
    its own's (:func:`.hand_features.digit_regions`): a fingertip bone in the wrong finger."""
    from scipy.spatial import cKDTree

    region = hand_features.digit_regions(found)
    on = np.flatnonzero(region > 0)
    tree = cKDTree(found.surface.vertices[on])
    off = []
    for d in naming.DIGITS:
        b = skel.bone(naming.distal(d))
        if region[on[tree.query(skel.tails[b])[1]]] != d:
            off.append(skel.names[b])
    return off


def fit_warnings(report: dict) -> list:
    """What a rig report's fit quality says is wrong, as sentences a user can act on (empty: a good fit)."""
    out = []
    if report["hand_match_fraction"] < MIN_MATCH:
        out.append(f"only {100 * report['hand_match_fraction']:.0f}% of the fitted hand lies within 3 mm of the mesh "
                   f"(a good fit: {100 * MIN_MATCH:.0f}% or more): check the rig, or give landmarks")
    outside = report.get("joints_outside_skin")
    if outside:
        out.append(f"{len(outside)} joint centres lie outside the skin: the fit is poor there "
                   f"({', '.join(outside[:6])}{', ...' if len(outside) > 6 else ''}); check it, or give landmarks")
    if report.get("distal_bones_off_their_digit"):
        out.append(f"fingertip bones outside their own digit: {', '.join(report['distal_bones_off_their_digit'])}")
    return out


def _placement_score(ref, index, landmarks, hand, hand_binding) -> float:
    """Median distance (mm) of the reference's hand vertices ``hand`` (bound by ``hand_binding``), placed by the
    landmarks alone, to the mesh's surface."""
    from .registration.init import initial_pose

    pose, groups = initial_pose(ref, landmarks, index.vertices, index.normals)
    st = kinematics.forward(ref.skeleton, pose.with_(scales=kinematics.bone_scales(ref.skeleton, groups)))
    posed = skinning.pose_vertices(st, hand_binding, ref.skin_vertices[hand])
    _, d, _, _ = index.query.closest(posed)
    return float(np.median(d))
