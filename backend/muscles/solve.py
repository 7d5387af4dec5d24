"""Minimal-effort contractions for a target pose (paper 2's stated future work, sec. 6-7).

Step 1, static: at the target angles the fibre lengths are known, so each DOF's torque is linear in the
contractions, ``T = A c + b`` (``A_ki = s_ik r_ik F_contr,i``, ``b`` the passive stretch torques). The pose
is a static equilibrium when ``T_k = 0`` on every DOF a muscle moves and that is inside its range (a DOF at
a limit is held by it, so it must only not be pulled away). Among contractions in [0, 1] we take the least
effort ``sum c_i^2`` with the smallest torque residual: bounded linear least squares
(``scipy.optimize.lsq_linear``). This is only the starting point: a torque residual that looks small can
move a joint with little stiffness a long way.

Step 2, the pose itself: the contractions are refined (``scipy.optimize.least_squares``, bounded) so that
the pose the muscles hold, :func:`hold`, lies on the target, plus the effort term. ``hold`` solves
``T(c, phi) = 0`` by Newton's method with the joint limits as stiff springs (which keeps it smooth in ``c``),
so its derivative ``d phi / d c`` follows from the implicit function theorem and the refinement is a
Gauss-Newton fit of the settled pose, not of a torque.

The solution reports where the hand actually settles from rest under the contractions (:func:`equilibrium`,
the dynamics of :mod:`.pseudo` with hard limits) and, for every DOF that stays more than
``REACH_TOLERANCE_DEG`` from its target, why: no muscle turns it that way, or the muscles that do are at full
contraction or outside the working part of their force-length curve.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import AnatomicHandError
from . import pseudo


TORQUE_SCALE_NM = 0.01        # torques are weighed in units of this (1 cm N) in the static step
EFFORT_WEIGHT = 1e-3          # weight of sum c^2 against the squared residuals (torque units / degrees)
LIMIT_TOLERANCE = np.radians(0.5)

EQUILIBRIUM_DT = 0.05          # pseudo-time step of the quasi-static iteration (s)
EQUILIBRIUM_ITERATIONS = 400
POSE_WEIGHT = 1.0 / np.radians(1.0)   # pose residuals in degrees
LIMIT_STIFFNESS_NM = 30.0             # the joint limits as stiff springs in :func:`hold` (N m / rad)
HOLD_ITERATIONS = 60
HOLD_MAX_STEP = 0.2                   # radians per Newton step
REFINE_EVALUATIONS = 60
COMPLIANT_ITERATIONS = 8
REACH_TOLERANCE_DEG = 3.0             # a DOF further than this from its target is reported


@dataclass(frozen=True, eq=False)
class Solution:
    contraction: np.ndarray           # (M,)
    residual_torque_nm: float         # largest static equilibrium residual at the target over the free DOFs
    unreachable: tuple                # DOF names with a target no muscle can hold (no muscle moves them)
    settled: np.ndarray               # (D,) the pose the contractions settle in from rest
    settled_error_deg: float          # largest difference to the target over the DOFs muscles move
    mean_error_deg: float
    out_of_reach: tuple = ()          # (DOF name, error in degrees, why) for DOFs beyond REACH_TOLERANCE_DEG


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


def _torques(system, contraction, angles):
    """Muscle torques ``T (D,)``, their stiffness ``dT/dphi (D, D)`` and ``dT/dc (D, M)`` at ``angles``."""
    lengths = pseudo.fibre_lengths(system, angles)
    F, dF = pseudo.muscle_forces(system, contraction, lengths)
    ones, _ = pseudo.muscle_forces(system, np.ones(system.n_muscles), lengths)
    passive, _ = pseudo.muscle_forces(system, np.zeros(system.n_muscles), lengths)
    springs, spring_stiffness = pseudo.joint_springs(system, angles)
    torque = system.lever.T @ F + springs
    stiffness = -(system.lever.T * dF[None, :]) @ system.excursion + spring_stiffness
    return torque, stiffness, system.lever.T * (ones - passive)[None, :]


def _limit_springs(system, angles):
    """The joint limits as springs: torque ``(D,)`` and its (diagonal) stiffness ``(D,)``."""
    lo, hi = pseudo.joint_limits(system, angles)
    under, over = lo - angles, angles - hi
    torque = LIMIT_STIFFNESS_NM * (np.maximum(under, 0.0) - np.maximum(over, 0.0))
    return torque, -LIMIT_STIFFNESS_NM * ((under > 0) | (over > 0))


def hold(system: pseudo.MuscleSystem, contraction, start) -> tuple[np.ndarray, np.ndarray]:
    """The equilibrium ``phi (D,)`` nearest ``start`` with the limits as stiff springs, and its derivative
    ``d phi / d c (D, M)`` (zero on the DOFs no muscle moves, which keep ``start``'s angles)."""
    d = np.flatnonzero(system.driven)
    c = np.clip(np.asarray(contraction, float), 0.0, 1.0)
    phi = np.array(start, float)
    eye = np.eye(len(d))
    for _ in range(HOLD_ITERATIONS):
        torque, K, _ = _torques(system, c, phi)
        t_lim, k_lim = _limit_springs(system, phi)
        residual = (torque + t_lim)[d]
        H = -K[np.ix_(d, d)] - np.diag(k_lim[d])        # positive definite at a stable equilibrium
        step = np.linalg.solve(H + 1e-6 * eye, residual)
        largest = np.abs(step).max(initial=0.0)
        if largest > HOLD_MAX_STEP:
            step *= HOLD_MAX_STEP / largest
        phi[d] += step
        if largest < 1e-9:
            break
    torque, K, dT_dc = _torques(system, c, phi)
    _, k_lim = _limit_springs(system, phi)
    H = -K[np.ix_(d, d)] - np.diag(k_lim[d])
    derivative = np.zeros((system.skeleton.n_dofs, system.n_muscles))
    derivative[d] = np.linalg.solve(H + 1e-6 * eye, dT_dc[d])
    return pseudo.follow(system, phi), derivative


def _static(system, phi):
    """Step 1: least-effort contractions whose torques balance at ``phi`` (the module docstring)."""
    from scipy.optimize import lsq_linear

    lo, hi = pseudo.joint_limits(system, phi)
    torque0, _, A = _torques(system, np.zeros(system.n_muscles), phi)
    b = torque0                                                     # passive stretch torques
    at_lo, at_hi = phi <= lo + LIMIT_TOLERANCE, phi >= hi - LIMIT_TOLERANCE
    free = system.driven & ~at_lo & ~at_hi
    rows = [A[free] / TORQUE_SCALE_NM, np.sqrt(EFFORT_WEIGHT) * np.eye(system.n_muscles)]
    rhs = [-b[free] / TORQUE_SCALE_NM, np.zeros(system.n_muscles)]
    c = lsq_linear(np.vstack(rows), np.concatenate(rhs), bounds=(0.0, 1.0)).x
    for _ in range(5):   # at a limit the torque must not pull away from it: penalise only the wrong sign
        torque = A @ c + b
        away = system.driven & ((at_lo & (torque > 0)) | (at_hi & (torque < 0)))
        if not away.any():
            break
        rows.append(A[away] / TORQUE_SCALE_NM)
        rhs.append(-b[away] / TORQUE_SCALE_NM)
        c = lsq_linear(np.vstack(rows), np.concatenate(rhs), bounds=(0.0, 1.0)).x
    residual = float(np.abs((A @ c + b)[free]).max()) if free.any() else 0.0
    return c, residual


def _compliant(system, phi, c, iterations=COMPLIANT_ITERATIONS):
    """Step 1b: contractions whose torque residual at ``phi``, turned into the angles it would move the joints
    by (the compliance ``(-dT/dphi)^-1`` of the hand under the previous contractions), is least: a torque left
    over where the hand is stiff costs little, where it is slack a lot. Bounded linear least squares, repeated
    as the compliance follows the contractions."""
    from scipy.optimize import lsq_linear

    M = system.n_muscles
    lo, hi = pseudo.joint_limits(system, phi)
    at_lo, at_hi = phi <= lo + LIMIT_TOLERANCE, phi >= hi - LIMIT_TOLERANCE
    held = system.driven & ~at_lo & ~at_hi
    b, _, A = _torques(system, np.zeros(M), phi)
    pulled = np.zeros_like(held)       # DOFs at a limit that the torque pulls away from it
    for _ in range(iterations):
        free = held | pulled
        _, K, _ = _torques(system, c, phi)
        compliance = np.linalg.inv(-K[np.ix_(free, free)] + 1e-9 * np.eye(int(free.sum()))) * POSE_WEIGHT
        rows = np.vstack([compliance @ A[free], np.sqrt(EFFORT_WEIGHT) * np.eye(M)])
        rhs = np.concatenate([-compliance @ b[free], np.zeros(M)])
        c = lsq_linear(rows, rhs, bounds=(0.0, 1.0)).x
        torque = A @ c + b
        pulled |= system.driven & ((at_lo & (torque > 0)) | (at_hi & (torque < 0)))
    return c


def _refine(system, target, c0):
    """Step 2: contractions whose held pose (:func:`hold`) lies on the target, with little effort."""
    from scipy.optimize import least_squares

    d = np.flatnonzero(system.driven)
    last = {"phi": np.array(target, float)}     # warm start: each hold starts where the previous one ended

    def evaluate(c):
        phi, derivative = hold(system, c, last["phi"])
        if np.isfinite(phi).all():
            last["phi"] = phi
        return phi, derivative

    def residual(c):
        phi, _ = evaluate(c)
        return np.concatenate([(phi - target)[d] * POSE_WEIGHT, np.sqrt(EFFORT_WEIGHT) * c])

    def jacobian(c):
        _, derivative = evaluate(c)
        return np.vstack([derivative[d] * POSE_WEIGHT, np.sqrt(EFFORT_WEIGHT) * np.eye(system.n_muscles)])

    return least_squares(residual, np.clip(c0, 0.0, 1.0), jac=jacobian, bounds=(0.0, 1.0),
                         max_nfev=REFINE_EVALUATIONS, x_scale=1.0).x


def equilibrium_derivative(system: pseudo.MuscleSystem, contraction, angles) -> np.ndarray:
    """``d angles / d contraction (D, M)`` at an equilibrium (implicit function theorem on ``T(c, phi) = 0``
    over the DOFs that are free; a DOF held by its limit does not move)."""
    lo, hi = pseudo.joint_limits(system, angles)
    _, K, dT_dc = _torques(system, contraction, angles)
    free = system.driven & (angles > lo + 1e-6) & (angles < hi - 1e-6)
    out = np.zeros((system.skeleton.n_dofs, system.n_muscles))
    if free.any():
        Kf = K[np.ix_(free, free)] - 1e-9 * np.eye(int(free.sum()))
        out[free] = -np.linalg.lstsq(Kf, dT_dc[free], rcond=None)[0]
    return out


def moved(system: pseudo.MuscleSystem) -> np.ndarray:
    """``(D,)`` bool: the DOFs the muscles move, on their own or as followers of one they move."""
    out = system.driven.copy()
    out[system.followers[:, 0]] = system.driven[system.followers[:, 1]]
    return out


def _why(system, contraction, settled, target, k) -> str:
    """Why DOF ``k`` stays off its target: which way it needs turning and what stops the muscles that would."""
    hit = np.flatnonzero(system.followers[:, 0] == k)
    if len(hit):
        leader = system.followers[hit[0], 1]
        return (f"it follows {system.skeleton.dof_names[leader]} at {system.follow_ratio[hit[0]]:.2f} of its angle "
                "in the muscle model")
    want = np.sign(target[k] - settled[k])
    movers = np.flatnonzero(np.sign(system.lever[:, k]) == want)
    if not len(movers):
        return f"no muscle of the table turns it {'positively' if want > 0 else 'negatively'}"
    lo, hi = pseudo.working_ratios()
    ratio = pseudo.fibre_lengths(system, settled) / system.l0
    full = [system.ids[i] for i in movers if contraction[i] > 0.999]
    silent = [system.ids[i] for i in movers if not lo <= ratio[i] <= hi]
    parts = []
    if full:
        parts.append(f"fully contracted: {', '.join(full)}")
    if silent:
        parts.append(f"outside the working part of their force-length curve: {', '.join(silent)}")
    return "; ".join(parts) or "the muscles that turn it also turn other joints the way the target does not want"


def solve(system: pseudo.MuscleSystem, target_angles, refine=True) -> Solution:
    """Least-effort contractions ``(M,)`` that hold the pose ``target_angles (D,)``, with where they settle."""
    skel = system.skeleton
    phi = np.asarray(target_angles, float)
    if phi.shape != (skel.n_dofs,) or not np.isfinite(phi).all():
        raise AnatomicHandError(f"a target pose needs {skel.n_dofs} finite joint angles")
    if np.any(phi < skel.dof_min - 1e-9) or np.any(phi > skel.dof_max + 1e-9):
        bad = [skel.dof_names[k] for k in np.flatnonzero((phi < skel.dof_min - 1e-9) | (phi > skel.dof_max + 1e-9))]
        raise AnatomicHandError(f"the target pose leaves the range of motion at {', '.join(bad)}")
    unreachable = tuple(skel.dof_names[k] for k in np.flatnonzero(~moved(system) & (np.abs(phi) > 1e-9)))
    driven = moved(system)
    c, residual = _static(system, phi)
    candidates = [c]
    if refine:
        candidates.append(_compliant(system, phi, c))
        candidates.append(_refine(system, phi, candidates[-1]))
    # the refinement follows one equilibrium and can be led onto another: keep what settles nearest
    settled_all = [equilibrium(system, x) for x in candidates]
    best = int(np.argmin([np.abs(x - phi)[driven].mean() for x in settled_all]))
    c, settled = candidates[best], settled_all[best]
    err = np.degrees(np.abs(settled - phi))
    far = [(skel.dof_names[k], float(err[k]), _why(system, c, settled, phi, k))
           for k in np.flatnonzero(driven & (err > REACH_TOLERANCE_DEG))]
    return Solution(contraction=c, residual_torque_nm=residual, unreachable=unreachable, settled=settled,
                    settled_error_deg=float(err[driven].max()), mean_error_deg=float(err[driven].mean()),
                    out_of_reach=tuple(far))


RANDOM_POSE_KINDS = ("controls", "joints")
RANDOM_WRIST_SHARE = 0.6       # random wrist angles over the central share of its range, as synth's poses


def random_targets(ref, system: pseudo.MuscleSystem, count: int, seed: int = 0, kind: str = "controls") -> list:
    """``count`` random target poses ``(D,)`` of hands the muscles are asked to hold:

    * ``controls``: what the rig's controls make, a random curl per digit, a random spread and a random wrist
      angle (:mod:`..controls`, the wrist over the central ``RANDOM_WRIST_SHARE`` of its range);
    * ``joints``: every joint drawn on its own over the central 60% of its range, with no two fingers in each
      other (``synth.sample_hand_pose``), the arm left at rest.

    Both keep what no hand does apart: a DIP follows its PIP, the thumb's roll its palmar abduction, and a
    finger MCP's sideways angle stays inside its range narrowed by flexion (:func:`.pseudo.joint_limits`)."""
    from .. import controls, naming, synth

    if kind not in RANDOM_POSE_KINDS:
        raise AnatomicHandError(f"unknown kind of random pose {kind!r}; choose {' or '.join(RANDOM_POSE_KINDS)}")
    skel = system.skeleton
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        if kind == "controls":
            angles = controls.finger_angles(skel, {d: rng.uniform() for d in naming.DIGITS}, spread=rng.uniform(-1, 1))
            for label in ("flexion", "ulnar_deviation"):
                k = skel.dof(naming.metacarpal(3), label)
                mid = 0.5 * (skel.dof_min[k] + skel.dof_max[k])
                half = 0.5 * RANDOM_WRIST_SHARE * (skel.dof_max[k] - skel.dof_min[k])
                angles[k] = rng.uniform(mid - half, mid + half)
        else:
            angles = np.where(system.driven, synth.sample_hand_pose(ref, rng), 0.0)
        # the sideways ranges depend on the MCPs' flexion, which follows no other DOF: one follow suffices
        out.append(pseudo.follow(system, np.clip(angles, *pseudo.joint_limits(system, angles))))
    return out


def solution_record(system: pseudo.MuscleSystem, solution: Solution) -> dict:
    """A solution as JSON-ready data: errors and the DOFs out of reach with the reason."""
    return {"mean_error_deg": round(solution.mean_error_deg, 3), "max_error_deg": round(solution.settled_error_deg, 3),
            "out_of_reach": [{"dof": n, "error_deg": round(e, 2), "why": w} for n, e, w in solution.out_of_reach]}


def reach_report(system: pseudo.MuscleSystem, targets) -> dict:
    """Solve every target pose; the figures the README quotes: the mean over poses of each pose's mean error,
    the worst pose's mean, the largest error anywhere, and how many poses stay within 3 / 8 degrees."""
    poses = [solution_record(system, solve(system, t)) for t in targets]
    means = np.array([p["mean_error_deg"] for p in poses])
    worst = np.array([p["max_error_deg"] for p in poses])
    return {"count": len(poses), "mean_of_means_deg": round(float(means.mean()), 3) if len(poses) else 0.0,
            "worst_mean_deg": round(float(means.max(initial=0.0)), 3),
            "worst_deg": round(float(worst.max(initial=0.0)), 3),
            "within_3_and_8": int(((means <= 3.0) & (worst <= 8.0)).sum()), "poses": poses}

