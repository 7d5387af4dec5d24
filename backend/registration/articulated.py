"""Hierarchical Levenberg-Marquardt fit of the articulated reference to a scan (paper 1 sec. 2.2, table 1).

The parameters are split into groups (hand, arm, rigid, scaling, thumb, each finger) optimised in the
order hand, arm, rigid, scaling, rigid, hand, arm, then each digit on its own; within a group the levels
are optimised cumulatively (A, then A-B, then A-B-C). Each level minimises eq. 7 over the vertices of its
relevant bones: point-to-plane distances (point-to-point for pronation) to normal-compatible closest scan
points (72 degrees; 37 for scaling and arm), correspondences refreshed between LM runs. Joint angles are
optimised through the dummy variables of :func:`..kinematics.from_dummy`, so they never leave their
ranges; scale factors through bounded logarithms. The LM is scipy's (MINPACK); the Jacobian is analytic
(a DOF turns its subtree about its world axis through its joint centre, :func:`..kinematics.dof_world_axes`;
a scale factor changes its bones' maps and the heads below them, :func:`..kinematics.scale_derivatives`).

Reading order, top down: :func:`fit_articulated` runs the groups of :func:`hierarchy`; each group may first
search a coarse grid of its main angles (:func:`_coarse_search`, scored by :func:`_scorer`), then fits its
levels (:func:`_fit_group`); a level (:func:`_fit_level`) alternates the steps of sec. 2.3: choose the
level's vertices (:func:`_level_vertices`), find correspondences (:func:`_correspondences`), minimise eq. 7
for them (:class:`LevelObjective`). Everything one fit shares travels in a :class:`FitContext`.

Beyond the paper, measured on synthetic scans in random poses (``make eval``; the paper's scans were
near the rest pose), each term named where it is defined; the measurements behind each choice are in
``docs/registration.md``:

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
  :data:`ARM_LENGTH_STEP`) and the digits again, each finger with a local search of its length and curl
  (:data:`FINGER_LENGTH_STEP`) (:func:`hierarchy`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy.optimize import least_squares, leastsq
from scipy.spatial import cKDTree

from .. import geometry, kinematics, naming, skinning
from ..anatomy.reference import Reference
from ..naming import HAND_ROOT, HUMERUS, RADIUS, ULNA, across, along
from ..rotations import left_jacobian, matrix_to_rotvec, rotvec_to_matrix
from .correspond import ScanIndex, match, reverse_match
from .init import ARM_LENGTH_RANGE

# --- How many points each step uses -----------------------------------------------------------------------
# A level fits at most this many of its bones' vertices, evenly spread (more add time, not accuracy).
MAX_VERTICES_PER_LEVEL = 2500
# The coarse searches score each candidate on fewer points: at most SCORE_VERTICES of the group's vertices
# and SCORE_SCAN_POINTS scan points around them (a coarse grid needs the score's shape, not its last decimal).
SCORE_VERTICES = 750
SCORE_SCAN_POINTS = 1500
# The scan points that score a group lie within this multiple of the group's own radius of its centre.
SCORE_REACH = 2.2

# --- Correspondences (eq. 7) -------------------------------------------------------------------------------
# A closest scan point farther than this is no correspondence (a digit's length: beyond it the match is
# another part of the hand).
MATCH_MAX_MM = 30.0
# Matches farther than TRIM_MEDIANS times the median match distance (but never below TRIM_FLOOR_MM) are
# dropped as outliers before each LM run (holes, the neighbouring digit, the scan's cut).
TRIM_MEDIANS = 4.0
TRIM_FLOOR_MM = 4.0
# The scan-to-model pairs are sought within this multiple of the model-to-scan pairs' trim line (a smaller
# search box: the scan points beyond it would be trimmed unless the two-sided median doubled). Not exact:
# without those far pairs the two-sided median, and with it the trim line, comes out a little lower.
REVERSE_REACH = 2.0
# Each LM run between two refreshes of the correspondences stops when a step changes the cost or the
# parameters by less than this (relative; scipy's default is 1e-8): the next refresh moves the targets more
# than the last digits an LM run polishes. Measured on two MakeHuman and two own-family posed scans (make
# eval's foreign yardstick): 30% fewer evaluations, fingertips within 0.1 mm of scipy's default, 1e-3 lost
# up to 0.16 mm on a thumb tip.
LM_TOLERANCE = 1e-4
# Fewer matches than this and the level stops (nothing of its bones is in the scan).
MIN_MATCHES = 10
# Distances of the coarse searches' scores are truncated here, so one far point cannot outweigh the rest.
TRUNCATE_MM = 12.0

# --- Several starts and local searches (measurements in docs/registration.md) ------------------------------
# The digits' first searches keep this many of their best grid candidates (each differing from the others
# by DISTINCT_START in some searched angle), fit each (until it joins another's basin, SAME_BASIN) and keep
# the fit that scores best: a finger's grid score before its LM cannot always tell the right basin from a
# neighbouring one. Two rather than three (session 17): on 26 posed scans (the foreign yardstick's 12, make
# eval's 20, six shared) every figure the same but two fingertips, moved by at most 0.04 mm; on a posed
# MakeHuman scan 61 level fits and 171 LM runs instead of 69 and 195.
DIGIT_STARTS = 2
DISTINCT_START = np.radians(20.0)
# The second pass's digit searches fit this many distinct candidates too (the current pose among them when
# it scores best): in the first pass a finger is searched while its neighbours are still straight, and may
# settle on a flexed neighbour's scan; by the second pass its true pose scores better, after its LM.
AGAIN_DIGIT_STARTS = 2
# Most starts of a search fall into the same basin within a level or two (the grid's candidates differ by
# DISTINCT_START, the basin is wider): a start that ends a level (but the last) within SAME_BASIN, on every
# angle of the group, of where an earlier start ended that level is dropped there instead of fitted on.
SAME_BASIN = np.radians(5.0)
# The second pass searches the forearm's length and the elbow angle on a local grid, ARM_LENGTH_STEP
# (relative) and ELBOW_STEP apart, ARM_TRADE_OFF_STEPS either way: along the forearm's tube the length and
# the elbow angle trade off, and the closest-point energy holds both where the fit starts.
ARM_LENGTH_STEP = 0.01
ELBOW_STEP = np.radians(3.0)
ARM_TRADE_OFF_STEPS = 4
# The second pass's arm search fits this many distinct candidates: with the elbow nearly straight the
# forearm's twist shows only in the upper arm's direction, and the best candidate before the LM need not
# be the best after it.
ARM_STARTS = 3
# A grid like ARM_LENGTH_STEP's for each finger in the second pass: its length and its curl (the PIP and the
# DIP together) trade off as the forearm's length and the elbow do, a finger fitted too short bending too
# little to cover its scan (one of our scans: a ring finger fitted 11% short at PIP 27 / DIP 45 degrees
# against 52 / 64, its tip 18 mm off, though the true pose scored better). FINGER_LENGTH_STEP relative,
# FINGER_CURL_STEPS (PIP, DIP) per step, FINGER_TRADE_OFF_STEPS either way.
FINGER_LENGTH_STEP = 0.03
FINGER_CURL_STEPS = (np.radians(8.0), np.radians(6.0))
FINGER_TRADE_OFF_STEPS = 3
# The wrist's flexion and deviation are each split between the hand's DOFs and the forearm's (paper 1's
# radiocarpal and midcarpal joints; the synthetic scans split them at random, ``synth.WRIST_SPLIT``). The
# two do not commute, so the wrist's search tries the whole angle in the hand's DOFs and in the forearm's.
WRIST_SHARES = (1.0, 0.0)

# --- The coarse searches' grids (degrees) ------------------------------------------------------------------
WRIST_FLEXION_GRID = range(-60, 61, 15)
WRIST_DEVIATION_GRID = (-15, 0, 15, 30)
PRONATION_GRID = range(-75, 71, 15)
ELBOW_GRID = range(0, 141, 20)
THUMB_CMC_FLEXION_GRID = (-45, -25, -5, 10)
THUMB_CMC_DEVIATION_GRID = (-40, -25, -10, 5)
# the thumb's MCP and IP curl together: a share of THUMB_CURL_DEG (MCP, IP)
THUMB_CURL_SHARES = (0.0, 0.35, 0.7, 1.0)
THUMB_CURL_DEG = (50, 65)
FINGER_MCP_GRID = (-20, 0, 20, 40, 60, 80)
FINGER_PIP_GRID = (0, 25, 50, 75, 100)     # the DIP at two thirds of the PIP, refined alone after (DIP_GRID)
FINGER_ABDUCTION_GRID = (-12, 0, 12)
DIP_GRID = range(-10, 91, 10)

RIGID_PARAMETERS = {"": 0, "roll": 1, "full": 6, "similarity": 7}
SCALE_RANGE = (np.log(0.6), np.log(1.6))   # scale factors stay within 0.6 - 1.6 (dummy variables too)
# Correspondences of the scaling and arm levels must agree in normal within this angle (degrees), tighter
# than the others' 72 (the paper's): the forearm's tube otherwise matches across its own side.
ARM_MAX_ANGLE = 37.0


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
    rescale: tuple = ()          # (scaling group, ((bone, dof), ...), step, (angle step, ...), steps): a
    #                              local grid over the factor and the angles after the fit
    #                              (:func:`_trade_off_search`)


def hierarchy(digit_starts=DIGIT_STARTS) -> list[Group]:
    """Paper 1 table 1 for this skeleton, in the optimisation order of sec. 2.2 (and the second pass);
    ``digit_starts`` candidates are fitted in each digit's first search."""
    pp = lambda ds: tuple(naming.proximal(d) for d in ds)  # noqa: E731
    mc = lambda ds: tuple(naming.metacarpal(d) for d in ds)  # noqa: E731
    finger_digits = (2, 3, 4, 5)
    palm_bones = mc(finger_digits) + pp(finger_digits)
    wrist = ((HAND_ROOT, "flexion"), (HAND_ROOT, "ulnar_deviation"))
    mcps = tuple((p, dof) for p in pp(finger_digits) for dof in ("flexion", "ulnar_deviation"))
    hand = Group("hand", [Level(dofs=wrist, bones=palm_bones), Level(dofs=mcps, bones=pp(finger_digits)),
                          Level(rigid="roll", bones=palm_bones)])
    arm = Group("arm", [Level(dofs=((RADIUS, "flexion"), (RADIUS, "ulnar_deviation")), bones=(ULNA, RADIUS),
                              max_angle=ARM_MAX_ANGLE),
                        Level(dofs=((ULNA, "pronation"),), bones=(HUMERUS, ULNA), max_angle=ARM_MAX_ANGLE,
                              point_to_point=True),
                        # with the elbow in the scan its shape also fixes the forearm's length (beyond the
                        # paper, whose scans lacked the elbow: it set the length from the elbow pit only)
                        Level(dofs=((HUMERUS, "elbow_flexion"),), scales=(along(naming.FOREARM),), bones=(HUMERUS,),
                              max_angle=ARM_MAX_ANGLE)])
    # table 1's "Root, M5": the palm and the forearm, translation and rotation only, as in the paper (with
    # the global scale riding along, the forearm's girth set it; the whole hand's level fits it instead)
    rigid = Group("rigid", [Level(rigid="full", bones=mc(naming.DIGITS) + (RADIUS, ULNA))])
    scal = (across(naming.FOREARM), across(naming.UPPER_ARM), across(naming.PALM)) + tuple(
        across(naming.digit(d)) for d in naming.DIGITS)
    scaling = Group("scaling", [Level(scales=scal, bones=(ULNA, RADIUS, HUMERUS) + palm_bones,
                                      max_angle=ARM_MAX_ANGLE)])
    thumb_bones = naming.phalanges(1)
    thumb = Group("thumb", [
        Level(dofs=((naming.metacarpal(1), "flexion"), (naming.metacarpal(1), "ulnar_deviation"),
                    (naming.proximal(1), "flexion")), bones=thumb_bones),
        Level(dofs=((naming.distal(1), "flexion"),), bones=thumb_bones),
        Level(dofs=((naming.metacarpal(1), "axial_rotation"),),
              scales=(along(naming.metacarpal(1)), along(naming.digit(1)), across(naming.digit(1)))
              + tuple(along(p) for p in thumb_bones),
              bones=(naming.metacarpal(1),) + thumb_bones),
    ])
    fingers = []
    for d in finger_digits:
        cmc = tuple((naming.metacarpal(d), dof) for dof in ("flexion", "ulnar_deviation")) if d in (4, 5) else ()
        joints = ((naming.proximal(d), "flexion"), (naming.proximal(d), "ulnar_deviation"),
                  (naming.middle(d), "flexion"), (naming.distal(d), "flexion"))
        bones = naming.phalanges(d)
        fingers.append(Group(naming.finger(d), [
            Level(dofs=cmc + joints, bones=bones),
            Level(dofs=((naming.proximal(d), "axial_rotation"),),
                  scales=(along(naming.metacarpal(d)), along(naming.digit(d)), across(naming.digit(d)))
                  + tuple(along(p) for p in bones), bones=(naming.metacarpal(d),) + bones),
        ]))
    # Beyond the paper, a second pass: the placement, global scale and wrist again, now over the whole hand
    # with the digits posed and their main angles free, together with every scale factor under its prior
    # (in the first pass the palm alone cannot tell its length, and with the other factors held the global
    # scale could not move); the widths again; then the arm (its first search ran with the first scale and
    # may have chosen the elbow angle for the wrong forearm; now with several starts and a search of its
    # length, :data:`ARM_STARTS`, :data:`ARM_LENGTH_STEP`) and every digit again.
    bends = tuple((b, "flexion") for d in finger_digits for b in naming.phalanges(d)) + tuple(
        (naming.proximal(d), "ulnar_deviation") for d in finger_digits) + thumb.levels[0].dofs + thumb.levels[1].dofs
    whole = Group("whole", [Level(dofs=wrist + bends, rigid="similarity", bones=mc(naming.DIGITS) + tuple(
        b for d in naming.DIGITS for b in naming.phalanges(d)) + (RADIUS, ULNA, HUMERUS),
        scales=tuple(along(p) for d in naming.DIGITS for p in (naming.metacarpal(d), naming.digit(d)))
        + scal + (along(naming.FOREARM),))])
    first = [replace(hand, search=True), replace(arm, search=True), rigid, scaling, rigid, hand, arm]
    digits = [replace(g, search=True, starts=digit_starts) for g in [thumb] + fingers]
    arm_again = replace(arm, search=True, starts=ARM_STARTS,
                        rescale=(along(naming.FOREARM), ((HUMERUS, "elbow_flexion"),), ARM_LENGTH_STEP, (ELBOW_STEP,),
                                 ARM_TRADE_OFF_STEPS))
    curl = lambda d: ((naming.middle(d), "flexion"), (naming.distal(d), "flexion"))  # noqa: E731
    fingers_again = [replace(g, rescale=(along(naming.digit(d)), curl(d), FINGER_LENGTH_STEP, FINGER_CURL_STEPS,
                                         FINGER_TRADE_OFF_STEPS)) for d, g in zip(finger_digits, fingers)]
    again = [arm_again] + [replace(g, search=True, starts=AGAIN_DIGIT_STARTS) for g in [thumb] + fingers_again]
    return first + digits + [whole, scaling] + again


