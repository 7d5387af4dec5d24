"""Hierarchical Levenberg-Marquardt fit of the articulated reference to a scan (paper 1 sec. 2.2, table 1).

The parameters are split into groups (hand, arm, rigid, scaling, thumb, each finger) optimised in the
order hand, arm, rigid, scaling, rigid, hand, arm, then each digit on its own; within a group the levels
are optimised cumulatively (A, then A-B, then A-B-C). Each level minimises eq. 7 over the vertices of its
relevant bones: point-to-plane distances (point-to-point for pronation) to normal-compatible closest scan
points (72 degrees; 37 for scaling and arm), correspondences refreshed between LM runs. Joint angles are
optimised through the dummy variables of :func:`..kinematics.from_dummy`, so they never leave their
ranges; scale factors through bounded logarithms. The LM is scipy's (MINPACK); the Jacobian is analytic for
the joint angles (a DOF turns its subtree about its world axis through its joint centre,
:func:`..kinematics.dof_world_axes`) and by forward differences for the few scale and rigid parameters.

Beyond the paper, measured on synthetic scans in random poses (``make eval``; the paper's scans were
near the rest pose), each term named where it is defined:

- eq. 7 is made two-sided: scan points also pull on their nearest model vertices
  (:func:`.correspond.reverse_match`), so a finger cannot lie straight on part of its bent scan;
- the initialisation landmarks (but the elbow pit, :data:`NOT_IN_ENERGY`) stay in the energy as soft
  point-to-point terms (:data:`LANDMARK_WEIGHT`), each only in the levels of its own bone;
- scale factors have a prior (:data:`PRIOR_MM`, :func:`scale_prior_sd`);
- coarse searches of the main angles before the wrist, arm and digit groups (:func:`_coarse_search`),
  scored both ways for the wrist, arm and digits; the wrist's candidates put its angles in the hand's or
  in the forearm's DOFs (:data:`WRIST_SHARES`); the arm's take the forearm length that puts the elbow pit
  on its landmark (:func:`_arm_length_from_pit`); the digits' searches fit several distinct candidates and
  keep the best (:data:`DIGIT_STARTS`, :data:`AGAIN_DIGIT_STARTS`);
- a second pass: placement, global scale, wrist, the digits' main angles and every scale factor over the
  whole posed hand, then the widths, the arm (with a local search of its length and elbow angle,
  :data:`ARM_LENGTH_STEP`) and the digits again (:func:`hierarchy`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from .. import geometry, kinematics, naming, skinning
from ..anatomy.reference import Reference
from ..rotations import matrix_to_rotvec, rotvec_to_matrix
from .correspond import ScanIndex, match, reverse_match
from .init import ARM_LENGTH_RANGE

MAX_VERTICES_PER_LEVEL = 2500
# The coarse searches score each candidate on fewer points: at most SCORE_VERTICES of the group's vertices
# and SCORE_SCAN_POINTS scan points around them (a coarse grid needs the score's shape, not its last decimal).
SCORE_VERTICES = 1000
SCORE_SCAN_POINTS = 2000
# The digits' first searches keep this many of their best grid candidates (each differing from the others
# by DISTINCT_START in some searched angle), fit each and keep the fit that scores best: a finger's grid
# score before its LM cannot always tell the right basin from a neighbouring one.
DIGIT_STARTS = 3
DISTINCT_START = np.radians(20.0)
# The second pass's digit searches fit this many distinct candidates too (the current pose among them when
# it scores best): in the first pass a finger is searched while its neighbours are still straight, and a
# straight neighbour explains its own straight scan well enough that it may settle on the next, flexed
# finger; by the second pass its true pose scores better, but only after its LM (a straight index finger
# found flexed 47 / 60 / 54 degrees on the flexed middle finger's scan, 15.4 -> 8.1 mm landmark error; 12
# poses drawn over the full ranges 3.80 -> 3.15 mm).
AGAIN_DIGIT_STARTS = 2
# The second pass searches the forearm's length and the elbow angle on a local grid, ARM_LENGTH_STEP
# (relative) and ELBOW_STEP apart: along the forearm's tube the length and the elbow angle trade off, and the
# closest-point energy holds both where the fit starts (the length the elbow pit landmark's, about 1% off
# from its noise). The search's score has a clear minimum at the true pose (from the truth, 2.80 against
# 3.11 and 3.22 at 1% shorter and longer, each with its elbow refitted).
ARM_LENGTH_STEP = 0.01
ELBOW_STEP = np.radians(3.0)
# The second pass's arm search fits this many distinct candidates, as the digits' first: with the elbow
# nearly straight the forearm's twist shows only in the upper arm's direction, and a candidate 22 degrees off
# in pronation scored best before its LM and worse after (pose leakage 2.34% -> 0.92% on one person's scans).
ARM_STARTS = 3
# The wrist's flexion and deviation are each split between the hand's DOFs and the forearm's (paper 1's
# radiocarpal and midcarpal joints; the synthetic scans split them at random, ``synth.WRIST_SPLIT``). The
# two do not commute: after a flexion, a deviation before it and one after it turn the hand about different
# axes, so the wrist's search tries the whole angle in the hand's DOFs and in the forearm's (a wrist flexed
# 63 and deviated 29 degrees, split 30 / 33 and 6 / 23, was found at 55 / -15 in the hand's alone, 34
# degrees off; with both shares tried, at 60 / 30 in the forearm's).
WRIST_SHARES = (1.0, 0.0)
RIGID_PARAMETERS = {"": 0, "roll": 1, "full": 6, "similarity": 7}
SCALE_RANGE = (np.log(0.6), np.log(1.6))   # scale factors stay within 0.6 - 1.6 (dummy variables too)


@dataclass(frozen=True)
class Level:
    dofs: tuple = ()             # (bone, dof label)
    scales: tuple = ()           # scaling-group names
    rigid: str = ""              # "", "full" (translation + rotation), "similarity" (and global scale)
    #                              or "roll" (about the root's y axis)
    bones: tuple = ()            # relevant bones (base names); () = every vertex
    max_angle: float = 72.0
    point_to_point: bool = False


@dataclass
class Group:
    name: str
    levels: list = field(default_factory=list)
    search: bool = False         # coarse search of the group's main angles before its levels (_candidates)
    starts: int = 1              # the search's best candidates each fitted; the best fit (by its score) kept
    rescale: tuple = ()          # (scaling group, (bone, dof), step, angle step, steps): a local grid over
    #                              the factor and the angle after the fit (:func:`_trade_off_search`)


def hierarchy(digit_starts=DIGIT_STARTS) -> list[Group]:
    """Paper 1 table 1 for this skeleton, in the optimisation order of sec. 2.2 (and the second pass);
    ``digit_starts`` candidates are fitted in each digit's first search."""
    pp = lambda ds: tuple(naming.proximal(d) for d in ds)  # noqa: E731
    mc = lambda ds: tuple(naming.metacarpal(d) for d in ds)  # noqa: E731
    palm_bones = mc((2, 3, 4, 5)) + pp((2, 3, 4, 5))
    wrist = (("metacarpal3", "flexion"), ("metacarpal3", "ulnar_deviation"))
    mcps = tuple((p, dof) for p in pp((2, 3, 4, 5)) for dof in ("flexion", "ulnar_deviation"))
    hand = Group("hand", [Level(dofs=wrist, bones=palm_bones), Level(dofs=mcps, bones=pp((2, 3, 4, 5))),
                          Level(rigid="roll", bones=palm_bones)])
    arm = Group("arm", [Level(dofs=(("radius", "flexion"), ("radius", "ulnar_deviation")), bones=("ulna", "radius"),
                              max_angle=37.0),
                        Level(dofs=(("ulna", "pronation"),), bones=("humerus", "ulna"), max_angle=37.0,
                              point_to_point=True),
                        # with the elbow in the scan its shape also fixes the forearm's length (beyond the
                        # paper, whose scans lacked the elbow: it set the length from the elbow pit only)
                        Level(dofs=(("humerus", "elbow_flexion"),), scales=("forearm:par",), bones=("humerus",),
                              max_angle=37.0)])
    # table 1's "Root, M5": the palm and the forearm, translation and rotation only, as in the paper. (With
    # the global scale riding along, the forearm's girth set it: from the true pose with every factor at 1,
    # two slender subjects' scales came out 5.4% and 13.4% low, 6.1% and 14.2% with the forearm alone,
    # 3.2% and 2.2% with the palm alone; the whole hand's level in the second pass fits it instead.)
    rigid = Group("rigid", [Level(rigid="full", bones=mc((1, 2, 3, 4, 5)) + ("radius", "ulna"))])
    scal = ("forearm:perp", "upper_arm:perp", "palm:perp") + tuple(f"digit{d}:perp" for d in naming.DIGITS)
    scaling = Group("scaling", [Level(scales=scal, bones=("ulna", "radius", "humerus") + palm_bones, max_angle=37.0)])
    thumb = Group("thumb", [
        Level(dofs=(("metacarpal1", "flexion"), ("metacarpal1", "ulnar_deviation"), ("proximal1", "flexion")),
              bones=("proximal1", "distal1")),
        Level(dofs=(("distal1", "flexion"),), bones=("proximal1", "distal1")),
        Level(dofs=(("metacarpal1", "axial_rotation"),),
              scales=("metacarpal1:par", "digit1:par", "digit1:perp", "proximal1:par", "distal1:par"),
              bones=("metacarpal1", "proximal1", "distal1")),
    ])
    fingers = []
    for d in (2, 3, 4, 5):
        cmc = tuple((naming.metacarpal(d), dof) for dof in ("flexion", "ulnar_deviation")) if d in (4, 5) else ()
        joints = ((naming.proximal(d), "flexion"), (naming.proximal(d), "ulnar_deviation"),
                  (naming.middle(d), "flexion"), (naming.distal(d), "flexion"))
        bones = naming.phalanges(d)
        fingers.append(Group(f"finger{d}", [
            Level(dofs=cmc + joints, bones=bones),
            Level(dofs=((naming.proximal(d), "axial_rotation"),),
                  scales=(f"metacarpal{d}:par", f"digit{d}:par", f"digit{d}:perp")
                  + tuple(f"{p}:par" for p in naming.phalanges(d)), bones=(naming.metacarpal(d),) + bones),
        ]))
    # Beyond the paper, a second pass: the placement, global scale and wrist again, now over the whole hand
    # with the digits posed, together with every scale factor under its prior (in the first pass the palm
    # alone cannot tell its length, so the digits' length factors took up whatever the landmark scale
    # missed, and with the others held the global scale could not move: a flexed middle finger leaves the
    # initial scale to the wrist width, 17% off for a thin wrist); the widths again; then the arm (its first
    # search ran with the first scale, up to 7% off, and chose the elbow angle for the wrong forearm; now
    # with several starts and a search of its length, :data:`ARM_STARTS`, :data:`ARM_LENGTH_STEP`) and
    # every digit again.
    # The digits' main angles move with it (held, a digit posed for the first pass's scale holds the scale
    # there: 20 scans 1.36 -> 1.15 mm landmark error; poses over 90% of the ranges, 12 scans, 2.64 -> 1.46).
    bends = tuple((b, "flexion") for d in (2, 3, 4, 5) for b in naming.phalanges(d)) + tuple(
        (naming.proximal(d), "ulnar_deviation") for d in (2, 3, 4, 5)) + thumb.levels[0].dofs + thumb.levels[1].dofs
    whole = Group("whole", [Level(dofs=wrist + bends, rigid="similarity", bones=mc(naming.DIGITS) + tuple(
        b for d in naming.DIGITS for b in naming.phalanges(d)) + ("radius", "ulna", "humerus"),
        scales=tuple(f"{p}:par" for d in naming.DIGITS for p in (naming.metacarpal(d), f"digit{d}"))
        + scal + ("forearm:par",))])
    first = [replace(hand, search=True), replace(arm, search=True), rigid, scaling, rigid, hand, arm]
    digits = [replace(g, search=True, starts=digit_starts) for g in [thumb] + fingers]
    arm_again = replace(arm, search=True, starts=ARM_STARTS,
                        rescale=("forearm:par", ("humerus", "elbow_flexion"), ARM_LENGTH_STEP, ELBOW_STEP, 4))
    again = [arm_again] + [replace(g, search=True, starts=AGAIN_DIGIT_STARTS) for g in [thumb] + fingers]
    return first + digits + [whole, scaling] + again


