"""Forward kinematics, joint-angle decomposition, anthropometric scaling and range limits.

Paper 1 eq. 1-4. Notation: ``Q_b = C_b^T`` is the bone-to-world rotation (columns are the bone axes);
the rest pose carries a hat. For every bone the *neutral* rotation ``N_b = Q^_p^T Q^_b`` (bone in its parent's
frame at rest) is fixed, and the joint angles rotate the bone away from it:

    Q_b = Q_p N_b J_b,   J_b = prod_k Rot(a_k, theta_k)   (DOFs in table order: flexion z, then x, then y)
    T_b = Q_b Q^_b^T                                      (rest-to-pose rotation, eq. 2)
    S_b = Q_b diag(s_x, s_par, s_z) Q_b^T                 (eq. 3, about the posed bone axes)
    F_b = g S_b T_b,   t_b = h_b - F_b h^_b               (eq. 4 and eq. 5's translation, g = global scale)
    h_b = h_p + F_p (h^_b - h^_p)                         (the joint centre moves with its parent)

With three DOFs ``J_b = Rz(alpha) Rx(beta) Ry(gamma)`` is the ISB Cardan sequence (Z-X-Y) of the hand.
Paper 1 scales a bone by ``s_perp`` across (``s_x = s_z``); here x (palm to back) may differ from z (across),
for the palm's thickness (:attr:`.skeleton.Skeleton.scale_groups`).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .skeleton import Skeleton
from .rotations import axis_angle, rotvec_to_matrix


@dataclass(frozen=True, eq=False)
class Pose:
    """Articulation and scaling of a skeleton.

    ``angles (D,)`` radians, in :attr:`Skeleton.dof_names` order; ``root_rotation (3,)`` a rotation vector
    about the root joint centre; ``root_translation (3,)`` mm, the root joint centre's displacement;
    ``scales (B, 3)`` per-bone scaling along its axes ``(s_x, s_par, s_z)`` (a ``(B, 2)`` ``(s_perp,
    s_par)``, paper 1's, is read as ``s_x = s_z = s_perp``: :func:`axis_scales`); ``global_scale`` a uniform
    factor about the root.
    """

    angles: np.ndarray
    root_rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    root_translation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    scales: np.ndarray | None = None
    global_scale: float = 1.0

    @classmethod
    def rest(cls, skel: Skeleton) -> "Pose":
        return cls(angles=np.zeros(skel.n_dofs), scales=np.ones((skel.n_bones, 3)))

    def with_(self, **changes) -> "Pose":
        values = {k: getattr(self, k) for k in ("angles", "root_rotation", "root_translation", "scales",
                                                 "global_scale")}
        values.update(changes)
        return Pose(**values)


@dataclass(frozen=True, eq=False)
class PoseState:
    """Result of :func:`forward`: per-bone ``frames (B, 3, 3)`` posed bone-to-world ``Q_b``,
    ``rotations (B, 3, 3)`` rest-to-pose ``T_b``, ``linear (B, 3, 3)`` ``F_b``, ``heads (B, 3)`` joint centres
    ``h_b`` and ``offsets (B, 3)`` ``t_b``; so a point rigidly bound to bone b maps as ``F_b x + t_b``."""

    frames: np.ndarray
    rotations: np.ndarray
    linear: np.ndarray
    heads: np.ndarray
    offsets: np.ndarray

    def affine(self) -> np.ndarray:
        """``(B, 3, 4)`` matrices ``[F_b | t_b]`` (``(k, B, 3, 4)`` for :func:`forward_many`'s states)."""
        return np.concatenate([self.linear, self.offsets[..., None]], axis=-1)

    def at(self, i: int) -> "PoseState":
        """The ``i``-th of a :func:`forward_many` result."""
        return PoseState(self.frames[i], self.rotations[i], self.linear[i], self.heads[i], self.offsets[i])

    def transform_points(self, b: int, points) -> np.ndarray:
        return np.asarray(points) @ self.linear[b].T + self.offsets[b]


def neutral_rotations(skel: Skeleton) -> np.ndarray:
    """``N_b (B, 3, 3)``: each bone's rest rotation in its parent's frame (the root's is its world frame);
    computed once per skeleton (:attr:`Skeleton.neutral_rotations`)."""
    return skel.neutral_rotations


def joint_rotations(skel: Skeleton, angles) -> np.ndarray:
    """``J_b (B, 3, 3)`` from the flat angle vector (identity for bones without DOFs); for angles ``(k, D)``,
    ``(k, B, 3, 3)``."""
    angles = np.asarray(angles, dtype=float)
    if angles.shape[-1:] != (skel.n_dofs,) or angles.ndim > 2:
        raise ValueError(f"expected {skel.n_dofs} joint angles, got shape {angles.shape}")
    per_dof = axis_angle(skel.dof_axis, angles)
    J = np.tile(np.eye(3), angles.shape[:-1] + (skel.n_bones, 1, 1))
    for dofs in skel.dof_ranks:  # every bone's first DOF, then its second ...: the product in sequence order
        b = skel.dof_bone[dofs]
        J[..., b, :, :] = J[..., b, :, :] @ per_dof[..., dofs, :, :]
    return J


def axis_scales(skel: Skeleton, scales) -> np.ndarray:
    """Per-bone scaling along the bone axes, ``(..., B, 3)``: ``scales`` as given when ``(..., B, 3)``, paper 1's
    ``(s_perp, s_par)`` pairs ``(..., B, 2)`` as ``(s_perp, s_par, s_perp)``, None as no scaling."""
    B = skel.n_bones
    if scales is None:
        return np.ones((B, 3))
    s = np.asarray(scales, dtype=float)
    if s.ndim < 2 or s.shape[-2] != B or s.shape[-1] not in (2, 3):
        raise ValueError(f"scales must have shape ({B}, 3) (or ({B}, 2), s_perp and s_par), got {s.shape}")
    return s[..., [0, 1, 0]] if s.shape[-1] == 2 else s


def forward(skel: Skeleton, pose: Pose) -> PoseState:
    """Forward kinematics (paper 1 eq. 1-4), walking the ``parents`` array generically."""
    scales = axis_scales(skel, pose.scales)
    if scales.ndim != 2:
        raise ValueError(f"scales must have shape ({skel.n_bones}, 3), got {scales.shape}")
    return _forward(skel, np.asarray(pose.angles, float), rotvec_to_matrix(pose.root_rotation),
                    np.asarray(pose.root_translation, float), scales, np.asarray(pose.global_scale, float))


def forward_many(skel: Skeleton, angles, rotations, translations, scales, global_scales) -> PoseState:
    """:func:`forward` of ``k`` poses at once, given as arrays: ``angles (k, D)``, root rotation matrices
    ``(k, 3, 3)``, root translations ``(k, 3)``, per-bone scales ``(k, B, 3)`` (or ``(k, B, 2)``), global
    scales ``(k,)``. The
    result's arrays have a leading axis of ``k`` (:meth:`PoseState.at` gives one)."""
    return _forward(skel, *(np.asarray(a, float) for a in (angles, rotations, translations,
                                                          axis_scales(skel, scales), global_scales)))


def _forward(skel: Skeleton, angles, root_R, root_t, scales, g) -> PoseState:
    """:func:`forward` for one pose, or for ``k`` with a leading axis on every pose array."""
    batch, B = angles.shape[:-1], skel.n_bones
    N = neutral_rotations(skel)
    J = joint_rotations(skel, angles)
    parents = skel.parents
    levels = skel.depth_levels          # a level at a time: its parents are done
    Q = np.empty(batch + (B, 3, 3))
    roots = levels[0]
    Q[..., roots, :, :] = (root_R[..., None, :, :] @ N[roots]) @ J[..., roots, :, :]
    for bs in levels[1:]:
        Q[..., bs, :, :] = (Q[..., parents[bs], :, :] @ N[bs]) @ J[..., bs, :, :]
    T = Q @ skel.frames                                    # Q Q^T with Q^ = frames^T
    QD = Q * scales[..., None, :]                          # Q diag(s_x, s_par, s_z)
    F = g[..., None, None, None] * (QD @ skel.frames)
    h_rest = skel.heads
    heads = np.empty(batch + (B, 3))
    heads[..., roots, :] = h_rest[roots] + root_t[..., None, :]
    for bs in levels[1:]:
        ps = parents[bs]
        heads[..., bs, :] = heads[..., ps, :] + (F[..., ps, :, :] @ (h_rest[bs] - h_rest[ps])[:, :, None])[..., 0]
    offsets = heads - np.einsum("...bij,bj->...bi", F, h_rest)   # (einsum: the sums' order, to the bit, of before)
    return PoseState(frames=Q, rotations=T, linear=F, heads=heads, offsets=offsets)


def tails(skel: Skeleton, state: PoseState) -> np.ndarray:
    """Posed bone tails ``(B, 3)`` (tails are rigidly bound to their bone)."""
    return np.einsum("bij,bj->bi", state.linear, skel.tails) + state.offsets


# ---------------------------------------------------------------------------------------------------------
# Decomposition: posed frames -> joint angles
# ---------------------------------------------------------------------------------------------------------
def _cardan_zxy(K: np.ndarray) -> np.ndarray:
    """Angles (a, b, c) with ``K = Rz(a) Rx(b) Ry(c)``, b in [-pi/2, pi/2]."""
    b = np.arcsin(np.clip(K[2, 1], -1.0, 1.0))
    c = np.arctan2(-K[2, 0], K[2, 2])
    a = np.arctan2(-K[0, 1], K[1, 1])
    return np.array([a, b, c])


def decompose_joint(J: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Angles of ``J = prod_k Rot(axes[k], theta_k)`` for 1 to 3 mutually orthogonal axes.

    With fewer axes than three the rotation is projected onto the sequence (the missing angles are dropped).
    """
    n = len(axes)
    if n == 0:
        return np.zeros(0)
    if n == 1:
        a = axes[0]
        s = 0.5 * np.dot(a, [J[2, 1] - J[1, 2], J[0, 2] - J[2, 0], J[1, 0] - J[0, 1]])
        c = 0.5 * (np.trace(J) - 1.0)
        return np.array([np.arctan2(s, c)])
    a1, a2 = axes[0], axes[1]
    a3 = axes[2] if n == 3 else np.cross(a1, a2)
    P = np.column_stack([a2, a3, a1])  # e_x -> a2, e_y -> a3, e_z -> a1
    det = np.sign(np.linalg.det(P))
    return det * _cardan_zxy(P.T @ J @ P)[:n]


def angles_from_frames(skel: Skeleton, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles ``(D,)`` and the root rotation vector from posed bone-to-world frames ``(B, 3, 3)``
    (the inverse of :func:`forward`'s articulation; paper 1 eq. 1)."""
    from .rotations import matrix_to_rotvec

    N = neutral_rotations(skel)
    angles = np.zeros(skel.n_dofs)
    root_rotvec = np.zeros(3)
    for b, p in enumerate(skel.parents):
        if p < 0:
            root_rotvec = matrix_to_rotvec(frames[b] @ N[b].T)
            continue
        dofs = skel.dofs_of(b)
        if len(dofs):
            J = N[b].T @ frames[p].T @ frames[b]
            angles[dofs] = decompose_joint(J, skel.dof_axis[dofs])
    return angles, root_rotvec


def with_rest_bend(reference: Skeleton, moved: Skeleton) -> Skeleton:
    """``moved`` (the reference's bones carried to a personal hand: a photo's warp, a shape model's hand) with
    each digit joint's range moved by the angle its rest holds against the ``reference``'s rest (its digits
    straight: :func:`angles_from_frames` of the moved frames), as ``rigging.rest_skeleton`` moves a fitted
    rig's. The joints keep their anatomical ranges (a finger photographed 8 degrees apart is 8 degrees nearer
    its abduction limit), and the controls and presets bend the digits from the anatomical neutral
    (``controls.fitted_angles``), not from the pose the hand was photographed in. Each angle is clipped into
    its range, so the rest stays a pose the joint can take. The wrist, forearm and elbow keep their ranges: the
    controls leave them where they are."""
    frames = np.transpose(moved.frames, (0, 2, 1))          # bone-to-world, as forward's posed frames
    angles, _ = angles_from_frames(reference, frames)
    angles = np.where(reference.digit_dofs, np.clip(angles, reference.dof_min, reference.dof_max), 0.0)
    return replace(moved, dof_min=reference.dof_min - angles, dof_max=reference.dof_max - angles)


# ---------------------------------------------------------------------------------------------------------
# Range limits through unconstrained "dummy" variables (paper 1 ref. 17)
# ---------------------------------------------------------------------------------------------------------
_U_MAX = 1e150  # hypot(1, u) overflows for nothing below this


def from_dummy(u, lo, hi) -> np.ndarray:
    """Map unconstrained ``u`` onto the range: ``theta = mid + half * u / sqrt(1 + u^2)``.

    A smooth, strictly increasing bijection of the real line onto the open interval (lo, hi); in floating
    point its values never leave [lo, hi], whatever ``u`` (infinities and NaN are clamped / rejected).
    """
    u = np.asarray(u, dtype=float)
    if np.isnan(u).any():
        raise ValueError("dummy variable is NaN")
    u = np.clip(u, -_U_MAX, _U_MAX)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    return np.clip(mid + half * (u / np.hypot(1.0, u)), lo, hi)


def dummy_derivative(u, lo, hi) -> np.ndarray:
    """d theta / d u of :func:`from_dummy` (for analytic Jacobians)."""
    u = np.clip(np.asarray(u, dtype=float), -_U_MAX, _U_MAX)
    half = 0.5 * (np.asarray(hi, dtype=float) - np.asarray(lo, dtype=float))
    return half / np.hypot(1.0, u) ** 3


def to_dummy(theta, lo, hi, margin: float = 1e-9) -> np.ndarray:
    """Inverse of :func:`from_dummy`; angles on or outside the range are pulled ``margin`` (relative) inside."""
    theta = np.asarray(theta, dtype=float)
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    r = np.clip((theta - mid) / half, -1.0 + margin, 1.0 - margin)
    return r / np.sqrt(1.0 - r * r)


def clamp_angles(skel: Skeleton, angles) -> np.ndarray:
    return np.clip(np.asarray(angles, dtype=float), skel.dof_min, skel.dof_max)


# ---------------------------------------------------------------------------------------------------------
# Anthropometric scaling groups (paper 1 sec. 2.1, plus per-phalanx factors)
# ---------------------------------------------------------------------------------------------------------
def scale_groups(skel: Skeleton) -> dict[str, tuple[np.ndarray, int]]:
    """Scaling parameters: name -> (bone indices, the bone axes it scales); computed once per skeleton
    (:attr:`Skeleton.scale_groups`)."""
    return skel.scale_groups


def bone_scales(skel: Skeleton, values: dict[str, float]) -> np.ndarray:
    """Per-bone ``(B, 3)`` scaling along the bone axes (:class:`Pose`'s ``scales``) from scaling-group values
    (missing groups are 1)."""
    slots = skel.scale_slots
    unknown = set(values) - set(slots)
    if unknown:
        raise ValueError(f"unknown scaling groups: {sorted(unknown)}")
    s = np.ones(3 * skel.n_bones)
    if not values:
        return s.reshape(-1, 3)
    factors = np.array([float(v) for v in values.values()])
    bad = ~(np.isfinite(factors) & (factors > 0))
    if bad.any():
        name = list(values)[int(np.argmax(bad))]
        raise ValueError(f"scale {name} must be a positive number, got {values[name]}")
    index = [slots[name] for name in values]
    # in the dict's order, factor after factor, as the groups multiply
    np.multiply.at(s, np.concatenate(index), np.repeat(factors, [len(i) for i in index]))
    return s.reshape(-1, 3)


def dof_world_axes(skel: Skeleton, pose: Pose, state: PoseState) -> np.ndarray:
    """World direction ``(D, 3)`` of every DOF's rotation axis in the posed skeleton.

    DOF m of bone j turns everything below j about ``Q_p N_j (prod_{m' < m} Rot(a_m', theta_m')) a_m``
    through the joint centre ``h_j``; so d(point)/d(theta_m) = axis x (point - h_j) for every point bound to
    j's subtree (used for analytic Jacobians).
    """
    N = neutral_rotations(skel)
    root_R = rotvec_to_matrix(pose.root_rotation)
    bones = skel.dof_bone
    parents = skel.parents[bones]
    parent_frames = np.where((parents < 0)[:, None, None], root_R, state.frames[np.maximum(parents, 0)])
    M = parent_frames @ N[bones]                 # the first DOF of a bone turns about M a
    per_dof = axis_angle(skel.dof_axis, np.asarray(pose.angles, float))
    for dofs in skel.dof_ranks[1:]:              # a later one about the axis turned by the earlier ones
        M[dofs] = M[dofs - 1] @ per_dof[dofs - 1]
    return (M @ skel.dof_axis[:, :, None])[:, :, 0]


def scale_picks(skel: Skeleton, groups) -> np.ndarray:
    """``(k, B, 3)``: for each of ``k`` scaling groups, how many times its factor multiplies each bone's
    scaling along each axis (:attr:`Skeleton.scale_slots`), the input of :func:`scale_derivatives`."""
    picks = np.zeros((len(groups), skel.n_bones, 3))
    for c, g in enumerate(groups):
        flat = skel.scale_slots[g]
        np.add.at(picks[c], (flat // 3, flat % 3), 1.0)
    return picks


def scale_derivatives(skel: Skeleton, pose: Pose, state: PoseState, picks) -> tuple[np.ndarray, ...]:
    """Derivatives of the posed bone maps with respect to the logarithms of ``k`` scaling-group factors
    (``picks``: :func:`scale_picks` of the groups): ``dlinear (k, B, 3, 3)``, ``dheads (k, B, 3)`` and
    ``doffsets (k, B, 3)`` (of :class:`PoseState`'s ``linear``, ``heads`` and ``offsets``).

    A factor enters :func:`forward` through ``F_b = g Q_b D_b frames_b``: d/d(log s) of ``D_b`` is the part of
    ``D_b`` that s multiplies, and a bone's head moves with its parent's map, ``h_b = h_p + F_p (h^_b - h^_p)``,
    so the heads' derivatives follow the parents' maps' down the tree (the root's head does not move)."""
    B = skel.n_bones
    diag = axis_scales(skel, pose.scales)                       # D_b's diagonal: (s_x, s_par, s_z)
    dD = picks * diag
    dlinear = pose.global_scale * np.einsum("bij,kbj,bjl->kbil", state.frames, dD, skel.frames)
    dheads = np.zeros((len(picks), B, 3))
    h_rest = skel.heads
    for bs in skel.depth_levels[1:]:
        ps = skel.parents[bs]
        dheads[:, bs] = dheads[:, ps] + np.einsum("kbij,bj->kbi", dlinear[:, ps], h_rest[bs] - h_rest[ps])
    return dlinear, dheads, dheads - np.einsum("kbij,bj->kbi", dlinear, h_rest)


def descendants(skel: Skeleton) -> np.ndarray:
    """``(B, B)`` bool: ``out[j, b]`` when b is j or below it."""
    B = skel.n_bones
    out = np.eye(B, dtype=bool)
    for b in range(B - 1, -1, -1):  # children come after their parents: fill the tree bottom-up
        p = skel.parents[b]
        if p >= 0:
            out[p] |= out[b]
    return out