def without_elbow(groups):
    """The hierarchy for a scan without the elbow: the upper arm is not seen, so the elbow angle is not
    fitted and the humerus is no relevant bone."""
    unseen = (across(naming.UPPER_ARM), along(naming.FOREARM))
    out = []
    for g in groups:
        levels = []
        for lv in g.levels:
            if any(b == HUMERUS and dof == "elbow_flexion" for b, dof in lv.dofs):
                continue
            levels.append(replace(lv, scales=tuple(x for x in lv.scales if x not in unseen),
                                  bones=tuple(b for b in lv.bones if b != HUMERUS) or (ULNA,)))
        out.append(replace(g, levels=levels))
    return out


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


# --- The energy's terms beyond the surface -----------------------------------------------------------------
# The landmarks given for the initialisation also hold the fit where the surface cannot: along the forearm
# and palm, a tube, the wrist's level is ambiguous, and so are the palm's length and the global scale.
# Each landmark's offset counts as LANDMARK_WEIGHT**2 surface distances (of the same size) per axis; the
# landmarks carry about 2 mm of annotation noise, so they steer, the surface decides the details.
LANDMARK_WEIGHT = 5.0
# Except the elbow pit: it lies in the crease, where a flexed elbow's skin folds, and as a term it pulled the
# fit's upper arm too thin. It sets the arm's length in the arm's searches instead (:func:`_arm_length_from_pit`).
NOT_IN_ENERGY = ("elbow_pit",)
# Scale factors are kept near the reference's proportions by a prior (a MAP fit): without it the
# per-phalanx lengths trade off against the joint angles and run to their bounds. Standard deviations
# (modelling choices, about twice the synthetic population's, ``synth.VARIATION``): a deviation of one
# standard deviation costs as much as moving every matched point PRIOR_MM.
PRIOR_MM = 0.25