@dataclass
class State:
    """The fit's current parameters."""

    angles: np.ndarray
    groups: dict
    rotation: np.ndarray      # root rotation matrix
    translation: np.ndarray
    global_scale: float

    def pose(self, skel) -> kinematics.Pose:
        return kinematics.Pose(angles=self.angles, root_rotation=matrix_to_rotvec(self.rotation),
                               root_translation=self.translation, scales=kinematics.bone_scales(skel, self.groups),
                               global_scale=self.global_scale)


def hand_vertices(ref: Reference) -> np.ndarray:
    """``(n,)`` bool: skin vertices of the hand, not the arm (their dominant bone is not in the Arm collection)."""
    arm = [b for b, base in enumerate(ref.skeleton.base_names) if naming.collection_of(base) == "Arm"]
    return ~np.isin(ref.dominant_bones(), arm)


class LevelProblem:
    """One level: parameter packing and residuals for fixed correspondences."""

    def __init__(self, ref, state: State, level: Level, dof_idx):
        self.ref, self.skel, self.level = ref, ref.skeleton, level
        self.state = state
        self.dof_idx = np.asarray(dof_idx, int)
        self.lo, self.hi = self.skel.dof_min[self.dof_idx], self.skel.dof_max[self.dof_idx]
        self.n_rigid = RIGID_PARAMETERS[level.rigid]

    def x0(self):
        u = kinematics.to_dummy(self.state.angles[self.dof_idx], self.lo, self.hi, margin=1e-3)
        ls = kinematics.to_dummy(np.log([self.state.groups.get(g, 1.0) for g in self.level.scales]), *SCALE_RANGE,
                                 margin=1e-3)
        rigid = np.zeros(self.n_rigid)
        if self.level.rigid == "similarity":
            rigid[6] = kinematics.to_dummy(0.0, *SCALE_RANGE)
        return np.concatenate([u, ls, rigid])

    def apply(self, x) -> State:
        nd, ns = len(self.dof_idx), len(self.level.scales)
        angles = self.state.angles.copy()
        angles[self.dof_idx] = kinematics.from_dummy(x[:nd], self.lo, self.hi)
        groups = dict(self.state.groups)
        for g, v in zip(self.level.scales, x[nd:nd + ns]):
            groups[g] = float(np.exp(kinematics.from_dummy(v, *SCALE_RANGE)))
        R, t = self.state.rotation, self.state.translation
        r = x[nd + ns:]
        if self.level.rigid == "roll":
            y_axis = R @ self.skel.frames[0][1]
            R = rotvec_to_matrix(y_axis * r[0]) @ R
        g = self.state.global_scale
        if self.level.rigid in ("full", "similarity"):
            t = t + r[:3]
            R = rotvec_to_matrix(r[3:6]) @ R
        if self.level.rigid == "similarity":
            g = g * float(np.exp(kinematics.from_dummy(r[6], *SCALE_RANGE)))
        return State(angles, groups, R, t, g)


