"""Linear blend skinning (paper 1 eq. 5), the SLERP pronation-supination twist (eq. 6), and inverse
skinning for pose normalisation (sec. 2.4).

A vertex i with rest position ``v^_i`` is posed by its blended affine map
``M_i = sum_b w_ib [F_b | t_b]``, except that the share of the forearm bones (radius + ulna) is replaced by
a *twisted* map: the rotation interpolated by SLERP between the radius and the ulna with a parameter
``t_i`` that grows linearly from 0 at the ulna head (wrist) to 1 at the radius head (elbow), and the
scaling interpolated linearly. In the wrist-rooted tree the radius moves with the hand and the ulna carries
the pronation, so skin at the wrist follows the hand and skin at the elbow follows the elbow, with the twist
spread evenly in between - what eq. 6 describes. The interpolation parameter is a per-vertex constant of the
rest shape, so ``M_i`` depends on the vertex index only and inverse skinning is exact.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from . import naming
from .skeleton import Skeleton
from .kinematics import PoseState
from .rotations import matrix_to_rotvec


@dataclass(frozen=True, eq=False)
class SkinBinding:
    """Weights ``(n, B)`` CSR over the skeleton's bones, and the twist parameter ``twist_t (n,)`` in [0, 1]."""

    weights: sp.csr_matrix
    twist_t: np.ndarray
    radius: int
    ulna: int
    pivot: np.ndarray  # rest ulna head, the point on the pronation axis both forearm bones share
    # derived once at bind time: weights of the other bones, and the forearm share of each vertex
    other: sp.csr_matrix = None
    forearm_idx: np.ndarray = None
    forearm_w: np.ndarray = None
    rest: np.ndarray = None     # (n, 3) a copy of the rest vertices bound (the key of :attr:`bound_plan`)

    @cached_property
    def blend_layout(self) -> "BlendLayout":
        """Sparsity of the blend matrix of :func:`pose_vertices` (it depends on the weights only)."""
        return _blend_layout(self)

    @cached_property
    def offset_layout(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(indices, indptr, rows)`` of the matrix that poses rest-space offsets by the bones' share of the
        blend (:func:`pose_vertices` with ``offsets``): three entries ``w_ib off_i`` per weight, at columns
        ``4 b + (0 .. 2)``; ``rows`` the vertex of each weight."""
        o = self.other
        rows = np.repeat(np.arange(o.shape[0]), np.diff(o.indptr))
        indices = (4 * o.indices[:, None] + np.arange(3)).ravel().astype(o.indices.dtype)
        return indices, (3 * o.indptr).astype(o.indptr.dtype), rows

    @cached_property
    def bound_plan(self) -> "PosePlan":
        """:func:`pose_plan` of the bound rest vertices, built on first use (posing them again and again is
        the common case: a fit, an animation, the add-on's controls)."""
        return pose_plan(self, self.rest)


@dataclass(frozen=True, eq=False)
class BlendLayout:
    """Where the entries of the blend matrix go: ``indptr``/``indices`` of the CSR ``(n, 4 B + f)`` matrix,
    ``other_slots (K, 4)`` the positions of the four entries of each entry of ``binding.other`` (in its CSR
    order), ``forearm_slots (f,)`` the position of each forearm vertex's entry, ``other_rows (K,)`` the vertex
    of each entry of ``binding.other``."""

    indptr: np.ndarray
    indices: np.ndarray
    other_slots: np.ndarray
    forearm_slots: np.ndarray
    other_rows: np.ndarray


@dataclass(frozen=True, eq=False)
class PosePlan:
    """What :func:`pose_vertices` needs of a set of rest vertices: the ``blend`` matrix and the forearm
    vertices' rest offsets from the pivot as coordinate rows ``forearm_rows (3, f)``."""

    blend: sp.csr_matrix
    forearm_rows: np.ndarray


def _blend_layout(binding: SkinBinding) -> BlendLayout:
    o = binding.other
    n, B = o.shape
    f = len(binding.forearm_idx)
    per_row = np.diff(o.indptr)
    is_forearm = np.zeros(n, np.int64)
    is_forearm[binding.forearm_idx] = 1
    indptr = np.concatenate([[0], np.cumsum(4 * per_row + is_forearm)])
    other_rows = np.repeat(np.arange(n), per_row)
    within = np.arange(o.nnz) - o.indptr[other_rows]                    # rank of each entry in its row
    other_slots = (indptr[other_rows] + 4 * within)[:, None] + np.arange(4)
    forearm_slots = indptr[binding.forearm_idx + 1] - 1                   # last in its row
    index_type = np.int32 if 4 * B + f < 2 ** 31 and indptr[-1] < 2 ** 31 else np.int64
    indices = np.empty(indptr[-1], index_type)
    indices[other_slots] = 4 * o.indices[:, None] + np.arange(4)
    indices[forearm_slots] = 4 * B + np.arange(f)
    return BlendLayout(indptr.astype(index_type), indices, other_slots, forearm_slots, other_rows)


def pose_plan(binding: SkinBinding, rest_vertices) -> PosePlan:
    """The blend matrix of :func:`pose_vertices` for rest vertices ``(n, 3)``.

    Row i holds ``w_ib [v_i, 1]`` at columns ``4 b + (0 .. 3)`` for every bone b other than the forearm's, and
    the forearm share of vertex i at column ``4 B + j`` when it is the j-th forearm vertex; the matrix times
    the stacked bone maps and twisted forearm positions is the posed skin.
    """
    v = np.asarray(rest_vertices, float)
    lay = binding.blend_layout
    o = binding.other
    data = np.empty(len(lay.indices))
    w = o.data[:, None]
    data[lay.other_slots[:, :3]] = w * np.take(v, lay.other_rows, axis=0)
    data[lay.other_slots[:, 3]] = o.data
    data[lay.forearm_slots] = binding.forearm_w
    blend = sp.csr_matrix((data, lay.indices, lay.indptr), shape=(len(v), 4 * o.shape[1] + len(binding.forearm_idx)))
    rows = np.ascontiguousarray((np.take(v, binding.forearm_idx, axis=0) - binding.pivot).T)
    return PosePlan(blend, rows)


def twist_parameter(skel: Skeleton, rest_vertices) -> np.ndarray:
    """``t_i`` of eq. 6: position of each rest vertex along the ulna-head-to-radius-head axis, in [0, 1]."""
    u = skel.bone(naming.ULNA)
    start = skel.heads[u]                                   # ulna head, on the pronation axis
    axis_world = skel.frames[u].T @ skel.dof_axis[skel.dofs_of(u)[0]]   # points distally
    end_len = np.dot(skel.tails[u] - start, -axis_world)     # the ulna bone ends at the radius head
    return np.clip((np.asarray(rest_vertices) - start) @ (-axis_world) / end_len, 0.0, 1.0)


def bind(skel: Skeleton, rest_vertices, weights) -> SkinBinding:
    w = sp.csr_matrix(weights)
    if w.shape != (len(rest_vertices), skel.n_bones):
        raise ValueError(f"weights must be ({len(rest_vertices)}, {skel.n_bones}), got {w.shape}")
    r, u = skel.bone(naming.RADIUS), skel.bone(naming.ULNA)
    forearm = np.asarray(w[:, [r, u]].sum(axis=1)).ravel()
    keep = np.ones(skel.n_bones)
    keep[[r, u]] = 0.0
    other = (w @ sp.diags(keep)).tocsr()
    other.eliminate_zeros()
    idx = np.flatnonzero(forearm > 0)
    return SkinBinding(w, twist_parameter(skel, rest_vertices), r, u, skel.heads[u].copy(),
                       other, idx, forearm[idx], np.array(rest_vertices, float))


def blended_transforms(state: PoseState, binding: SkinBinding) -> np.ndarray:
    """Per-vertex affine maps ``(n, 3, 4)``: the same maps :func:`pose_vertices` applies."""
    A = state.affine()                                 # (B, 3, 4)
    M = (binding.other @ A.reshape(-1, 12)).reshape(-1, 3, 4)
    idx = binding.forearm_idx
    if len(idx):
        # the twisted map is affine, x -> L (x - pivot) + head of the ulna: its columns are L of the axes
        lin = np.stack([_twist(state, binding, np.broadcast_to(e, (len(idx), 3))) for e in np.eye(3)], axis=2)
        off = state.heads[binding.ulna] - np.einsum("nij,j->ni", lin, binding.pivot)
        M[idx] += binding.forearm_w[:, None, None] * np.concatenate([lin, off[:, :, None]], axis=2)
    return M


def _twist_rows(state: PoseState, binding: SkinBinding, w) -> np.ndarray:
    """The linear part of the twisted map (eq. 6) applied to coordinate rows ``w (3, f)``, one vector per
    forearm vertex: the radius' rotation followed by ``t`` of the pronation (SLERP from the radius' to the
    ulna's rotation), scaling blended linearly between the two bones.

    With ``K`` the cross-product matrix of the pronation axis ``a``, the rotation by ``t angle`` is
    ``R_t = I + sin(t angle) K + (1 - cos(t angle)) K^2`` (Rodrigues) and the map is
    ``((1 - t) S_r + t S_u) R_t = S_r R_t + t (S_u - S_r) R_t``. Rows ``(3, f)`` rather than ``(f, 3)``, so
    that every per-vertex product runs over long contiguous rows.
    """
    Sr, Su = _twist_scalings(state, binding)
    return _twist_blend(binding, Sr, Su, _twist_turned(state, binding, w))


def _twist_scalings(state: PoseState, binding: SkinBinding) -> tuple[np.ndarray, np.ndarray]:
    """``(S_r R_r, S_u R_r)``: the two bones' scalings in the radius' rotated frame (:func:`_twist_rows`)."""
    r, u = binding.radius, binding.ulna
    R_r, R_u = state.rotations[r], state.rotations[u]
    return state.linear[r], state.linear[u] @ R_u.T @ R_r


def _twist_turned(state: PoseState, binding: SkinBinding, w) -> np.ndarray:
    """``R_t w`` of :func:`_twist_rows`, rows ``(3, f)``: the pronation's share of each forearm vertex (it
    depends on the bones' rotations only, not on their scales)."""
    t = np.take(binding.twist_t, binding.forearm_idx)
    R_r, R_u = state.rotations[binding.radius], state.rotations[binding.ulna]
    rel = matrix_to_rotvec(R_r.T @ R_u)
    angle = np.linalg.norm(rel)
    a = rel / angle if angle > 1e-15 else np.array([1.0, 0.0, 0.0])
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    phi = t * angle
    one_minus_cos = np.cos(phi)
    np.subtract(1.0, one_minus_cos, out=one_minus_cos)
    Kw = K @ w
    y = K @ Kw                                                             # R_t w, built in place
    y *= one_minus_cos
    Kw *= np.sin(phi)
    y += Kw
    y += w
    return y


def _twist_blend(binding: SkinBinding, Sr, Su, y) -> np.ndarray:
    """``S_r y + t (S_u - S_r) y`` for turned rows ``y (3, f)`` (:func:`_twist_rows`); with ``Sr``, ``Su``
    stacked ``(k, 3, 3)`` (derivatives of the scalings, say) it gives ``(k, 3, f)``."""
    t = np.take(binding.twist_t, binding.forearm_idx)
    out = Sr @ y
    d = (Su - Sr) @ y
    d *= t
    out += d
    return out


def _twist(state: PoseState, binding: SkinBinding, w) -> np.ndarray:
    """:func:`_twist_rows` for vectors ``w (len(binding.forearm_idx), 3)``."""
    return _twist_rows(state, binding, np.asarray(w, float).T).T


def pose_vertices(state: PoseState, binding: SkinBinding, rest_vertices, offsets=None, moved=None) -> np.ndarray:
    """Posed positions ``(n, 3)`` of rest vertices (eq. 5 with the eq. 6 twist), plus rest-space ``offsets
    (n, 3)`` when given (shape keys: the posed ``rest_vertices + offsets``; ``moved`` the indices of the
    vertices whose offsets are not zero, when the caller knows them).

    Same maps as :func:`blended_transforms`, applied to vectors rather than built as per-vertex matrices:
    ``sum_b w_ib (F_b v_i + t_b) = sum_(b, c) (w_ib [v_i, 1]_c) [F_b | t_b]_(:, c)``, so the posed skin is one
    sparse product, :func:`pose_plan`'s blend matrix times the ``(4 B, 3)`` stacked bone maps and the twisted
    forearm positions. The plan of the bound rest vertices is kept on the binding; other rest vertices get
    theirs built for the call. Offsets of the bound rest vertices are posed by the blend's linear part (LBS is
    affine in the rest position: the forearm's share through its twisted rows, the other bones' by their maps
    ``F_b``) and added to the kept plan's product, which costs far less than a plan of their own.
    """
    v = np.asarray(rest_vertices, float)
    bound = binding.rest is not None and v.shape == binding.rest.shape and np.array_equal(v, binding.rest)
    if offsets is not None and not bound:
        v = v + np.asarray(offsets, float)
    plan = binding.bound_plan if bound else pose_plan(binding, v)
    blend, forearm_rows = plan.blend, plan.forearm_rows
    shift = offsets is not None and bound
    if shift:
        off = np.asarray(offsets, float)
        forearm_rows = forearm_rows + np.take(off, binding.forearm_idx, axis=0).T
    B4 = 4 * binding.other.shape[1]
    stacked = np.empty((blend.shape[1], 3))
    stacked[:B4] = state.affine().transpose(0, 2, 1).reshape(-1, 3)       # row 4 b + c: column c of [F_b | t_b]
    if len(binding.forearm_idx):
        twisted = _twist_rows(state, binding, forearm_rows)
        twisted += state.heads[binding.ulna][:, None]
        stacked[B4:] = twisted.T
    posed = blend @ stacked
    if shift:
        # the offsets' share of the bones' part, sum_b w_ib F_b off_i (the forearm's is in the twisted rows):
        # for a few moved vertices their blended linear maps, else the blend's coordinate entries with
        # w_ib off_i in place of w_ib v_i
        if moved is not None:
            M = (binding.other[moved] @ state.linear.reshape(-1, 9)).reshape(-1, 3, 3)
            posed[moved] += np.einsum("nij,nj->ni", M, np.take(off, moved, axis=0))
        else:
            indices, indptr, rows = binding.offset_layout
            data = (binding.other.data[:, None] * np.take(off, rows, axis=0)).ravel()
            posed += sp.csr_matrix((data, indices, indptr), shape=(len(off), B4)) @ stacked[:B4]
    return posed


def unpose_vertices(state: PoseState, binding: SkinBinding, posed_vertices) -> np.ndarray:
    """Inverse skinning: rest-pose positions of posed vertices in the same topology (sec. 2.4)."""
    M = blended_transforms(state, binding)
    return np.linalg.solve(M[:, :, :3], (np.asarray(posed_vertices) - M[:, :, 3])[:, :, None])[:, :, 0]


def subset(binding: SkinBinding, idx) -> SkinBinding:
    """The binding of a subset of vertices (rows ``idx``), for posing only those."""
    idx = np.asarray(idx)
    w = binding.weights[idx]
    other = binding.other[idx]
    forearm = np.asarray(w[:, [binding.radius, binding.ulna]].sum(axis=1)).ravel()
    keep = np.flatnonzero(forearm > 0)
    return SkinBinding(w.tocsr(), binding.twist_t[idx], binding.radius, binding.ulna, binding.pivot,
                       other.tocsr(), keep, forearm[keep], None if binding.rest is None else binding.rest[idx])


@dataclass(frozen=True, eq=False)
class BoneSums:
    """A fixed set of rest points laid out for posing them many times with derivatives (the registration's
    LM): for each bone b that carries some of them (the forearm's twisted share apart), the weights ``w_ib``
    and the weighted rest points ``(w v)_ib = w_ib v_i``, zero where b does not carry point i.

    Bone b's share of the blend, ``w_ib (F_b v_i + t_b) = F_b (w v)_ib + t_b w_ib``, is then one batched
    3 x 4 product per pose (:meth:`parts`), the posed points one matrix product for many poses at once
    (:meth:`posed`), and the sums over the bones below a joint that an analytic Jacobian needs are sums of
    those shares.
    """

    binding: SkinBinding      # of the m points (:func:`subset`)
    rest: np.ndarray          # (m, 3)
    bones: np.ndarray         # (nb,) the bones with weight on the points, ascending
    w: np.ndarray             # (nb, m)
    stacked: np.ndarray       # (4 nb, m): per bone its weighted rest points (3 rows), then its weights: the
    #                           rows that the columns of [F_b | t_b] multiply

    @classmethod
    def of(cls, binding: SkinBinding, rest_vertices) -> "BoneSums":
        rest = np.asarray(rest_vertices, float)
        other = binding.other.tocoo()
        other.sum_duplicates()              # one entry per (point, bone)
        bones, entry_bone = np.unique(other.col, return_inverse=True)
        w = np.zeros((len(bones), len(rest)))
        w[entry_bone, other.row] = other.data
        wv = w[:, None, :] * rest.T[None]
        stacked = np.concatenate([wv, w[:, None]], axis=1).reshape(4 * len(bones), len(rest))
        return cls(binding, rest, bones, w, stacked)

    def posed(self, states) -> np.ndarray:
        """``(k, m, 3)``: the points posed by each of ``k`` pose states (a list, or one
        :func:`..kinematics.forward_many` result), their bones' shares in one matrix product (what
        :func:`pose_vertices` gives, for many poses at once)."""
        if isinstance(states, PoseState):
            if states.linear.ndim != 4:
                raise ValueError("BoneSums.posed takes a list of pose states or one forward_many result")
            affine = states.affine()[:, self.bones]
        else:
            affine = np.stack([st.affine()[self.bones] for st in states])              # (k, nb, 3, 4)
        v = self._blend(affine)
        b = self.binding
        if len(b.forearm_idx):
            if isinstance(states, PoseState):             # (one state each only where the forearm needs it)
                states = [states.at(i) for i in range(len(affine))]
            for out, st in zip(v, states):
                out[b.forearm_idx] += b.forearm_w[:, None] * self._twisted(st)
        return v

    def _blend(self, affine) -> np.ndarray:
        """``(k, m, 3)``: the bones' shares of the points for ``k`` sets of their maps ``(k, nb, 3, 4)``, one
        matrix product (the forearm's twisted share apart)."""
        k, nb = affine.shape[:2]
        v = (affine.transpose(0, 2, 1, 3).reshape(3 * k, 4 * nb) @ self.stacked).reshape(k, 3, -1)
        return v.transpose(0, 2, 1)

    @cached_property
    def forearm_rows(self) -> np.ndarray:
        """``(3, f)``: the forearm points' rest offsets from the pivot, as the twisted map takes them."""
        b = self.binding
        return np.ascontiguousarray((np.take(self.rest, b.forearm_idx, axis=0) - b.pivot).T)

    def _twisted(self, state: PoseState) -> np.ndarray:
        """``(f, 3)``: the forearm points under the twisted map (eq. 6, :func:`_twist_rows`), placed at the
        ulna's head."""
        return _twist_rows(state, self.binding, self.forearm_rows).T + state.heads[self.binding.ulna]

    @cached_property
    def total(self) -> np.ndarray:
        """``(m,)``: each point's weights summed, the forearm's share with them (1 for a normalised binding)."""
        t = self.w.sum(axis=0)
        t[self.binding.forearm_idx] += self.binding.forearm_w
        return t

    def derivatives(self, state: PoseState, dlinear, dheads, doffsets) -> np.ndarray:
        """``(k, m, 3)``: the points' derivatives for ``k`` derivatives of the bone maps about ``state``,
        ``dlinear (k, B, 3, 3)``, ``dheads`` and ``doffsets (k, B, 3)`` (:func:`..kinematics.scale_derivatives`)
        with the rotations held: the blend is linear in the maps, and the twisted forearm map in its two
        scalings and the ulna's head."""
        dv = self._blend(np.concatenate([dlinear[:, self.bones], doffsets[:, self.bones, :, None]], axis=3))
        b = self.binding
        if len(b.forearm_idx):
            # (S_u R_r's derivative as dS_u (R_u^T R_r): the grouping the fits were measured with)
            turn = state.rotations[b.ulna].T @ state.rotations[b.radius]
            d = _twist_blend(b, dlinear[:, b.radius], dlinear[:, b.ulna] @ turn,
                             _twist_turned(state, b, self.forearm_rows))
            d += dheads[:, b.ulna][:, :, None]
            dv[:, b.forearm_idx] += b.forearm_w[:, None] * d.transpose(0, 2, 1)
        return dv

    def parts(self, state: PoseState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(v (m, 3), share (nb, 3, m), x_twist (f, 3))``: the posed points; each bone's share of them (the
        sum of its weight entries' ``w x`` with ``x = F_b v^ + t_b``, the point moved rigidly with the bone); and
        the twisted forearm positions of ``binding.forearm_idx`` (weighted by ``binding.forearm_w`` in ``v``)."""
        share = state.affine()[self.bones] @ self.stacked.reshape(len(self.bones), 4, -1)
        v = share.sum(axis=0).T
        b = self.binding
        x_twist = np.zeros((len(b.forearm_idx), 3))
        if len(b.forearm_idx):
            x_twist = self._twisted(state)
            v[b.forearm_idx] += b.forearm_w[:, None] * x_twist
        return v, share, x_twist


@dataclass(frozen=True, eq=False)
class RestShape:
    """A subject's shape in the rest pose (paper 1 sec. 2.4), centred at the skin's centre of gravity.

    ``vertices (n, 3)`` the skin in reference topology; ``heads``/``tails (B, 3)`` its skeleton; ``affine
    (B, 3, 4)`` the map ``[F_b | t_b]`` of each bone from the reference's rest to this shape's rest (it carries
    the bone meshes along). Millimetres.
    """

    vertices: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    affine: np.ndarray

    def skeleton_vector(self) -> np.ndarray:
        """``(B, 18)``: head, tail and the 12 affine entries of each bone (the layout of the shape model)."""
        return np.concatenate([self.heads, self.tails, self.affine.reshape(len(self.heads), 12)], axis=1)


def rest_shape(skel: Skeleton, binding: SkinBinding, unposed_vertices, scales, global_scale) -> RestShape:
    """Pose normalisation's last step: skin vertices unposed to the reference rest (``unposed_vertices``,
    e.g. from :func:`unpose_vertices`) are given the subject's proportions (bone ``scales``, as
    :class:`.kinematics.Pose` has them, and the global scale) in the rest pose, and everything is centred at
    the skin's centre of gravity."""
    from .kinematics import Pose, forward, tails

    state = forward(skel, Pose(angles=np.zeros(skel.n_dofs), scales=scales, global_scale=global_scale))
    v = pose_vertices(state, binding, unposed_vertices)
    centre = v.mean(axis=0)
    affine = state.affine()
    affine[:, :, 3] -= centre
    return RestShape(vertices=v - centre, heads=state.heads - centre, tails=tails(skel, state) - centre,
                     affine=affine)
