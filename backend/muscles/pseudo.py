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
(linearised). The fibre lengths are computed from the angles, ``l_i = l0_i - sum_k s_ik r_ik phi_k``, which is
the arc-length update without accumulated round-off. A joint that reaches its range stops there.

Moments of inertia are exact composite inertias, the better way paper 2 names: every bone below the joint is
a solid cylinder of its bone-plus-tissue mass along its shaft, moved to the joint axis with the parallel-axis
theorem, for the current pose and any depth of chain.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import kinematics
from ..anatomy import tables
from ..skeleton import Skeleton
from ..errors import AnatomicHandError
from . import table as T

MM = 0.001


@dataclass(frozen=True, eq=False)
class MuscleSystem:
    """Pseudo muscles on a skeleton: ``ids (M,)``, ``l0 (M,)`` m, ``fmax (M,)`` N, ``lever (M, D)`` signed
    lever arms ``s_ik r_ik`` in m; ``driven (D,)`` the DOFs some muscle moves. Bone cylinders for the inertia:
    ``mass (B,)`` kg and ``radius (B,)`` m."""

    skeleton: Skeleton
    ids: tuple
    l0: np.ndarray
    fmax: np.ndarray
    lever: np.ndarray
    driven: np.ndarray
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


def build_system(skel: Skeleton, masses_kg, muscles=T.PSEUDO_MUSCLES) -> MuscleSystem:
    D = skel.n_dofs
    lever = np.zeros((len(muscles), D))
    for i, m in enumerate(muscles):
        for a in m.actions:
            lever[i, skel.dof(a.bone, a.label)] += a.sign * a.lever_mm * MM
    lengths = np.linalg.norm(skel.tails - skel.heads, axis=1) * MM
    density = np.array([tables.density_g_per_cm3(n) for n in skel.base_names])
    mass = np.asarray(masses_kg, float)
    radius = np.sqrt(mass / (density * 1000.0 * np.pi * np.maximum(lengths, 1e-6)))
    desc = kinematics.descendants(skel)
    return MuscleSystem(skeleton=skel, ids=tuple(m.id for m in muscles),
                        l0=np.array([m.rest_length_mm for m in muscles]) * MM,
                        fmax=np.array([m.relative_tension for m in muscles]) / 100.0 * T.F_TOTAL_N,
                        lever=lever, driven=np.abs(lever).sum(axis=0) > 0, mass=mass, radius=radius,
                        subtree=desc[skel.dof_bone])


def fibre_lengths(system: MuscleSystem, angles) -> np.ndarray:
    """``l (M,)`` m for joint angles ``(D,)`` (rest = 0): each action shortens its muscle by ``r phi``."""
    return system.l0 - system.lever @ np.asarray(angles, float)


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
    """Composite moment of inertia ``J (D,)`` kg m^2 of everything each DOF turns, about its current axis."""
    skel = system.skeleton
    m, r = system.mass, system.radius
    heads = state.heads * MM
    tails = kinematics.tails(skel, state) * MM
    centre = 0.5 * (heads + tails)
    length = np.linalg.norm(tails - heads, axis=1)
    i_axial = 0.5 * m * r ** 2
    i_perp = m * (3 * r ** 2 + length ** 2) / 12.0
    y = np.transpose(state.frames, (0, 2, 1))[:, 1]          # each bone's shaft axis in the world
    own = i_perp[:, None, None] * np.eye(3) + (i_axial - i_perp)[:, None, None] * np.einsum("bi,bj->bij", y, y)
    S = system.subtree.astype(float)                         # (D, B)
    I_sum = np.tensordot(S, own, axes=1)
    M = S @ m
    X = S @ (m[:, None] * centre)
    Q = np.tensordot(S, m[:, None, None] * np.einsum("bi,bj->bij", centre, centre), axes=1)
    p = heads[skel.dof_bone]
    a = kinematics.dof_world_axes(skel, pose, state)
    trace = np.trace(Q, axis1=1, axis2=2) - 2 * np.einsum("di,di->d", X, p) + M * np.einsum("di,di->d", p, p)
    outer = Q - np.einsum("di,dj->dij", X, p) - np.einsum("di,dj->dij", p, X) + M[:, None, None] * np.einsum(
        "di,dj->dij", p, p)
    tensor = I_sum + trace[:, None, None] * np.eye(3) - outer
    return np.maximum(np.einsum("di,dij,dj->d", a, tensor, a), 1e-9)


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


def step(system: MuscleSystem, state: PseudoState, contraction, dt: float, J=None) -> PseudoState:
    """One time step of ``dt`` seconds with contractions ``(M,)`` in [0, 1] (see the module docstring).

    ``J`` are the moments of inertia to use (by default those of the current pose; the animation loop
    computes them once per frame, they change slowly with the pose).
    """
    skel = system.skeleton
    c = np.clip(np.asarray(contraction, float), 0.0, 1.0)
    if J is None:
        J = frame_inertias(system, state.angles)
    F, dF = muscle_forces(system, c, fibre_lengths(system, state.angles))
    torque = joint_torques(system, F)
    stiffness = np.minimum(-(system.lever ** 2).T @ dF, 0.0)    # dT_k / dphi_k, the stabilising part
    omega = (J * state.omega / dt + torque) / (J / dt + T.FRICTION - stiffness * dt)
    omega = np.where(system.driven, omega, 0.0)
    angles = state.angles + dt * omega
    lo, hi = skel.dof_min, skel.dof_max
    hit = (angles <= lo) | (angles >= hi)
    angles = np.clip(angles, lo, hi)
    omega = np.where(hit, 0.0, omega)
    return PseudoState(angles=angles, omega=omega)