TRUNCATE_MM = 12.0
# The landmarks given for the initialisation also hold the fit where the surface cannot: along the forearm
# and palm, a tube, the wrist's level is ambiguous, and so are the palm's length and the global scale.
# Each landmark's offset counts as LANDMARK_WEIGHT**2 surface distances (of the same size) per axis; the
# landmarks carry about 2 mm of annotation noise, so they steer, the surface decides the details.
LANDMARK_WEIGHT = 5.0
# Except the elbow pit: it lies in the crease, where a flexed elbow's skin folds, and as a term it pulled the
# fit's upper arm 13% too thin in a scan flexed 109 degrees (pose leakage 1.16% with it, 0.80% without, on
# `make eval-model`'s scans; landmark errors on 20 others unchanged). It sets the arm's length in the arm's
# searches instead (:func:`_arm_length_from_pit`).
NOT_IN_ENERGY = ("elbow_pit",)
# Scale factors are kept near the reference's proportions by a prior (a MAP fit): without it the
# per-phalanx lengths trade off against the joint angles and run to their bounds. Standard deviations
# (modelling choices, about twice the synthetic population's, ``synth.VARIATION``): a deviation of one
# standard deviation costs as much as moving every matched point PRIOR_MM.
PRIOR_MM = 0.25


def scale_prior_sd(group: str) -> float:
    """Prior standard deviation of a scaling group's factor (relative)."""
    if group.endswith(":perp") or group.startswith("forearm"):
        return 0.10
    part = group.split(":")[0]
    return 0.05 if part.rstrip("0123456789") in ("proximal", "middle", "distal") else 0.06