def scale_prior_sd(group: str) -> float:
    """Prior standard deviation of a scaling group's factor (relative)."""
    part = group.split(":")[0]
    if group == naming.across(part) or part == naming.FOREARM:
        return 0.10
    return 0.05 if part.rstrip("0123456789") in ("proximal", "middle", "distal") else 0.06


@dataclass(frozen=True, eq=False)
class FitContext:
    """What every level and search of one fit shares: the reference, the scan, the landmark terms and the
    LM's budget. ``marks``: the landmark terms, ``((k,) int`` reference vertices, ``(k, 3) float`` scan
    points)."""

    ref: Reference
    index: ScanIndex
    marks: tuple
    outer_iterations: int = 3       # correspondence refreshes per level
    max_nfev: int = 40              # LM evaluations per refresh

    @cached_property
    def skel(self):
        return self.ref.skeleton

    @cached_property
    def binding(self):
        return self.ref.binding

    @cached_property
    def dom(self) -> np.ndarray:
        """``(n,) int``: each skin vertex's dominant bone."""
        return self.ref.dominant_bones()

    @cached_property
    def below(self):
        """Per bone, the bones it moves (:func:`..kinematics.descendants`)."""
        return kinematics.descendants(self.skel)

    def posed(self, state: State) -> np.ndarray:
        """``(n, 3)``: the whole skin posed by ``state``."""
        return skinning.pose_vertices(kinematics.forward(self.skel, state.pose(self.skel)), self.binding,
                                      self.ref.skin_vertices)


