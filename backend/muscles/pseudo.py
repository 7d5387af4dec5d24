"""Pseudo muscles (paper 2 sec. 4.1): contraction values -> muscle forces -> joint torques -> rotations.

Per muscle i, with fibre length ``l_i`` and resting length ``l0_i`` (forces in N, lengths in m):
``F_contr = [1 - 4 (l/l0 - 1.1)^2] Fmax`` (never below 0), ``F_stretch = 2.77 (l/l0 - 1)^2 Fmax`` for
``l >= l0``, ``F_i = c_i F_contr + F_stretch`` (eq. 1'), with ``l/l0`` held within [0.6, 1.6].
Per DOF k the torque is ``T_k = sum_i s_ik r_ik F_i`` (eq. 2'': lever arm r, direction s of the action).

Time stepping follows sec. 4.1.1 (``dw = dt T / J``, ``w += dw``, ``dphi = dt w``, fibre lengths updated by
the arc length ``r dphi``), with two changes that keep it stable at animation time steps without changing
its fixed points: friction acts as the viscous torque ``-mu w`` (the paper's ``sgn(T)(|T| - mu |w|)`` is the
same while the torque and the motion agree, but would reverse a joint instead of stopping it when the
muscles let go), and the step is implicit in the friction and in the joint's own stiffness ``dT/dphi``
(linearised). The fibre lengths are computed from the angles, ``l_i = l0_i - g_i sum_k s_ik r_ik phi_k``,
which is the arc-length update without accumulated round-off; ``g_i`` is the fibre's share of the excursion
(table.py, "Fibre excursion"; the paper's value is 1). A joint that reaches its range stops there; a finger
MCP's sideways range narrows as it flexes (:func:`joint_limits`).

Moments of inertia are exact composite inertias, the better way paper 2 names: every bone below the joint is
a solid cylinder of its bone-plus-tissue mass along its shaft, moved to the joint axis with the parallel-axis
theorem, for the current pose and any depth of chain.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import controls, kinematics, naming
from ..anatomy import tables
from ..skeleton import Skeleton
from ..errors import AnatomicHandError
from . import table as T

MM = 0.001


@dataclass(frozen=True, eq=False)
class MuscleSystem:
    """Pseudo muscles on a skeleton: ``ids (M,)``, ``l0 (M,)`` m, ``fmax (M,)`` N, ``lever (M, D)`` signed
    lever arms ``s_ik r_ik`` in m; ``share (M,)`` each fibre's share of its excursion and ``excursion (M, D)``
    = ``share * lever``, the fibre's shortening per radian of each DOF; ``driven (D,)`` the DOFs some muscle
    moves; ``lateral`` the finger MCPs whose sideways range narrows with flexion (:func:`joint_limits`);
    ``followers`` the DOFs that follow another (:func:`follower_table`), whose levers are folded onto the one
    they follow. Bone cylinders for the inertia: ``mass (B,)`` kg and ``radius (B,)`` m."""

    skeleton: Skeleton
    ids: tuple
    l0: np.ndarray
    fmax: np.ndarray
    lever: np.ndarray
    share: np.ndarray
    excursion: np.ndarray
    driven: np.ndarray
    lateral: np.ndarray      # (L, 2) int: each finger MCP's (ab/adduction DOF, flexion DOF)
    joint_stiffness: np.ndarray   # (D,) N m / rad, the capsule and ligaments (table.py)
    followers: np.ndarray    # (F, 2) int: (follower DOF, DOF it follows)
    follow_ratio: np.ndarray  # (F,): follower angle = ratio x the other's
    mass: np.ndarray
    radius: np.ndarray
    subtree: np.ndarray      # (D, B) bool: bones turned by DOF k

    @property
    def n_muscles(self) -> int:
        return len(self.ids)

    def index(self, muscle_id: str) -> int:
        try:
            return self.ids.index(muscle_id)
        except ValueError:
            raise AnatomicHandError(f"unknown muscle {muscle_id!r}; the muscles are those of paper 2 table 1, "
                                    f"e.g. {', '.join(self.ids[:3])} (anatomic-hand muscles lists them)") from None


def working_ratios(force=T.WORKING_FORCE) -> tuple[float, float]:
    """The fibre lengths ``l / l0`` between which the active force (eq. 1') is at least ``force`` of its peak."""
    half = np.sqrt((1.0 - force) / 4.0)
    return 1.1 - half, 1.1 + half


def excursions(skel: Skeleton, lever) -> tuple[np.ndarray, np.ndarray]:
    """Each muscle's largest shortening and largest lengthening ``(M,)`` (same unit as ``lever``) from the
    neutral pose over the whole box of its joints' ranges, with the whole arc length (share 1)."""
    lo, hi = skel.dof_min[None, :] * lever, skel.dof_max[None, :] * lever
    return np.maximum(lo, hi).sum(axis=1), -np.minimum(lo, hi).sum(axis=1)


def fibre_shares(skel: Skeleton, lever, l0) -> np.ndarray:
    """``g (M,)``: the largest share of the excursion, at most 1, that keeps each fibre inside the working part
    of its force-length curve over the whole range of motion of its joints (table.py, "Fibre excursion")."""
    shortest, longest = working_ratios()
    short, long_ = excursions(skel, lever)
    tiny = 1e-12                                   # a muscle that never shortens (or lengthens) keeps 1
    g_short = np.where(short > tiny, (1.0 - shortest) * l0 / np.maximum(short, tiny), 1.0)
    g_long = np.where(long_ > tiny, (longest - 1.0) * l0 / np.maximum(long_, tiny), 1.0)
    return np.minimum(np.minimum(g_short, g_long), 1.0)


def build_system(skel: Skeleton, masses_kg, muscles=T.PSEUDO_MUSCLES, shares=True) -> MuscleSystem:
    """The muscles of ``muscles`` on ``skel``; ``shares=False`` gives every fibre the whole excursion, as paper 2
    does (kept to compare against)."""
    D = skel.n_dofs
    lever = np.zeros((len(muscles), D))
    for i, m in enumerate(muscles):
        for a in m.actions:
            lever[i, skel.dof(a.bone, a.label)] += a.sign * a.lever_mm * MM
    followers, ratio = follower_table(skel)
    stiffness = np.array([T.JOINT_STIFFNESS_NM_PER_RAD[_joint_kind(skel.base_names[b])] for b in skel.dof_bone])
    for (f, k), r in zip(followers, ratio):
        # a follower turns by r dphi_k whenever its leader turns by dphi_k: by virtual work its levers (and its
        # joint's stiffness) act on the leader, r (and r^2) times
        lever[:, k] += r * lever[:, f]
        lever[:, f] = 0.0
        stiffness[k] += r * r * stiffness[f]
    l0 = np.array([m.rest_length_mm for m in muscles]) * MM
    share = fibre_shares(skel, lever, l0) if shares else np.ones(len(muscles))
    lengths = np.linalg.norm(skel.tails - skel.heads, axis=1) * MM
    density = np.array([tables.density_g_per_cm3(n) for n in skel.base_names])
    mass = np.asarray(masses_kg, float)
    radius = np.sqrt(mass / (density * 1000.0 * np.pi * np.maximum(lengths, 1e-6)))
    desc = kinematics.descendants(skel)
    lateral = np.array([(skel.dof(naming.proximal(d), "ulnar_deviation"), skel.dof(naming.proximal(d), "flexion"))
                        for d in naming.FINGERS], dtype=np.int64).reshape(-1, 2)
    return MuscleSystem(skeleton=skel, ids=tuple(m.id for m in muscles),
                        l0=l0, fmax=np.array([m.relative_tension for m in muscles]) / 100.0 * T.F_TOTAL_N,
                        lever=lever, share=share, excursion=share[:, None] * lever,
                        driven=np.abs(lever).sum(axis=0) > 0, lateral=lateral, joint_stiffness=stiffness,
                        followers=followers, follow_ratio=ratio, mass=mass, radius=radius, subtree=desc[skel.dof_bone])


def follower_table(skel: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """DOFs no muscle turns on their own, ``(F, 2)`` (follower, leader) and ``ratio (F,)``:

    * each finger's DIP follows its PIP at ``controls.DIP_PIP_RATIO`` (Rijpkema & Girard 1991, Hahn et al.
      1995; the oblique retinacular ligament ties them). With the two free, table 1's lever arms cannot hold
      a bent PIP with the MCP straight or hyperextended: the deep flexor and the extensor bend the PIP and
      the DIP in ratios (1.9 and 1.3) that no positive mix of them and the superficial flexor balances.
    * the thumb CMC's roll follows its palmar abduction (anatomy/tables.py ``THUMB_CONJUNCT_ROLL``), as the
      kinematic poses do (``controls.with_conjunct_roll``)."""
    cmc = naming.metacarpal(1)
    pairs = [(skel.dof(naming.distal(d), "flexion"), skel.dof(naming.middle(d), "flexion"), controls.DIP_PIP_RATIO)
             for d in naming.FINGERS]
    pairs.append((skel.dof(cmc, "axial_rotation"), skel.dof(cmc, "ulnar_deviation"), -tables.THUMB_CONJUNCT_ROLL))
    return np.array([p[:2] for p in pairs], dtype=np.int64), np.array([p[2] for p in pairs])


def follow(system: MuscleSystem, angles) -> np.ndarray:
    """``angles`` with every follower set from its leader (:func:`follower_table`), inside its range."""
    out = np.array(angles, float)
    if len(system.followers):
        f, k = system.followers[:, 0], system.followers[:, 1]
        out[f] = np.clip(system.follow_ratio * out[k], system.skeleton.dof_min[f], system.skeleton.dof_max[f])
    return out


def _joint_kind(bone: str) -> str:
    """Which passive joint stiffness a DOF of ``bone`` gets (table.py ``JOINT_STIFFNESS_NM_PER_RAD``)."""
    if bone == naming.metacarpal(3):          # the wrist turns the hand at the third metacarpal
        return "wrist"
    if bone in (naming.metacarpal(4), naming.metacarpal(5)):
        return "cmc"
    return "digit"


def joint_limits(system: MuscleSystem, angles) -> tuple[np.ndarray, np.ndarray]:
    """The joints' ranges ``lo, hi (D,)`` at ``angles``: the skeleton's, with each finger MCP's ab/adduction
    range narrowed as it flexes (its collateral ligaments tighten; ``controls.mcp_lateral_limits``, which the
    kinematic poses obey too). The muscle model has no ligaments, so without this a flexed finger would swing
    sideways to its limit under the flexors' small adducting pull.

    The same ranges as ``controls.mcp_lateral_limits`` (tests/test_muscles.py checks it), from the system's
    table of those DOFs (``lateral``) instead of looking them up by name: it runs at every time step."""
    skel = system.skeleton
    lo, hi = skel.dof_min.copy(), skel.dof_max.copy()
    if len(system.lateral):
        side, flex = system.lateral[:, 0], system.lateral[:, 1]
        bent = np.clip(np.asarray(angles, float)[flex] / skel.dof_max[flex], 0.0, 1.0)
        share = 1.0 - (1.0 - tables.MCP_LATERAL_SHARE_AT_FULL_FLEXION) * bent
        lo[side] *= share
        hi[side] *= share
    return lo, hi


def joint_springs(system: MuscleSystem, angles) -> tuple[np.ndarray, np.ndarray]:
    """The joints' own passive torques ``(D,)`` N m and their stiffness ``(D, D)`` at ``angles``: a linear spring
    toward the neutral pose per DOF (table.py ``JOINT_STIFFNESS_NM_PER_RAD``), and each finger MCP's sideways
    spring stiffening with its flexion (``MCP_LATERAL_STIFFNESS_AT_FULL_FLEXION``). The sideways spring acts on
    the sideways DOF only: as the energy ``k(flexion) side^2 / 2`` it would also push an abducted finger out of
    flexion, and that energy is not convex (a bent, abducted finger would snap straight to its sideways limit)."""
    phi = np.asarray(angles, float)
    torque, diagonal = joint_spring_diagonal(system, phi)
    stiffness = np.diag(diagonal)
    if len(system.lateral):
        side, flex = system.lateral[:, 0], system.lateral[:, 1]
        full = system.skeleton.dof_max[flex]
        grows = (phi[flex] > 0) & (phi[flex] < full)
        dk = np.where(grows, T.MCP_LATERAL_STIFFNESS_AT_FULL_FLEXION / full, 0.0)
        stiffness[side, flex] -= dk * phi[side]
    return torque, stiffness


def joint_spring_diagonal(system: MuscleSystem, angles) -> tuple[np.ndarray, np.ndarray]:
    """:func:`joint_springs`' torques ``(D,)`` and the diagonal ``(D,)`` of its stiffness, the same values
    without the ``(D, D)`` matrix (what every time step of :func:`step` uses)."""
    phi = np.asarray(angles, float)
    torque = -system.joint_stiffness * phi
    diagonal = -system.joint_stiffness
    if len(system.lateral):
        side, flex = system.lateral[:, 0], system.lateral[:, 1]
        k = T.MCP_LATERAL_STIFFNESS_AT_FULL_FLEXION * np.clip(phi[flex] / system.skeleton.dof_max[flex], 0.0, 1.0)
        torque[side] -= k * phi[side]
        diagonal[side] -= k
    return torque, diagonal


def fibre_lengths(system: MuscleSystem, angles) -> np.ndarray:
    """``l (M,)`` m for joint angles ``(D,)`` (rest = 0): each action shortens its fibre by ``g r phi``."""
    return system.l0 - system.excursion @ np.asarray(angles, float)


def muscle_forces(system: MuscleSystem, contraction, lengths):
    """Forces ``F (M,)`` (eq. 1') and their derivative ``dF/dl (M,)``."""
    c = np.asarray(contraction, float)
    ratio = np.clip(lengths / system.l0, T.FIBRE_MIN, T.FIBRE_MAX)
    active = np.maximum(1.0 - 4.0 * (ratio - 1.1) ** 2, 0.0)
    d_active = np.where(active > 0, -8.0 * (ratio - 1.1), 0.0)
    stretched = ratio >= 1.0
    passive = np.where(stretched, 2.77 * (ratio - 1.0) ** 2, 0.0)
    d_passive = np.where(stretched, 5.54 * (ratio - 1.0), 0.0)
    inside = (lengths / system.l0 > T.FIBRE_MIN) & (lengths / system.l0 < T.FIBRE_MAX)
    F = (c * active + passive) * system.fmax
    dF = np.where(inside, (c * d_active + d_passive) * system.fmax / system.l0, 0.0)
    return F, dF


def joint_torques(system: MuscleSystem, forces) -> np.ndarray:
    """``T (D,)`` N m: the muscles' torques summed per DOF (eq. 2'' before friction)."""
    return system.lever.T @ forces


def inertias(system: MuscleSystem, pose: kinematics.Pose, state: kinematics.PoseState) -> np.ndarray:
    """Composite moment of inertia ``J (D,)`` kg m^2 of everything each DOF turns, about its current axis.

    For DOF d with unit axis ``a`` through its joint centre ``p``, each bone b it turns adds its cylinder's
    moment about the parallel axis through the bone's centre ``c`` (``i_perp + (i_axial - i_perp) (a . y)^2``,
    ``y`` the shaft), plus ``m |(c - p) x a|^2 = m (|c - p|^2 - ((c - p) . a)^2)`` (parallel-axis theorem);
    evaluated for all (DOF, bone) pairs at once.
    """
    skel = system.skeleton
    m, r = system.mass, system.radius
    heads = state.heads * MM
    tails = kinematics.tails(skel, state) * MM
    centre = 0.5 * (heads + tails)
    length = np.linalg.norm(tails - heads, axis=1)
    i_axial = 0.5 * m * r ** 2
    i_perp = m * (3 * r ** 2 + length ** 2) / 12.0
    y = state.frames[:, :, 1]                                # each bone's shaft axis in the world
    a = kinematics.dof_world_axes(skel, pose, state)         # (D, 3)
    along = a @ y.T                                          # (D, B) cosine of the axis and each shaft
    own = i_perp + (i_axial - i_perp) * along ** 2
    rel = centre[None, :, :] - heads[skel.dof_bone][:, None, :]        # (D, B, 3) joint centre to bone centre
    off_axis = np.einsum("dbi,dbi->db", rel, rel) - np.einsum("dbi,di->db", rel, a) ** 2
    return np.maximum(np.where(system.subtree, own + m * off_axis, 0.0).sum(axis=1), 1e-9)


@dataclass(frozen=True, eq=False)
class PseudoState:
    angles: np.ndarray       # (D,) radians, rest = 0
    omega: np.ndarray        # (D,) rad/s

    @classmethod
    def rest(cls, skel: Skeleton) -> "PseudoState":
        return cls(np.zeros(skel.n_dofs), np.zeros(skel.n_dofs))


def frame_inertias(system: MuscleSystem, angles) -> np.ndarray:
    """:func:`inertias` at joint angles ``(D,)`` (the skeleton's rest placement)."""
    pose = kinematics.Pose.rest(system.skeleton).with_(angles=np.asarray(angles, float))
    return inertias(system, pose, kinematics.forward(system.skeleton, pose))


def step(system: MuscleSystem, state: PseudoState, contraction, dt: float, J=None, external=None) -> PseudoState:
    """One time step of ``dt`` seconds with contractions ``(M,)`` in [0, 1] (see the module docstring).

    ``J`` are the moments of inertia to use (by default those of the current pose; the animation loop
    computes them once per frame, they change slowly with the pose). ``external`` adds torques ``(D,)`` and
    their diagonal stiffness ``(D,)`` (non-positive), as the digits' contacts give them (:mod:`.collide`).
    """
    c = np.clip(np.asarray(contraction, float), 0.0, 1.0)
    if J is None:
        J = frame_inertias(system, state.angles)
    if len(system.followers):                 # a leader also swings its followers: r^2 of their inertia
        J = np.array(J, float)
        np.add.at(J, system.followers[:, 1], system.follow_ratio ** 2 * J[system.followers[:, 0]])
    F, dF = muscle_forces(system, c, fibre_lengths(system, state.angles))
    springs, spring_stiffness = joint_spring_diagonal(system, state.angles)
    torque = joint_torques(system, F) + springs
    # dT_k / dphi_k, the stabilising part
    stiffness = np.minimum(-(system.lever * system.excursion).T @ dF, 0.0) + np.minimum(spring_stiffness, 0.0)
    if external is not None:
        torque = torque + external[0]
        stiffness = stiffness + np.minimum(external[1], 0.0)
    omega = (J * state.omega / dt + torque) / (J / dt + T.FRICTION - stiffness * dt)
    omega = np.where(system.driven, omega, 0.0)
    angles = state.angles + dt * omega
    lo, hi = joint_limits(system, angles)
    hit = (angles <= lo) | (angles >= hi)
    angles = follow(system, np.clip(angles, lo, hi))
    omega = np.where(hit, 0.0, omega)
    return PseudoState(angles=angles, omega=omega)