def _candidates(skel, group_name):
    """Coarse grids of joint angles tried before a group's LM: (dof indices, list of value vectors)."""
    deg = np.radians
    if group_name == "hand":
        # the wrist's angles (flexion, deviation) each in the hand's DOFs or the forearm's (WRIST_SHARES), the
        # forearm held in place by :func:`_keep_forearm`
        dofs = [skel.dof("metacarpal3", "flexion"), skel.dof("metacarpal3", "ulnar_deviation"),
                skel.dof("radius", "flexion"), skel.dof("radius", "ulnar_deviation")]
        return dofs, [np.array([deg(a) * s, deg(b) * s, deg(a) * (1 - s), deg(b) * (1 - s)])
                      for s in WRIST_SHARES for a in range(-60, 61, 15) for b in (-15, 0, 15, 30)]
    if group_name == "arm":
        dofs = [skel.dof("ulna", "pronation"), skel.dof("humerus", "elbow_flexion")]
        return dofs, [np.array([deg(a), deg(b)]) for a in range(-75, 71, 15) for b in range(0, 141, 20)]
    if group_name == "thumb":
        dofs = [skel.dof("metacarpal1", "flexion"), skel.dof("metacarpal1", "ulnar_deviation"),
                skel.dof("proximal1", "flexion"), skel.dof("distal1", "flexion")]
        return dofs, [np.array([deg(a), deg(b), deg(c * 50), deg(c * 65)])
                      for a in (-45, -25, -5, 10) for b in (-40, -25, -10, 5) for c in (0.0, 0.35, 0.7, 1.0)]
    if group_name.startswith("finger"):
        d = int(group_name[-1])
        dofs = [skel.dof(naming.proximal(d), "flexion"), skel.dof(naming.proximal(d), "ulnar_deviation"),
                skel.dof(naming.middle(d), "flexion"), skel.dof(naming.distal(d), "flexion")]
        out = []
        for mcp in (-20, 0, 20, 40, 60, 80):
            for pip in (0, 25, 50, 75, 100):
                for ab in (-12, 0, 12):
                    out.append(np.array([deg(mcp), deg(ab), deg(pip), deg(pip * 2 / 3)]))
        return dofs, out
    return [], []