class LevelProblem:
    """One level: parameter packing (joint dummies, log-scale dummies, rigid parameters) around a state."""

    def __init__(self, ref, state: State, level: Level, dof_idx):
        self.ref, self.skel, self.level = ref, ref.skeleton, level
        self.state = state
        self.dof_idx = np.asarray(dof_idx, int)
        self.lo, self.hi = self.skel.dof_min[self.dof_idx], self.skel.dof_max[self.dof_idx]
        self.n_rigid = RIGID_PARAMETERS[level.rigid]

    @property
    def roll_axis(self) -> np.ndarray:
        """The roll's axis: the root's y axis as the state places it (the palm turns about its length)."""
        return self.state.rotation @ self.skel.frames[0][1]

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
            R = rotvec_to_matrix(self.roll_axis * r[0]) @ R
        g = self.state.global_scale
        if self.level.rigid in ("full", "similarity"):
            t = t + r[:3]
            R = rotvec_to_matrix(r[3:6]) @ R
        if self.level.rigid == "similarity":
            g = g * float(np.exp(kinematics.from_dummy(r[6], *SCALE_RANGE)))
        return State(angles, groups, R, t, g)


# --- The whole hierarchy -----------------------------------------------------------------------------------

def fit_articulated(ref: Reference, index: ScanIndex, state: State, outer_iterations=3, max_nfev=40,
                    log=None, has_elbow=True, landmarks=None, digit_starts=DIGIT_STARTS,
                    groups_run=None, groups_from=0) -> tuple[State, list]:
    """Run the whole hierarchy (or its groups from ``groups_from`` up to ``groups_run``); returns the final
    state and a per-level report. ``landmarks`` (name -> scan point) add a soft point-to-point term for each
    named reference landmark (see :data:`LANDMARK_WEIGHT`; the elbow pit only sets the arm's length in its
    searches)."""
    names = [n for n in (landmarks or {}) if n in ref.landmark_vertices]
    terms = [n for n in names if n not in NOT_IN_ENERGY]
    marks = (np.array([ref.landmark_vertices[n] for n in terms], int),
             np.array([landmarks[n] for n in terms], float).reshape(-1, 3))
    ctx = FitContext(ref, index, marks, outer_iterations, max_nfev)
    report = []
    groups = hierarchy(digit_starts)
    if not has_elbow:
        groups = without_elbow(groups)
    for group in groups[groups_from:groups_run]:
        state, rep = _run_group(ctx, state, group, has_elbow, landmarks if "elbow_pit" in names else None)
        for info in rep:
            report.append(info)
            if log:
                log(info)
    return state, report


def _run_group(ctx: FitContext, state: State, group: Group, has_elbow: bool, landmarks) -> tuple[State, list]:
    """One group: its coarse search (when it has one), its levels from each start kept (a start that ends a
    level in another's basin dropped there, :data:`SAME_BASIN`), the best fit, then its local trade-off search
    (when it has one). ``landmarks`` is given when it holds the elbow pit."""
    starts = [state]
    score = None
    if group.search:
        score = _scorer(ctx, state, group)
        adjust = None
        if group.name == "arm" and has_elbow and landmarks is not None:
            adjust = _arm_length_from_pit(ctx.ref, landmarks["elbow_pit"])
        elif group.name == "hand":
            adjust = _keep_forearm(ctx.skel, state)
        starts = _coarse_search(ctx.skel, state, group, score, has_elbow, keep=group.starts, adjust=adjust)
    every = range(1, len(group.levels) + 1)
    # (a start's length factors, fitted in its last level, decide its score: each start runs every level,
    # but a start that ends a level in the basin where another start ended it goes no further)
    tried, basins = [], {k: [] for k in every}
    for st in starts:
        rep = []
        for k in every:
            st, more = _fit_group(ctx, st, group, [k])
            rep += more
            if k < every[-1] and any(_same_basin(ctx.skel, group, st, b) for b in basins[k]):
                break
            basins[k].append(st)
        else:
            tried.append((st, rep))
    state, rep = tried[int(np.argmin(score.many([st for st, _ in tried])))] if len(tried) > 1 else tried[0]
    if group.rescale and any(group.rescale[0] in lv.scales for lv in group.levels):
        state, rep = _trade_off_search(ctx.skel, state, rep, group.rescale, score,
                                       lambda st: _fit_group(ctx, st, group, every[-1:]))
    return state, rep


def _same_basin(skel, group: Group, a: State, b: State) -> bool:
    """Whether two fits of a group's level ended in one basin: every angle of the group within
    :data:`SAME_BASIN` of each other (the group's later levels would take both to the same fit)."""
    dofs = [skel.dof(bone, label) for lv in group.levels for bone, label in lv.dofs]
    return bool(dofs) and bool(np.abs(a.angles[dofs] - b.angles[dofs]).max() < SAME_BASIN)


def _fit_group(ctx: FitContext, state: State, group: Group, levels) -> tuple[State, list]:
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
        state, info = _fit_level(ctx, state, merged)
        info.update(group=group.name, level="ABC"[:k], seconds=round(time.perf_counter() - t0, 3))
        report.append(info)
    return state, report


def _trade_off_search(skel, state, rep, rescale, score, refit):
    """A local grid over a scale factor and the angles it trades off with, where the LM cannot slide (see
    :data:`ARM_LENGTH_STEP`, :data:`FINGER_LENGTH_STEP`): the factor times 1 + k step and each angle plus l
    times its angle step (|k|, |l| <= steps) are scored without refitting, the best is refitted (the group's
    last level) and kept if it then scores better than ``state``; returns (state, report)."""
    name, dofs, step, angle_steps, steps = rescale
    k_dofs = np.array([skel.dof(bone, dof) for bone, dof in dofs])
    value = state.groups.get(name, 1.0)

    def moved(k, m):
        angles = state.angles.copy()
        angles[k_dofs] = np.clip(angles[k_dofs] + m * np.asarray(angle_steps), skel.dof_min[k_dofs],
                                 skel.dof_max[k_dofs])
        return replace(state, angles=angles, groups=dict(state.groups, **{name: value * (1 + k * step)}))

    grid = [(k, m) for k in range(-steps, steps + 1) for m in range(-steps, steps + 1)]
    scores = dict(zip(grid, score.many([moved(k, m) for k, m in grid])))
    k, m = min(scores, key=scores.get)
    if (k, m) == (0, 0):
        return state, rep
    st, last = refit(moved(k, m))
    return (st, rep[:-1] + last) if score(st) < scores[0, 0] else (state, rep)


