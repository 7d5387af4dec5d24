"""Minimal-effort contractions for a target pose (paper 2's stated future work, sec. 6-7).

Step 1, static: at the target angles the fibre lengths are known, so each DOF's torque is linear in the
contractions, ``T = A c + b`` (``A_ki = s_ik r_ik F_contr,i``, ``b`` the passive stretch torques). The pose
is a static equilibrium when ``T_k = 0`` on every DOF a muscle moves and that is inside its range (a DOF at
a limit is held by it, so it must only not be pulled away). Among contractions in [0, 1] we take the least
effort ``sum c_i^2`` with the smallest torque residual: bounded linear least squares
(``scipy.optimize.lsq_linear``).

Step 2, reachable: not every pose is an equilibrium of the muscle model (a flexor that crosses three joints
flexes them in the ratio of its lever arms, and a muscle shortened to 0.6 l0 has no force left), so the
contractions are refined (``scipy.optimize.least_squares``, bounded) to minimise the distance between the
target and the pose the hand actually settles in from rest, :func:`equilibrium`, plus the effort term. The
solution reports how far the settled pose stays from the target.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import AnatomicHandError
from . import pseudo

TORQUE_SCALE_NM = 0.01        # torques are weighed in units of this (1 cm N)
EFFORT_WEIGHT = 1e-3          # weight of sum c^2 against the squared torque residual in those units
LIMIT_TOLERANCE = np.radians(0.5)


EQUILIBRIUM_DT = 0.05          # pseudo-time step of the quasi-static iteration (s)
EQUILIBRIUM_ITERATIONS = 400
POSE_WEIGHT = 1.0 / np.radians(1.0)   # pose residuals in degrees
TORQUE_TOLERANCE_NM = 1e-4            # equilibrium residuals in units of this
LIMIT_STIFFNESS_NM = 10.0             # the joint limits as stiff springs while refining (N m / rad)


@dataclass(frozen=True, eq=False)
class Solution:
    contraction: np.ndarray           # (M,)
    residual_torque_nm: float         # largest static equilibrium residual at the target over the free DOFs
    unreachable: tuple                # DOF names with a target no muscle can hold (no muscle moves them)
    settled: np.ndarray               # (D,) the pose the contractions settle in from rest
    settled_error_deg: float          # largest difference to the target over the DOFs muscles move
    mean_error_deg: float


def equilibrium(system: pseudo.MuscleSystem, contraction, start=None) -> np.ndarray:
    """The pose ``(D,)`` a hand starting at ``start`` (rest) settles in under constant contractions.

    Friction and inertia only set how fast a joint gets there, not where, so this iterates the implicit step
    of :func:`.pseudo.step` quasi-statically (velocities reset, a long pseudo-time step), which is a damped
    diagonal Newton iteration on the joint torques with the joint limits respected.
    """
    skel = system.skeleton
    st = pseudo.PseudoState(np.zeros(skel.n_dofs) if start is None else np.array(start, float), np.zeros(skel.n_dofs))
    J = pseudo.frame_inertias(system, st.angles)
    for _ in range(EQUILIBRIUM_ITERATIONS):
        nxt = pseudo.step(system, pseudo.PseudoState(st.angles, np.zeros(skel.n_dofs)), contraction, EQUILIBRIUM_DT, J)
        if np.abs(nxt.angles - st.angles).max() < 1e-7:
            return nxt.angles
        st = nxt
    return st.angles


def _refine(system, target, c0):
    """Contractions and a pose together: the pose near the target, an equilibrium of the muscles (the limits
    as stiff springs, which keeps the problem smooth), and little effort."""
    from scipy.optimize import least_squares

    skel = system.skeleton
    driven = np.flatnonzero(system.driven)
    M = system.n_muscles
    lo, hi = skel.dof_min[driven], skel.dof_max[driven]

    def unpack(x):
        phi = np.array(target, float)
        phi[driven] = x[M:]
        return x[:M], phi

    def residual(x):
        c, phi = unpack(x)
        F, _ = pseudo.muscle_forces(system, c, pseudo.fibre_lengths(system, phi))
        T = pseudo.joint_torques(system, F)[driven]
        T += LIMIT_STIFFNESS_NM * (np.maximum(lo - phi[driven], 0) - np.maximum(phi[driven] - hi, 0))
        return np.concatenate([T / TORQUE_TOLERANCE_NM, (phi - target)[driven] * POSE_WEIGHT,
                               np.sqrt(EFFORT_WEIGHT) * c])

    def jacobian(x):
        c, phi = unpack(x)
        lengths = pseudo.fibre_lengths(system, phi)
        ones, _ = pseudo.muscle_forces(system, np.ones(M), lengths)
        passive, _ = pseudo.muscle_forces(system, np.zeros(M), lengths)
        _, dF = pseudo.muscle_forces(system, c, lengths)
        L = system.lever[:, driven]
        dT_dc = L.T * (ones - passive)[None, :]
        dT_dphi = -(L.T * dF[None, :]) @ L
        outside = (phi[driven] < lo) | (phi[driven] > hi)
        dT_dphi[np.diag_indices_from(dT_dphi)] -= LIMIT_STIFFNESS_NM * outside
        n = len(driven)
        top = np.hstack([dT_dc, dT_dphi]) / TORQUE_TOLERANCE_NM
        mid = np.hstack([np.zeros((n, M)), np.eye(n) * POSE_WEIGHT])
        bottom = np.hstack([np.sqrt(EFFORT_WEIGHT) * np.eye(M), np.zeros((M, n))])
        return np.vstack([top, mid, bottom])

    x0 = np.concatenate([c0, np.clip(np.asarray(target, float)[driven], lo, hi)])
    lower = np.concatenate([np.zeros(M), lo - 0.2])
    upper = np.concatenate([np.ones(M), hi + 0.2])
    x = least_squares(residual, x0, jac=jacobian, bounds=(lower, upper), max_nfev=200, x_scale="jac").x
    return x[:M]


def equilibrium_derivative(system: pseudo.MuscleSystem, contraction, angles) -> np.ndarray:
    """``d angles / d contraction (D, M)`` at an equilibrium (implicit function theorem on ``T(c, phi) = 0``
    over the DOFs that are free; a DOF held by its limit does not move)."""
    skel = system.skeleton
    lengths = pseudo.fibre_lengths(system, angles)
    ones, _ = pseudo.muscle_forces(system, np.ones(system.n_muscles), lengths)
    passive, _ = pseudo.muscle_forces(system, np.zeros(system.n_muscles), lengths)
    _, dF = pseudo.muscle_forces(system, contraction, lengths)
    dT_dc = system.lever.T * (ones - passive)[None, :]
    dT_dphi = -(system.lever.T * dF[None, :]) @ system.lever
    free = system.driven & (angles > skel.dof_min + 1e-6) & (angles < skel.dof_max - 1e-6)
    out = np.zeros((skel.n_dofs, system.n_muscles))
    if free.any():
        K = dT_dphi[np.ix_(free, free)] - 1e-9 * np.eye(int(free.sum()))
        out[free] = -np.linalg.lstsq(K, dT_dc[free], rcond=None)[0]
    return out


def solve(system: pseudo.MuscleSystem, target_angles, refine=True) -> Solution:
    from scipy.optimize import lsq_linear

    skel = system.skeleton
    phi = np.asarray(target_angles, float)
    if phi.shape != (skel.n_dofs,) or not np.isfinite(phi).all():
        raise AnatomicHandError(f"a target pose needs {skel.n_dofs} finite joint angles")
    if np.any(phi < skel.dof_min - 1e-9) or np.any(phi > skel.dof_max + 1e-9):
        bad = [skel.dof_names[k] for k in np.flatnonzero((phi < skel.dof_min - 1e-9) | (phi > skel.dof_max + 1e-9))]
        raise AnatomicHandError(f"the target pose leaves the range of motion at {', '.join(bad)}")
    unreachable = tuple(skel.dof_names[k] for k in np.flatnonzero(~system.driven & (np.abs(phi) > 1e-9)))
    lengths = pseudo.fibre_lengths(system, phi)
    ones, _ = pseudo.muscle_forces(system, np.ones(system.n_muscles), lengths)
    passive, _ = pseudo.muscle_forces(system, np.zeros(system.n_muscles), lengths)
    active = ones - passive
    A = system.lever.T * active[None, :]
    b = system.lever.T @ passive
    at_lo = phi <= skel.dof_min + LIMIT_TOLERANCE
    at_hi = phi >= skel.dof_max - LIMIT_TOLERANCE
    free = system.driven & ~at_lo & ~at_hi
    rows = [A[free] / TORQUE_SCALE_NM, np.sqrt(EFFORT_WEIGHT) * np.eye(system.n_muscles)]
    rhs = [-b[free] / TORQUE_SCALE_NM, np.zeros(system.n_muscles)]
    # at a limit the torque must not pull away from it: penalise only the wrong sign, iteratively
    c = lsq_linear(np.vstack(rows), np.concatenate(rhs), bounds=(0.0, 1.0)).x
    for _ in range(5):
        T = A @ c + b
        away = system.driven & ((at_lo & (T > 0)) | (at_hi & (T < 0)))
        if not away.any():
            break
        rows.append(A[away] / TORQUE_SCALE_NM)
        rhs.append(-b[away] / TORQUE_SCALE_NM)
        c = lsq_linear(np.vstack(rows), np.concatenate(rhs), bounds=(0.0, 1.0)).x
    residual = float(np.abs((A @ c + b)[free]).max()) if free.any() else 0.0
    driven = system.driven

    if refine:
        c = _refine(system, phi, c)
    settled = equilibrium(system, c)
    err = np.degrees(np.abs(settled - phi)[driven])
    return Solution(contraction=c, residual_torque_nm=residual, unreachable=unreachable, settled=settled,
                    settled_error_deg=float(err.max()), mean_error_deg=float(err.mean()))