def _scorer(ref, skel, binding, dom, index, state, group):
    """The coarse searches' score of a state (lower is better): the truncated model-to-scan distance of the
    group's vertices; for the hand (the wrist's search), the digits and the arm also the scan-to-model
    distance of the scan points around them, to the candidate or to the rest of the model (as posed in
    ``state``), so that a finger cannot hide on its neighbour's surface and leave its own uncovered, nor the
    upper arm fold onto the forearm, nor the palm, its fingers still straight, lie along a flexed finger (a
    wrist flexed 18 and deviated 20 degrees was found at 20 and -10, 12 mm landmark error; 2.9 mm scored
    both ways)."""
    from scipy.spatial import cKDTree

    bones = tuple(dict.fromkeys(b for lv in group.levels for b in lv.bones))
    idx = _relevant_vertices(ref, skel, dom, bones, SCORE_VERTICES)
    sub = skinning.subset(binding, idx)
    rest = ref.skin_vertices[idx]
    symmetric = _is_digit(group) or group.name in ("arm", "hand")
    if symmetric:
        full = skinning.pose_vertices(kinematics.forward(skel, state.pose(skel)), binding, ref.skin_vertices)
        others = np.ones(len(full), bool)
        others[np.isin(dom, [skel.bone(b) for b in bones])] = False
        base = full[~others].mean(axis=0)
        reach = np.linalg.norm(full[~others] - base, axis=1).max() * 2.2
        sample = index.vertices[index.sample]            # the scan's even subset is dense enough to score
        near = sample[np.linalg.norm(sample - base, axis=1) < reach]
        near = near[np.linspace(0, len(near) - 1, min(len(near), SCORE_SCAN_POINTS)).astype(int)]
        d_rest = np.minimum(cKDTree(full[others]).query(near, k=1)[0], TRUNCATE_MM)

    def score(st):
        v = skinning.pose_vertices(kinematics.forward(skel, st.pose(skel)), sub, rest)
        d, _ = index.tree.query(v, k=1, distance_upper_bound=TRUNCATE_MM)
        e = float(np.minimum(d, TRUNCATE_MM).mean())
        if symmetric and len(near):
            d_own = cKDTree(v).query(near, k=1, distance_upper_bound=TRUNCATE_MM)[0]
            e += float(np.minimum(np.minimum(d_own, TRUNCATE_MM), d_rest).mean())
        return e

    return score


def _is_digit(group):
    return group.name == "thumb" or group.name.startswith("finger")


def _coarse_search(skel, state, group, score, has_elbow=True, keep=1, adjust=None):
    """Try a coarse grid of the group's main angles, scored by ``score`` (:func:`_scorer`); returns the
    ``keep`` best states, best first (the starting state among them when it scores well). ``adjust`` maps
    each trial state to the one scored (the arm's length for its elbow angle, :func:`_arm_length_from_pit`)."""
    dofs, cands = _candidates(skel, group.name)
    if group.name == "arm" and not has_elbow:     # pronation only: the elbow is not in the scan
        dofs, cands = dofs[:1], sorted({float(c[0]) for c in cands})
        cands = [np.array([c]) for c in cands]
    if not cands:
        return [state]
    digit = _is_digit(group)
    adjust = adjust or (lambda st: st)

    def search(start, dofs, cands):
        scored = [(score(start), -1, start)]
        for k, values in enumerate(cands):
            angles = start.angles.copy()
            angles[dofs] = np.clip(values, skel.dof_min[dofs], skel.dof_max[dofs])
            trial = adjust(State(angles, start.groups, start.rotation, start.translation, start.global_scale))
            scored.append((score(trial), k, trial))
        scored.sort(key=lambda t: (t[0], t[1]))
        return [st for _, _, st in scored]

    best = []
    for st in search(state, dofs, cands):     # the best, then the next best that differ from those taken
        if all(np.abs(st.angles[dofs] - b.angles[dofs]).max() >= DISTINCT_START for b in best):
            best.append(st)
        if len(best) == keep:
            break
    if digit:
        # the coupled grid ties the distal joint to its neighbour; real poses need not: refine it alone
        dip = [np.array([np.radians(a)]) for a in range(-10, 91, 10)]
        best = [search(b, [dofs[-1]], dip)[0] for b in best]
    return best