# --- One level (paper 1 sec. 2.3): vertices, correspondences, eq. 7 ---------------------------------------

def _fit_level(ctx: FitContext, state: State, level: Level) -> tuple[State, dict]:
    """Alternate correspondences and an LM run, ``ctx.outer_iterations`` times; returns the state and the
    level's report (parameters, vertices, matches, evaluations, the surface's rms in mm)."""
    skel = ctx.skel
    dof_idx = [skel.dof(b, lab) for b, lab in level.dofs]
    sel = _level_vertices(ctx, level)
    nfev, cost, n_matches = 0, np.nan, 0
    for _ in range(ctx.outer_iterations):
        matches = _correspondences(ctx, ctx.posed(state), sel, level)
        if matches is None:
            break
        n_matches = len(matches.rows)
        objective = LevelObjective(ctx, LevelProblem(ctx.ref, state, level, dof_idx), sel, matches)
        x0 = objective.problem.x0()
        if len(x0) == 0:
            break
        x, fun, evaluations = _minimise(objective, x0, ctx.max_nfev)
        nfev += evaluations
        state = objective.problem.apply(x)
        cost = float(np.sqrt(np.mean(fun[:objective.n_surface_rows] ** 2)))   # the surface's rms
    return state, {"parameters": len(dof_idx) + len(level.scales) + RIGID_PARAMETERS[level.rigid],
                   "vertices": int(len(sel.idx)), "matches": int(n_matches), "evaluations": int(nfev),
                   "rms_mm": round(cost, 4) if np.isfinite(cost) else None}


def _minimise(objective: "LevelObjective", x0, max_nfev) -> tuple[np.ndarray, np.ndarray, int]:
    """Levenberg-Marquardt (MINPACK's lmder, scaled by the Jacobian's columns) on the level's residuals:
    ``(x, residuals at x, evaluations)``. Through ``leastsq`` rather than ``least_squares(method="lm")``, which
    runs the same lmder but evaluates the Jacobian once more at the end for its report; with fewer residuals
    than parameters (a level whose bones the scan barely shows) the trust-region method, which allows that."""
    if objective.n_data < len(x0):
        res = least_squares(objective.residuals, x0, jac=objective.jacobian, method="trf", max_nfev=max_nfev,
                            x_scale="jac", ftol=LM_TOLERANCE, xtol=LM_TOLERANCE)
        return res.x, res.fun, res.nfev
    x, _, info, _, _ = leastsq(objective.residuals, x0, Dfun=objective.jacobian, full_output=True,
                               ftol=LM_TOLERANCE, xtol=LM_TOLERANCE, gtol=1e-8, maxfev=max_nfev)
    return x, info["fvec"], int(info["nfev"])


@dataclass(frozen=True, eq=False)
class LevelVertices:
    """The model points a level fits: ``idx (m,)`` skin vertices of its bones, ``rows_of (n,)`` each skin
    vertex's row among them (-1 for none), then the landmark terms of its bones (``mark_ids (k,)`` vertices,
    ``mark_pts (k, 3)`` scan points, ``mark_rows (k,)`` rows after the m), bound for skinning (``sub``,
    ``rest (m + k, 3)``)."""

    idx: np.ndarray
    rows_of: np.ndarray
    mark_ids: np.ndarray
    mark_pts: np.ndarray
    mark_rows: np.ndarray
    sub: skinning.SkinBinding
    rest: np.ndarray


def _relevant_vertices(ctx: FitContext, bones, most=MAX_VERTICES_PER_LEVEL):
    """The reference vertices dominated by ``bones`` (every vertex for none), at most ``most`` of them,
    evenly spread over the vertex order."""
    if not bones:
        idx = np.arange(len(ctx.ref.skin_vertices))
    else:
        ids = [ctx.skel.bone(b) for b in bones]
        idx = np.flatnonzero(np.isin(ctx.dom, ids))
    if len(idx) > most:
        idx = idx[np.linspace(0, len(idx) - 1, most).astype(int)]
    return idx


def _level_vertices(ctx: FitContext, level: Level) -> LevelVertices:
    idx = _relevant_vertices(ctx, level.bones)
    rows_of = -np.ones(len(ctx.ref.skin_vertices), int)
    rows_of[idx] = np.arange(len(idx))
    mark_ids, mark_pts = ctx.marks
    # a landmark counts where its own bone is relevant: a fingertip landmark must not pull on the palm
    # (through the wrist, or the global scale) while its finger has not been posed yet
    if level.bones:
        on = np.isin(ctx.dom[mark_ids], [ctx.skel.bone(b) for b in level.bones])
        mark_ids, mark_pts = mark_ids[on], mark_pts[on]
    both = np.concatenate([idx, mark_ids])
    return LevelVertices(idx, rows_of, mark_ids, mark_pts, len(idx) + np.arange(len(mark_ids)),
                         skinning.subset(ctx.binding, both), ctx.ref.skin_vertices[both])


@dataclass(frozen=True, eq=False)
class Matches:
    """Correspondences of one refresh: ``rows (s,)`` rows of the level's vertices, their scan ``targets
    (s, 3)`` and the scan's ``normals (s, 3)`` there."""

    rows: np.ndarray
    targets: np.ndarray
    normals: np.ndarray


