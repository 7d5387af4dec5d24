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
                       other, idx, forearm[idx])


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


def _twist(state: PoseState, binding: SkinBinding, w) -> np.ndarray:
    """The linear part of the twisted map (eq. 6) applied to ``w (len(binding.forearm_idx), 3)``, one vector
    per forearm vertex: the radius' rotation followed by ``t`` of the pronation (SLERP from the radius' to
    the ulna's rotation), scaling blended linearly between the two bones."""
    r, u = binding.radius, binding.ulna
    t = binding.twist_t[binding.forearm_idx]
    R_r, R_u = state.rotations[r], state.rotations[u]
    rel = matrix_to_rotvec(R_r.T @ R_u)
    angle = np.linalg.norm(rel)
    a = rel / angle if angle > 1e-15 else np.array([1.0, 0.0, 0.0])
    c, s = np.cos(t * angle)[:, None], np.sin(t * angle)[:, None]
    y = w * c + np.cross(a, w) * s + np.outer(w @ a, a) * (1.0 - c)      # Rot(a, t angle) w
    Sr = state.linear[r]                                                   # = S_r R_r
    Su = state.linear[u] @ R_u.T @ R_r                                     # = S_u R_r
    return (1 - t)[:, None] * (y @ Sr.T) + t[:, None] * (y @ Su.T)


def _twisted(state: PoseState, binding: SkinBinding, v_rest) -> np.ndarray:
    """Positions ``(len(binding.forearm_idx), 3)`` of the forearm vertices under the twisted map."""
    return _twist(state, binding, v_rest[binding.forearm_idx] - binding.pivot) + state.heads[binding.ulna]


def pose_vertices(state: PoseState, binding: SkinBinding, rest_vertices) -> np.ndarray:
    """Posed positions ``(n, 3)`` of rest vertices (eq. 5 with the eq. 6 twist).

    Same maps as :func:`blended_transforms`, applied to vectors rather than built as per-vertex matrices.
    """
    v = np.asarray(rest_vertices, float)
    A = state.affine()
    M = (binding.other @ A.reshape(-1, 12)).reshape(-1, 3, 4)
    out = np.einsum("nij,nj->ni", M[:, :, :3], v) + M[:, :, 3]
    if len(binding.forearm_idx):
        out[binding.forearm_idx] += binding.forearm_w[:, None] * _twisted(state, binding, v)
    return out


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
                       other.tocsr(), keep, forearm[keep])


def pose_parts(state: PoseState, binding: SkinBinding, rest_vertices):
    """Posed vertices and the pieces of the blend, for analytic derivatives.

    Returns ``(v, rows, bones, w, x, x_twist)``: ``v (n, 3)``; for every non-forearm weight entry its
    vertex, bone, weight and the vertex moved rigidly with that bone ``x = F_b v^ + t_b``; and the twisted
    forearm position ``x_twist (len(binding.forearm_idx), 3)`` (weighted by ``binding.forearm_w``).
    """
    v_rest = np.asarray(rest_vertices, float)
    other = binding.other.tocoo()
    rows, bones, w = other.row, other.col, other.data
    x = np.einsum("kij,kj->ki", state.linear[bones], v_rest[rows]) + state.offsets[bones]
    v = np.zeros_like(v_rest)
    np.add.at(v, rows, w[:, None] * x)
    idx = binding.forearm_idx
    x_twist = np.zeros((len(idx), 3))
    if len(idx):
        x_twist = _twisted(state, binding, v_rest)
        v[idx] += binding.forearm_w[:, None] * x_twist
    return v, rows, bones, w, x, x_twist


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
    e.g. from :func:`unpose_vertices`) are given the subject's proportions (bone ``scales (B, 2)`` and the
    global scale) in the rest pose, and everything is centred at the skin's centre of gravity."""
    from .kinematics import Pose, forward, tails

    state = forward(skel, Pose(angles=np.zeros(skel.n_dofs), scales=scales, global_scale=global_scale))
    v = pose_vertices(state, binding, unposed_vertices)
    centre = v.mean(axis=0)
    affine = state.affine()
    affine[:, :, 3] -= centre
    return RestShape(vertices=v - centre, heads=state.heads - centre, tails=tails(skel, state) - centre,
                     affine=affine)