def _keep_forearm(skel, state):
    """A coarse search's ``adjust`` for the wrist: turns the root (about the wrist) so that the forearm keeps
    its orientation in ``state`` whatever the trial's forearm angles (placed by the initialisation along the
    scan's forearm, it must stay there while the search moves the wrist's angles into the forearm's DOFs)."""
    r = skel.bone("radius")
    target = kinematics.forward(skel, state.pose(skel)).frames[r]

    def adjust(st):
        frame = kinematics.forward(skel, st.pose(skel)).frames[r]
        return replace(st, rotation=target @ frame.T @ st.rotation)

    return adjust


def _arm_length_from_pit(ref, pit_point):
    """A coarse search's ``adjust`` for the arm: the forearm length factor that puts the reference's elbow
    pit nearest the given one, for the trial's elbow angle. The initialisation sets that length with the
    arm straight; in a flexed elbow the pit sinks into the crease, toward the wrist (12% at 110 degrees),
    and a forearm that short could not score its true pose well."""
    skel = ref.skeleton
    pit = [ref.landmark_vertices["elbow_pit"]]
    sub, rest = skinning.subset(ref.binding, pit), ref.skin_vertices[pit]
    target = np.asarray(pit_point, float)

    def with_length(st, factor):
        trial = replace(st, groups=dict(st.groups, **{"forearm:par": float(factor)}))
        return trial, skinning.pose_vertices(kinematics.forward(skel, trial.pose(skel)), sub, rest)[0]

    def adjust(st):
        f0 = st.groups.get("forearm:par", 1.0)
        _, p0 = with_length(st, f0)
        _, p1 = with_length(st, 1.05 * f0)
        dp = (p1 - p0) / (0.05 * f0)          # the pit moves linearly with the forearm's length
        factor = f0 + float(dp @ (target - p0)) / max(float(dp @ dp), 1e-9)
        return with_length(st, np.clip(factor, *ARM_LENGTH_RANGE))[0]

    return adjust


def without_elbow(groups):
    """The hierarchy for a scan without the elbow: the upper arm is not seen, so the elbow angle is not
    fitted and the humerus is no relevant bone."""
    out = []
    for g in groups:
        levels = []
        for lv in g.levels:
            if any(b == "humerus" and dof == "elbow_flexion" for b, dof in lv.dofs):
                continue
            levels.append(replace(lv, scales=tuple(x for x in lv.scales if x not in ("upper_arm:perp", "forearm:par")),
                                  bones=tuple(b for b in lv.bones if b != "humerus") or ("ulna",)))
        out.append(replace(g, levels=levels))
    return out


def fit_articulated(ref: Reference, index: ScanIndex, state: State, outer_iterations=3, max_nfev=40,
                    log=None, has_elbow=True, landmarks=None, digit_starts=DIGIT_STARTS,
                    groups_run=None) -> tuple[State, list]:
    """Run the whole hierarchy (or its first ``groups_run`` groups); returns the final state and a per-level
    report. ``landmarks`` (name -> scan point) add a soft point-to-point term for each named reference
    landmark (see :data:`LANDMARK_WEIGHT`; the elbow pit only sets the arm's length in its searches)."""
    skel = ref.skeleton
    names = [n for n in (landmarks or {}) if n in ref.landmark_vertices]
    terms = [n for n in names if n not in NOT_IN_ENERGY]
    marks = (np.array([ref.landmark_vertices[n] for n in terms], int),
             np.array([landmarks[n] for n in terms], float).reshape(-1, 3))
    binding = ref.binding
    dom = ref.dominant_bones()
    report = []
    groups = hierarchy(digit_starts)
    if not has_elbow:
        groups = without_elbow(groups)
    for group in groups[:groups_run]:
        starts = [state]
        score = None
        if group.search:
            score = _scorer(ref, skel, binding, dom, index, state, group)
            adjust = None
            if group.name == "arm" and has_elbow and "elbow_pit" in names:
                adjust = _arm_length_from_pit(ref, landmarks["elbow_pit"])
            elif group.name == "hand":
                adjust = _keep_forearm(skel, state)
            starts = _coarse_search(skel, state, group, score, has_elbow, keep=group.starts, adjust=adjust)

        def fit(st, levels):
            return _fit_group(ref, skel, binding, dom, index, st, group, outer_iterations, max_nfev, marks, levels)

        every = range(1, len(group.levels) + 1)
        # (choosing among several starts after their first level only, to save time, chose worse: 1.43 against
        # 1.36 mm on 20 scans; a start's length factors, fitted in the last level, decide its score)
        tried = [fit(st, every) for st in starts]
        state, rep = tried[int(np.argmin([score(st) for st, _ in tried]))] if len(tried) > 1 else tried[0]
        if group.rescale and any(group.rescale[0] in lv.scales for lv in group.levels):
            state, rep = _trade_off_search(skel, state, rep, group.rescale, score, lambda st: fit(st, every[-1:]))
        for info in rep:
            report.append(info)
            if log:
                log(info)
    return state, report