def _correspondences(ctx: FitContext, posed, sel: LevelVertices, level: Level) -> Matches | None:
    """Eq. 7's pairs for the posed skin ``(n, 3)``: normal-compatible closest scan points of the level's
    vertices and, two-sided, the level's vertices nearest the scan points around them; outliers trimmed
    (:data:`TRIM_MEDIANS`). ``None`` when too little of the level is in the scan."""
    normals_all = geometry.vertex_normals(posed, ctx.ref.skin_faces)
    pts = posed[sel.idx]
    rows, tgt, tn = match(ctx.index, pts, normals_all[sel.idx], level.max_angle, max_dist=MATCH_MAX_MM)
    if len(rows) < MIN_MATCHES:
        return None
    # the scan-to-model pairs are sought about as far as the trim could keep them: REVERSE_REACH times the
    # trim line of the model-to-scan pairs (the trim that follows takes the median of both together)
    d1 = np.linalg.norm(pts[rows] - tgt, axis=1)
    line = max(TRIM_MEDIANS * np.median(d1), TRIM_FLOOR_MM)
    r2, t2, n2 = reverse_match(ctx.index, posed, normals_all, sel.rows_of, level.max_angle,
                               max_dist=min(REVERSE_REACH * line, MATCH_MAX_MM))
    d = np.concatenate([d1, np.linalg.norm(pts[r2] - t2, axis=1)])
    rows, tgt, tn = np.concatenate([rows, r2]), np.concatenate([tgt, t2]), np.concatenate([tn, n2])
    keep = d <= max(TRIM_MEDIANS * np.median(d), TRIM_FLOOR_MM)
    return Matches(rows[keep], tgt[keep], tn[keep])


class LevelObjective:
    """Eq. 7 for fixed correspondences over a level's packed parameters (:class:`LevelProblem`): the
    surface residuals (point-to-plane, or point-to-point flattened), the weighted landmark offsets, then the
    scale factors' prior; with its Jacobian."""

    def __init__(self, ctx: FitContext, problem: LevelProblem, sel: LevelVertices, matches: Matches):
        level = problem.level
        self.ctx, self.problem, self.point_to_point = ctx, problem, level.point_to_point
        self.normals = matches.normals
        self.n_surface = len(matches.rows)
        self.n_surface_rows = self.n_surface * (3 if level.point_to_point else 1)
        self.n_data = self.n_surface_rows + 3 * len(sel.mark_rows)      # residuals before the prior's
        rows = np.concatenate([matches.rows, sel.mark_rows])
        self.targets = np.concatenate([matches.targets, sel.mark_pts])
        self.sub, self.rest = skinning.subset(sel.sub, rows), sel.rest[rows]
        self.blend = skinning.BoneSums.of(self.sub, self.rest)
        self.n_scales = len(level.scales)
        self.picks = kinematics.scale_picks(ctx.skel, level.scales)
        roots = np.flatnonzero(ctx.skel.parents < 0)
        assert len(roots) == 1 and roots[0] == 0, "the placement's columns assume one root, bone 0"
        self.root = 0                                   # the placement turns about its head
        self.prior_w = PRIOR_MM * np.sqrt(self.n_surface) / np.array([scale_prior_sd(g) for g in level.scales])
        self._last_r = self._last_j = None         # (x, value) of the last evaluation

    def to_residual(self, dv):
        """Point-to-point (flattened) or point-to-plane residuals of displacements ``(m, 3)``, then the
        weighted landmark offsets."""
        surface, marks_dv = dv[:self.n_surface], dv[self.n_surface:]
        r = surface.ravel() if self.point_to_point else np.einsum("ij,ij->i", surface, self.normals)
        return np.concatenate([r, LANDMARK_WEIGHT * marks_dv.ravel()])

    def to_residuals(self, dv):
        """:meth:`to_residual` of ``k`` displacement fields at once, given by coordinate ``(dx, dy, dz)``,
        each ``(k, m)``; returns ``(k, n_data)``."""
        ns = self.n_surface
        if self.point_to_point:
            r = np.stack([c[:, :ns] for c in dv], axis=2).reshape(len(dv[0]), -1)
        else:
            n = self.normals
            r = dv[0][:, :ns] * n[:, 0] + dv[1][:, :ns] * n[:, 1] + dv[2][:, :ns] * n[:, 2]
        marks = LANDMARK_WEIGHT * np.stack([c[:, ns:] for c in dv], axis=2).reshape(len(dv[0]), -1)
        return np.concatenate([r, marks], axis=1)

    def prior(self, x):
        """The scale factors' prior: each log-scale over its standard deviation, weighted like the data."""
        nd = len(self.problem.dof_idx)
        return self.prior_w * kinematics.from_dummy(x[nd:nd + self.n_scales], *SCALE_RANGE)

    def residuals(self, x):
        # (leastsq asks for the residuals and the Jacobian at the start twice: once to learn their shapes)
        if self._last_r is not None and np.array_equal(x, self._last_r[0]):
            return self._last_r[1].copy()
        skel = self.ctx.skel
        st = self.problem.apply(x)
        posed = self.blend.posed([kinematics.forward(skel, st.pose(skel))])[0]
        r = np.concatenate([self.to_residual(posed - self.targets), self.prior(x)])
        self._last_r = (np.array(x, float), r)
        return r.copy()

    def jacobian(self, x):
        """Analytic: the joint angles' columns (through the dummy variables), the scale factors' and the
        placement's.

        A DOF of bone j moves every weight entry of a bone below j about its world axis through j's head
        (:func:`..kinematics.dof_world_axes`): its column is ``axis x (sum w x - (sum w) h_j)`` over those
        entries. The sums are kept per bone of the level (:class:`..skinning.BoneSums`) and each joint's are
        the sums over the bones it moves, one matrix product for every joint together; its DOFs share them
        (:meth:`_turn_columns`).

        A scale factor changes the maps of its bones and the heads below them
        (:func:`..kinematics.scale_derivatives`), which the blend carries to the points
        (:meth:`..skinning.BoneSums.derivatives`). The placement moves the whole posed skin: a translation by
        itself, a turn ``w`` (the roll's axis; the rotation vector's through its left Jacobian) by
        ``w x (x - h)`` and the global scale by ``x - h``, about the root's head ``h``."""
        if self._last_j is not None and np.array_equal(x, self._last_j[0]):
            return self._last_j[1].copy()
        J = self._jacobian(x)
        self._last_j = (np.array(x, float), J)
        return J.copy()

    def _turn_columns(self, axes, arm, of_dof) -> np.ndarray:
        """``(n_data, nd)``: the residuals' derivatives for turns about ``axes (nd, 3)`` that move the points by
        ``axis x arm``, ``arm (nj, 3, m)`` the lever arms of DOF c's joint ``of_dof[c]``. Point to plane, the
        residual's derivative ``n . (a x arm) = a . (arm x n)``: the cross product once per joint."""
        ns = self.n_surface
        if self.point_to_point:
            return self.to_residuals(_cross_rows(axes, arm[of_dof])).T
        n, s = self.normals.T, arm[:, :, :ns]
        q = np.stack([s[:, 1] * n[2] - s[:, 2] * n[1], s[:, 2] * n[0] - s[:, 0] * n[2],
                      s[:, 0] * n[1] - s[:, 1] * n[0]], axis=1)                           # (nj, 3, ns)
        out = np.empty((self.n_data, len(axes)))
        for j in range(len(arm)):
            dofs = np.flatnonzero(of_dof == j)
            out[:ns, dofs] = (axes[dofs] @ q[j]).T
        if self.n_data > ns:                        # the landmark terms, point to point
            marks = np.stack(_cross_rows(axes, arm[:, :, ns:][of_dof]), axis=2)           # (nd, k, 3)
            out[ns:] = LANDMARK_WEIGHT * marks.reshape(len(axes), -1).T
        return out

    def _jacobian(self, x):
        skel, below, prob, sub, blend = self.ctx.skel, self.ctx.below, self.problem, self.sub, self.blend
        st = prob.apply(x)
        pose = st.pose(skel)
        fk = kinematics.forward(skel, pose)
        v, share, xt = blend.parts(fk)
        nd, ns, m = len(prob.dof_idx), self.n_scales, len(v)
        J = np.zeros((self.n_data + ns, len(x)))       # the prior's rows depend on the scale factors only
        if nd:
            axes = kinematics.dof_world_axes(skel, pose, fk)
            nb = len(blend.bones)
            # the sums depend on the DOF's joint only: once per joint (a joint's flexion and deviation share them)
            joints, of_dof = np.unique(skel.dof_bone[prob.dof_idx], return_inverse=True)
            moves = below[joints][:, blend.bones].astype(float)                              # (nj, nb)
            weight = moves @ blend.w                                                         # (nj, m): sum w
            arm = (moves @ share.reshape(nb, 3 * m)).reshape(len(joints), 3, m)              # sum w x
            fi, fw, ft = sub.forearm_idx, sub.forearm_w, sub.twist_t[sub.forearm_idx]
            if len(fi):
                for c, j in enumerate(joints):
                    twisted = ft * fw if j == sub.ulna else (fw if below[j][sub.radius] else None)
                    if twisted is not None:
                        weight[c, fi] += twisted
                        arm[c][:, fi] += (twisted[:, None] * xt).T
            arm -= weight[:, None] * fk.heads[joints][:, :, None]                            # sum w (x - h)
            J[:self.n_data, :nd] = self._turn_columns(axes[prob.dof_idx], arm, of_dof) * \
                kinematics.dummy_derivative(x[:nd], prob.lo, prob.hi)
        fields = []                                  # (m, 3) derivatives of the points, column by column
        if ns:
            chain = kinematics.dummy_derivative(x[nd:nd + ns], *SCALE_RANGE)             # d log s / d x
            fields += list(blend.derivatives(fk, *kinematics.scale_derivatives(skel, pose, fk, self.picks))
                           * chain[:, None, None])
            J[self.n_data + np.arange(ns), nd + np.arange(ns)] = self.prior_w * chain
        rigid = prob.level.rigid
        if rigid:
            about = v - blend.total[:, None] * fk.heads[self.root]
            if rigid == "roll":
                fields.append(np.cross(prob.roll_axis, about))
            else:
                r = x[nd + ns:]
                fields += [blend.total[:, None] * e for e in np.eye(3)]
                fields += [np.cross(w, about) for w in left_jacobian(r[3:6]).T]
                if rigid == "similarity":
                    fields.append(about * kinematics.dummy_derivative(r[6], *SCALE_RANGE))
        if fields:
            dv = np.stack(fields)
            J[:self.n_data, nd:] = self.to_residuals((dv[..., 0], dv[..., 1], dv[..., 2])).T
        return J


def _cross_rows(axes, arm) -> tuple:
    """``axes (k, 3) x arm (k, 3, m)`` by coordinate: ``(dx, dy, dz)``, each ``(k, m)``."""
    a = axes[:, :, None]
    return (a[:, 1] * arm[:, 2] - a[:, 2] * arm[:, 1], a[:, 2] * arm[:, 0] - a[:, 0] * arm[:, 2],
            a[:, 0] * arm[:, 1] - a[:, 1] * arm[:, 0])


# --- Coarse searches ---------------------------------------------------------------------------------------

def _candidates(skel, group_name):
    """Coarse grids of joint angles tried before a group's LM: (dof indices, list of value vectors)."""
    deg = np.radians
    if group_name == "hand":
        # the wrist's angles (flexion, deviation) each in the hand's DOFs or the forearm's (WRIST_SHARES), the
        # forearm held in place by :func:`_keep_forearm`
        dofs = [skel.dof(HAND_ROOT, "flexion"), skel.dof(HAND_ROOT, "ulnar_deviation"),
                skel.dof(RADIUS, "flexion"), skel.dof(RADIUS, "ulnar_deviation")]
        return dofs, [np.array([deg(a) * s, deg(b) * s, deg(a) * (1 - s), deg(b) * (1 - s)])
                      for s in WRIST_SHARES for a in WRIST_FLEXION_GRID for b in WRIST_DEVIATION_GRID]
    if group_name == "arm":
        dofs = [skel.dof(ULNA, "pronation"), skel.dof(HUMERUS, "elbow_flexion")]
        return dofs, [np.array([deg(a), deg(b)]) for a in PRONATION_GRID for b in ELBOW_GRID]
    if group_name == "thumb":
        dofs = [skel.dof(naming.metacarpal(1), "flexion"), skel.dof(naming.metacarpal(1), "ulnar_deviation"),
                skel.dof(naming.proximal(1), "flexion"), skel.dof(naming.distal(1), "flexion")]
        mcp, ip = THUMB_CURL_DEG
        return dofs, [np.array([deg(a), deg(b), deg(c * mcp), deg(c * ip)])
                      for a in THUMB_CMC_FLEXION_GRID for b in THUMB_CMC_DEVIATION_GRID for c in THUMB_CURL_SHARES]
    for d in (2, 3, 4, 5):
        if group_name == naming.finger(d):
            dofs = [skel.dof(naming.proximal(d), "flexion"), skel.dof(naming.proximal(d), "ulnar_deviation"),
                    skel.dof(naming.middle(d), "flexion"), skel.dof(naming.distal(d), "flexion")]
            return dofs, [np.array([deg(mcp), deg(ab), deg(pip), deg(pip * 2 / 3)])
                          for mcp in FINGER_MCP_GRID for pip in FINGER_PIP_GRID for ab in FINGER_ABDUCTION_GRID]
    return [], []