def _trade_off_search(skel, state, rep, rescale, score, refit):
    """A local grid over a scale factor and the angle it trades off with, where the LM cannot slide (see
    :data:`ARM_LENGTH_STEP`): the factor times 1 + k step and the angle plus l angle_step (|k|, |l| <= steps)
    are scored without refitting, the best is refitted (the group's last level) and kept if it then scores
    better than ``state``; returns (state, report)."""
    name, (bone, dof), step, angle_step, steps = rescale
    k_dof = skel.dof(bone, dof)
    value = state.groups.get(name, 1.0)

    def moved(k, m):
        angles = state.angles.copy()
        angles[k_dof] = np.clip(angles[k_dof] + m * angle_step, skel.dof_min[k_dof], skel.dof_max[k_dof])
        return replace(state, angles=angles, groups=dict(state.groups, **{name: value * (1 + k * step)}))

    offsets = range(-steps, steps + 1)
    scores = {(k, m): score(moved(k, m)) for k in offsets for m in offsets}
    k, m = min(scores, key=scores.get)
    if (k, m) == (0, 0):
        return state, rep
    st, last = refit(moved(k, m))
    return (st, rep[:-1] + last) if score(st) < scores[0, 0] else (state, rep)


def _fit_group(ref, skel, binding, dom, index, state, group, outer_iterations, max_nfev, marks, levels):
    """A group's levels, cumulatively (A, A-B, A-B-C); ``levels``: which of those (1 = A, 2 = A-B, ...)."""
    report = []
    for k in levels:
        upto = group.levels[:k]
        merged = Level(
            dofs=tuple(d for lv in upto for d in lv.dofs), scales=tuple(s for lv in upto for s in lv.scales),
            rigid=next((lv.rigid for lv in reversed(upto) if lv.rigid), ""),
            bones=tuple(dict.fromkeys(b for lv in upto for b in lv.bones)),
            max_angle=min(lv.max_angle for lv in upto),
            point_to_point=any(lv.point_to_point for lv in upto))
        t0 = time.perf_counter()
        state, info = _fit_level(ref, skel, binding, dom, index, state, merged, outer_iterations, max_nfev, marks)
        info.update(group=group.name, level="ABC"[:k], seconds=round(time.perf_counter() - t0, 3))
        report.append(info)
    return state, report


def _relevant_vertices(ref, skel, dom, bones, most=MAX_VERTICES_PER_LEVEL):
    """The reference vertices dominated by ``bones`` (every vertex for none), at most ``most`` of them,
    evenly spread over the vertex order."""
    if not bones:
        idx = np.arange(len(ref.skin_vertices))
    else:
        ids = [skel.bone(b) for b in bones]
        idx = np.flatnonzero(np.isin(dom, ids))
    if len(idx) > most:
        idx = idx[np.linspace(0, len(idx) - 1, most).astype(int)]
    return idx