def _scorer(ctx: FitContext, state: State, group: Group) -> "Scores":
    """The coarse searches' score of a state (lower is better): the truncated model-to-scan distance of the
    group's vertices; for the hand (the wrist's search), the digits and the arm also the scan-to-model
    distance of the scan points around them, to the candidate or to the rest of the model (as posed in
    ``state``), so that a finger cannot hide on its neighbour's surface and leave its own uncovered, nor the
    upper arm fold onto the forearm, nor the palm, its fingers still straight, lie along a flexed finger.
    Scores many states at once (:class:`Scores`): their skins are posed together."""
    skel, index = ctx.skel, ctx.index
    bones = tuple(dict.fromkeys(b for lv in group.levels for b in lv.bones))
    idx = _relevant_vertices(ctx, bones, SCORE_VERTICES)
    blend = skinning.BoneSums.of(skinning.subset(ctx.binding, idx), ctx.ref.skin_vertices[idx])
    symmetric = _is_digit(group) or group.name in ("arm", "hand")
    near = np.zeros((0, 3))
    if symmetric:
        full = ctx.posed(state)
        others = np.ones(len(full), bool)
        others[np.isin(ctx.dom, [skel.bone(b) for b in bones])] = False
        base = full[~others].mean(axis=0)
        reach = np.linalg.norm(full[~others] - base, axis=1).max() * SCORE_REACH
        sample = index.sample_points                     # the scan's even subset is dense enough to score
        near = sample[np.linalg.norm(sample - base, axis=1) < reach]
        near = near[np.linspace(0, len(near) - 1, min(len(near), SCORE_SCAN_POINTS)).astype(int)]
        d_rest = np.minimum(cKDTree(full[others]).query(near, k=1)[0], TRUNCATE_MM)

    def many(states) -> np.ndarray:
        posed = blend.posed(_forward_states(skel, states))                              # (k, m, 3)
        d, _ = index.sample_tree.query(posed.reshape(-1, 3), k=1, distance_upper_bound=TRUNCATE_MM)
        e = np.minimum(d, TRUNCATE_MM).reshape(len(states), -1).mean(axis=1)
        if len(near):
            for i, v in enumerate(posed):
                d_own = cKDTree(v).query(near, k=1, distance_upper_bound=TRUNCATE_MM)[0]
                e[i] += np.minimum(np.minimum(d_own, TRUNCATE_MM), d_rest).mean()
        return e

    return Scores(many)


class Scores:
    """A coarse search's score (:func:`_scorer`): ``scores(state)`` one state's, ``scores.many(states)``
    ``(k,)`` for a list of them, posed together."""

    def __init__(self, many):
        self.many = many

    def __call__(self, state: State) -> float:
        return float(self.many([state])[0])


def _forward_states(skel, states) -> kinematics.PoseState:
    """:func:`..kinematics.forward_many` of fit states."""
    return kinematics.forward_many(skel, np.array([st.angles for st in states]),
                                   np.array([st.rotation for st in states]),
                                   np.array([st.translation for st in states]),
                                   np.array([kinematics.bone_scales(skel, st.groups) for st in states]),
                                   np.array([st.global_scale for st in states]))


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
    adjust = adjust or (lambda st: st)

    def search(start, dofs, cands):
        trials = [start]
        for values in cands:
            angles = start.angles.copy()
            angles[dofs] = np.clip(values, skel.dof_min[dofs], skel.dof_max[dofs])
            trials.append(adjust(State(angles, start.groups, start.rotation, start.translation, start.global_scale)))
        order = np.argsort(score.many(trials), kind="stable")    # ties: the start, then the grid's order
        return [trials[i] for i in order]

    best = []
    for st in search(state, dofs, cands):     # the best, then the next best that differ from those taken
        if all(np.abs(st.angles[dofs] - b.angles[dofs]).max() >= DISTINCT_START for b in best):
            best.append(st)
        if len(best) == keep:
            break
    if _is_digit(group):
        # the coupled grid ties the distal joint to its neighbour; real poses need not: refine it alone
        dip = [np.array([np.radians(a)]) for a in DIP_GRID]
        best = [search(b, [dofs[-1]], dip)[0] for b in best]
    return best


def _keep_forearm(skel, state):
    """A coarse search's ``adjust`` for the wrist: turns the root (about the wrist) so that the forearm keeps
    its orientation in ``state`` whatever the trial's forearm angles (placed by the initialisation along the
    scan's forearm, it must stay there while the search moves the wrist's angles into the forearm's DOFs)."""
    r = skel.bone(RADIUS)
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
    length = along(naming.FOREARM)

    def with_length(st, factor):
        trial = replace(st, groups=dict(st.groups, **{length: float(factor)}))
        return trial, skinning.pose_vertices(kinematics.forward(skel, trial.pose(skel)), sub, rest)[0]

    def adjust(st):
        f0 = st.groups.get(length, 1.0)
        _, p0 = with_length(st, f0)
        _, p1 = with_length(st, 1.05 * f0)
        dp = (p1 - p0) / (0.05 * f0)          # the pit moves linearly with the forearm's length
        factor = f0 + float(dp @ (target - p0)) / max(float(dp @ dp), 1e-9)
        return with_length(st, np.clip(factor, *ARM_LENGTH_RANGE))[0]

    return adjust