def _fit_level(ref, skel, binding, dom, index, state, level, outer_iterations, max_nfev, marks=None):
    dof_idx = [skel.dof(b, lab) for b, lab in level.dofs]
    below = kinematics.descendants(skel)
    idx = _relevant_vertices(ref, skel, dom, level.bones)
    rows_of = -np.ones(len(ref.skin_vertices), int)
    rows_of[idx] = np.arange(len(idx))
    mark_ids, mark_pts = marks if marks is not None else (np.zeros(0, int), np.zeros((0, 3)))
    # a landmark counts where its own bone is relevant: a fingertip landmark must not pull on the palm
    # (through the wrist, or the global scale) while its finger has not been posed yet
    if level.bones:
        on = np.isin(dom[mark_ids], [skel.bone(b) for b in level.bones])
        mark_ids, mark_pts = mark_ids[on], mark_pts[on]
    mark_rows = len(idx) + np.arange(len(mark_ids))      # the landmark vertices follow the level's vertices
    sub = skinning.subset(binding, np.concatenate([idx, mark_ids]))
    rest = ref.skin_vertices[np.concatenate([idx, mark_ids])]
    faces = ref.skin_faces
    nfev = 0
    cost = np.nan
    n_matches = 0
    for _ in range(outer_iterations):
        full = skinning.pose_vertices(kinematics.forward(skel, state.pose(skel)), binding, ref.skin_vertices)
        full_normals = geometry.vertex_normals(full, faces)
        normals = full_normals[idx]
        pts = full[idx]
        rows, tgt, tn = match(index, pts, normals, level.max_angle, max_dist=30.0)
        if len(rows) < 10:
            break
        # two-sided eq. 7: the scan points nearest to this level's vertices pull on them too
        r2, t2, n2 = reverse_match(index, full, full_normals, rows_of, level.max_angle, max_dist=30.0)
        rows, tgt, tn = np.concatenate([rows, r2]), np.concatenate([tgt, t2]), np.concatenate([tn, n2])
        d = np.linalg.norm(pts[rows] - tgt, axis=1)
        cut = max(4.0 * np.median(d), 4.0)
        keep = d <= cut
        rows, tgt, tn = rows[keep], tgt[keep], tn[keep]
        n_matches = n_surface = len(rows)
        rows, tgt = np.concatenate([rows, mark_rows]), np.concatenate([tgt, mark_pts])
        n_surface_res = n_surface * (3 if level.point_to_point else 1)
        n_data = n_surface_res + 3 * len(mark_rows)      # residuals before the prior's
        prob = LevelProblem(ref, state, level, dof_idx)
        sub_rows = skinning.subset(sub, rows)
        rest_rows = rest[rows]

        def to_residual(dv):
            """Point-to-point (flattened) or point-to-plane residuals of displacements ``(m, 3)``, then the
            weighted landmark offsets."""
            surface, marks_dv = dv[:n_surface], dv[n_surface:]
            r = surface.ravel() if level.point_to_point else np.einsum("ij,ij->i", surface, tn)
            return np.concatenate([r, LANDMARK_WEIGHT * marks_dv.ravel()])

        prior_w = PRIOR_MM * np.sqrt(n_surface) / np.array([scale_prior_sd(g) for g in level.scales])

        def prior(x):
            """The scale factors' prior: each log-scale over its standard deviation, weighted like the data."""
            nd = len(prob.dof_idx)
            return prior_w * kinematics.from_dummy(x[nd:nd + len(level.scales)], *SCALE_RANGE)

        def residuals(x):
            st = prob.apply(x)
            return np.concatenate([to_residual(skinning.pose_vertices(kinematics.forward(skel, st.pose(skel)),
                                                                      sub_rows, rest_rows) - tgt), prior(x)])

        def jacobian(x):
            """Analytic columns for the joint angles (through the dummy variables), forward differences
            for the few scale and rigid parameters."""
            st = prob.apply(x)
            pose = st.pose(skel)
            fk = kinematics.forward(skel, pose)
            v, prow, pbone, pw, px, xt = skinning.pose_parts(fk, sub_rows, rest_rows)
            axes = kinematics.dof_world_axes(skel, pose, fk)
            nd = len(prob.dof_idx)
            r0 = np.concatenate([to_residual(v - tgt), prior(x)])
            J = np.zeros((len(r0), len(x)))          # the prior's rows do not depend on the angles
            dtheta = kinematics.dummy_derivative(x[:nd], prob.lo, prob.hi)
            fi, fw, ft = sub_rows.forearm_idx, sub_rows.forearm_w, sub_rows.twist_t[sub_rows.forearm_idx]
            for c, k in enumerate(prob.dof_idx):
                j = skel.dof_bone[k]
                sel = below[j][pbone]
                r_sel, w_sel = prow[sel], pw[sel]
                # (an empty bincount is integer: cast, the twist shares are added below)
                W = np.bincount(r_sel, weights=w_sel, minlength=len(v)).astype(float)
                P = np.stack([np.bincount(r_sel, weights=w_sel * px[sel, a], minlength=len(v)) for a in range(3)],
                             axis=1).astype(float)
                if len(fi):
                    share = ft * fw if j == sub_rows.ulna else (fw if below[j][sub_rows.radius] else None)
                    if share is not None:
                        P[fi] += share[:, None] * xt
                        W[fi] += share
                dv = np.cross(axes[k], P - W[:, None] * fk.heads[j])
                J[:n_data, c] = to_residual(dv) * dtheta[c]
            for c in range(nd, len(x)):
                h = 1e-6 * max(1.0, abs(x[c]))
                xh = x.copy()
                xh[c] += h
                J[:, c] = (residuals(xh) - r0) / h
            return J

        x0 = prob.x0()
        if len(x0) == 0:
            break
        method = "lm" if n_data >= len(x0) else "trf"
        res = least_squares(residuals, x0, jac=jacobian, method=method, max_nfev=max_nfev, x_scale="jac")
        nfev += res.nfev
        state = prob.apply(res.x)
        cost = float(np.sqrt(np.mean(res.fun[:n_surface_res] ** 2)))   # the surface's rms
    return state, {"parameters": len(dof_idx) + len(level.scales) + RIGID_PARAMETERS[level.rigid],
                   "vertices": int(len(idx)), "matches": int(n_matches), "evaluations": int(nfev),
                   "rms_mm": round(cost, 4) if np.isfinite(cost) else None}
