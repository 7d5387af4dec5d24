"""Skin weights by heat diffusion (Baran and Popovic 2007, "Automatic rigging and animation of 3D
characters"), for any triangle mesh and any skeleton of line segments.

For each bone b the weights w_b solve the heat equilibrium ``(-Delta + H) w_b = H p_b`` on the surface:
``Delta`` is the cotangent Laplace-Beltrami operator, ``H = diag(c / d_i^2)`` with ``d_i`` the distance from
vertex i to its nearest *visible* bone, ``p_b`` is 1 where b is that bone (shared equally on ties). We use
``c = 1`` as Baran and Popovic do. Multiplying by the lumped mass matrix gives the symmetric system
``(L + M H) w_b = M H p_b``, whose every term is invariant under scaling the mesh and skeleton together, so
the weights do not depend on units. With clamped (non-negative) cotangents the system matrix is an
M-matrix, so the weights are non-negative and sum to one without any clipping.

Robustness, where Blender's automatic weights fail: duplicate vertices are welded first, degenerate
triangles dropped; each connected piece (a ring, a nail shell) that sees no bone is bound to its nearest
bones regardless of visibility; isolated vertices take the nearest bone directly.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import splu

from .errors import MeshError, SkeletonError
from .geometry import vertex_normals

HEAT_C = 1.0              # Baran & Popovic's constant
VISIBILITY_COS = -0.2     # a bone is "visible" when it lies behind the surface (normal check)
TIE_TOLERANCE = 1.0001    # bones this close to the nearest one share it
PRUNE_BELOW = 2e-3        # drop smaller weights and renormalise, so weights stay local and sparse
NEAR_FACTOR = 1.5         # bones up to this multiple of the nearest bone's distance may share a vertex
ADJACENT_FACTOR = 3.0     # ... and the nearest bone's parent and children up to this multiple
WELD_RELATIVE = 1e-7      # duplicate-vertex tolerance relative to the mesh's size
ISLAND_VERTICES = 0.5     # a loose piece with fewer vertices than half the largest piece ...
ISLAND_SIZE = 0.25        # ... and smaller than this share of the mesh's size is an accessory (ring, nail)


def _check_mesh(vertices, faces):
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise MeshError(f"vertices must be a non-empty (n, 3) array, got shape {v.shape}")
    if not np.isfinite(v).all():
        raise MeshError("the mesh has NaN or infinite vertex coordinates")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"faces must be an (m, 3) array of triangles, got shape {f.shape}")
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise MeshError("faces refer to vertices that do not exist")
    return v, f.astype(np.int64)


def segment_distances(points, heads, tails):
    """Distances ``(n, B)`` and closest points ``(n, B, 3)`` from points to bone segments."""
    ab = tails - heads
    denom = np.maximum(np.einsum("bi,bi->b", ab, ab), 1e-300)
    t = np.clip(np.einsum("nbi,bi->nb", points[:, None, :] - heads[None], ab) / denom, 0.0, 1.0)
    closest = heads[None] + t[:, :, None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2), closest


def _bone_distances(points, normals, heads, tails):
    """Distances ``(n, B)`` from points to bone segments (as :func:`segment_distances`) and the dot products
    ``(n, B)`` of each point's normal with the vector from the bone's closest point to the point (positive:
    the bone lies behind the surface); bone by bone on coordinate rows, so no ``(n, B, 3)`` array is made."""
    p = np.ascontiguousarray(np.asarray(points, float).T)                      # (3, n)
    nrm = np.ascontiguousarray(np.asarray(normals, float).T)
    n, B = p.shape[1], len(heads)
    dist, dot = np.empty((B, n)), np.empty((B, n))
    r, t = np.empty_like(p), np.empty(n)
    for b in range(B):
        ab = tails[b] - heads[b]
        np.subtract(p, heads[b][:, None], out=r)
        np.dot(ab, r, out=t)
        t /= max(float(ab @ ab), 1e-300)
        np.clip(t, 0.0, 1.0, out=t)
        r -= ab[:, None] * t                                # point minus its closest point on the bone
        np.sqrt(np.einsum("in,in->n", r, r), out=dist[b])
        np.einsum("in,in->n", r, nrm, out=dot[b])
    return np.ascontiguousarray(dist.T), np.ascontiguousarray(dot.T)


def cotangent_laplacian(v, f):
    """Symmetric positive semi-definite Laplacian with clamped cotangent weights, and lumped areas."""
    n = len(v)
    corner = [np.take(v, f[:, k], axis=0) for k in range(3)]
    areas2 = np.linalg.norm(np.cross(corner[1] - corner[0], corner[2] - corner[0]), axis=1)
    safe = np.maximum(areas2, 1e-300)
    rows, cols, vals = [], [], []
    for (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):  # angle at k, opposite edge (i, j)
        pi, pj, pk = corner[i], corner[j], corner[k]
        cot = np.einsum("ij,ij->i", pi - pk, pj - pk) / safe
        w = 0.5 * np.maximum(cot, 0.0)
        rows += [f[:, i], f[:, j]]
        cols += [f[:, j], f[:, i]]
        vals += [w, w]
    W = sp.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
    # a tiny graph-Laplacian term keeps pieces connected where every cotangent is zero (needle triangles):
    # W holds an entry (explicit zeros too) for both directions of every edge, the pattern of that term
    G = W.copy()
    G.data[:] = 1.0
    W = W + 1e-6 * G
    L = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W
    # lumped areas, added corner by corner as np.add.at would
    mass = np.bincount(f.T.ravel(), np.tile(areas2 / 6.0, 3), minlength=n)
    return L.tocsr(), mass


def _weld(key):
    """``(rep, inverse)`` of the distinct rows of an integer ``key (n, 3)``, as ``np.unique(key, axis=0,
    return_index=True, return_inverse=True)`` gives them (rows in lexicographic order, each represented by its
    first occurrence), by a stable lexicographic sort of the columns."""
    order = np.lexsort(key.T[::-1])
    sorted_key = key[order]
    new = np.ones(len(key), bool)
    new[1:] = (sorted_key[1:] != sorted_key[:-1]).any(axis=1)
    group = np.cumsum(new) - 1
    inverse = np.empty(len(key), np.int64)
    inverse[order] = group
    return order[new], inverse


def _falloff(x, start, end):
    """1 below ``start``, 0 above ``end``, smoothstep in between."""
    t = np.clip((x - start) / (end - start), 0.0, 1.0)
    return 1.0 - t * t * (3.0 - 2.0 * t)


def tree_adjacency(parents, deform) -> np.ndarray:
    """``(B, B)`` bool: bones equal or parent/child once non-deforming bones are contracted away."""
    parents = np.asarray(parents)
    B = len(parents)
    adj = np.eye(B, dtype=bool)
    for b in range(B):
        if not deform[b]:
            continue
        p = parents[b]
        while p >= 0 and not deform[p]:
            p = parents[p]
        if p >= 0:
            adj[b, p] = adj[p, b] = True
    # bones whose nearest deforming ancestor is missing (siblings under a non-deforming root) are adjacent
    roots = [b for b in range(B) if deform[b] and not _has_deform_ancestor(parents, deform, b)]
    for a in roots:
        for b in roots:
            adj[a, b] = True
    return adj


def _bind_islands(v, f, label, W, size):
    """Small loose pieces (a ring, a nail shell) move rigidly with the skin under them: every vertex of
    such a piece takes the weights of the main surface at the point nearest the piece's centroid (a ring's
    centroid lies on its finger's axis, a nail's just above its fingertip)."""
    from .geometry import MeshQuery

    face_label = label[f[:, 0]]
    counts = np.bincount(label[np.unique(f)], minlength=label.max() + 1)
    big = counts.max()
    islands = [c for c in np.unique(face_label)
               if counts[c] < ISLAND_VERTICES * big
               and np.linalg.norm(np.ptp(v[label == c], axis=0)) < ISLAND_SIZE * size]
    if not islands:
        return W
    main_faces = f[~np.isin(face_label, islands)]
    query = MeshQuery(v, main_faces)
    for c in islands:
        members = label == c
        _, _, fid, bary = query.closest(v[members].mean(axis=0, keepdims=True))
        W[members] = bary[0] @ W[main_faces[fid[0]]]
    return W


def _has_deform_ancestor(parents, deform, b):
    p = parents[b]
    while p >= 0:
        if deform[p]:
            return True
        p = parents[p]
    return False


SIZE_RATIO = (0.05, 20.0)     # skeleton extent over mesh extent: outside, one of the two has the wrong units


def heat_weights(vertices, faces, heads, tails, deform=None, parents=None, prune_below: float = PRUNE_BELOW):
    """Skin weights ``(n, B)`` (scipy CSR) for a mesh and bone segments ``heads``/``tails (B, 3)``.

    ``deform (B,)`` marks the bones that may receive weight (default all). With ``parents (B,)`` (-1 for
    roots) a vertex keeps weight only from bones next to its nearest bone in the tree, or nearly as near
    as it (``NEAR_FACTOR``): heat diffusion alone leaks a percent or two across the finger webs, which moves
    a neighbouring finger visibly when one finger curls. Rows sum to 1, entries are in [0, 1]. Raises
    :class:`MeshError` / :class:`SkeletonError` with a reason for unusable input.
    """
    v, f = _check_mesh(vertices, faces)
    heads = np.asarray(heads, float)
    tails = np.asarray(tails, float)
    if heads.ndim != 2 or heads.shape[1] != 3 or heads.shape != tails.shape or len(heads) == 0:
        raise SkeletonError("bones must be given as matching (B, 3) head and tail arrays")
    if not (np.isfinite(heads).all() and np.isfinite(tails).all()):
        raise SkeletonError("bone heads or tails are NaN or infinite")
    B = len(heads)
    deform = np.ones(B, bool) if deform is None else np.asarray(deform, bool)
    if not deform.any():
        raise SkeletonError("no bone is marked as deforming")
    lo, hi = v.min(0), v.max(0)
    size = float(np.linalg.norm(hi - lo))
    if size <= 0:
        raise MeshError("the mesh has zero size")
    bones_size = float(np.linalg.norm(np.ptp(np.concatenate([heads, tails]), axis=0)))
    if not SIZE_RATIO[0] <= bones_size / size <= SIZE_RATIO[1]:
        raise SkeletonError(f"the skeleton is {bones_size / size:.3g} times the size of the mesh: check that both are "
                            f"in the same units")
    grow = 0.1 * size
    samples = heads[:, None] + np.linspace(0, 1, 5)[None, :, None] * (tails - heads)[:, None]
    near = ((samples >= lo - grow) & (samples <= hi + grow)).all(axis=2).any(axis=1) & deform
    if not near.any():
        raise SkeletonError("no bone lies in or near the mesh: check that the skeleton and the mesh use the "
                            "same units and frame")
    active = np.flatnonzero(near)

    # weld duplicates, drop degenerate triangles
    rep, inverse = _weld(np.round((v - lo) / (WELD_RELATIVE * size)).astype(np.int64))
    wv = v[rep]
    wf = inverse[f]
    ok = (wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 0] != wf[:, 2])
    area2 = np.linalg.norm(np.cross(wv[wf[:, 1]] - wv[wf[:, 0]], wv[wf[:, 2]] - wv[wf[:, 0]]), axis=1)
    ok &= area2 > (1e-12 * size * size)
    wf = wf[ok]
    n = len(wv)

    normals = vertex_normals(wv, wf)
    dist, dot = _bone_distances(wv, normals, heads[active], tails[active])
    dist = np.maximum(dist, 1e-9 * size)
    visible = dot / dist >= VISIBILITY_COS

    def nearest(mask):
        d = np.where(mask, dist, np.inf)
        dmin = d.min(axis=1)
        P = (d <= dmin[:, None] * TIE_TOLERANCE) & np.isfinite(d)
        P = P / np.maximum(P.sum(axis=1, keepdims=True), 1)
        return dmin, P

    dmin, P = nearest(visible)
    has = np.isfinite(dmin)
    L, mass = cotangent_laplacian(wv, wf)
    _, label = connected_components(L != 0, directed=False)
    blind = None      # nearest bones ignoring visibility, computed once when first needed
    in_face = np.zeros(n, bool)
    in_face[wf.ravel()] = True
    # pieces that see no bone (a ring's inside, a shell): bind them to their nearest bones
    for c in np.unique(label[in_face]):
        members = label == c
        if not (has & members & in_face).any():
            blind = blind or nearest(np.ones_like(visible))
            P[members], dmin[members] = blind[1][members], blind[0][members]
            has[members] = True
    H = np.where(has & in_face, HEAT_C / np.where(has, dmin, 1.0) ** 2, 0.0)
    MH = mass * H

    W = np.zeros((n, len(active)))
    solve_rows = np.flatnonzero(in_face)
    A = (L + sp.diags(MH))[solve_rows][:, solve_rows].tocsc()
    # A is symmetric positive definite: SuperLU's symmetric mode (a minimum-degree ordering of A + A^T, the
    # diagonal as pivots) fills in a fraction of what the default column ordering does
    lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
    rhs = MH[solve_rows, None] * P[solve_rows]
    cols = np.flatnonzero(np.abs(rhs).sum(axis=0) > 0)
    if len(cols):
        W[np.ix_(solve_rows, cols)] = lu.solve(np.asfortranarray(rhs[:, cols]))      # SuperLU solves columns
    loose = ~in_face
    if loose.any():  # isolated vertices: nearest bone regardless of visibility
        blind = blind or nearest(np.ones_like(visible))
        W[loose] = blind[1][loose]
    # locality (soft, so weights stay continuous): a bone keeps its heat where it is nearly as near as the
    # nearest bone, and the nearest bone's parent and children a little farther out; every other entry of
    # the factor is 0, so it is evaluated only where the ratio of distances is below the largest cut-off
    ratio = dist / dist.min(axis=1, keepdims=True)
    cut = NEAR_FACTOR + 1.0 if parents is None else max(NEAR_FACTOR + 1.0, ADJACENT_FACTOR + 1.5)
    row, col = np.nonzero(ratio < cut)
    r = ratio[row, col]
    factor = _falloff(r, NEAR_FACTOR, NEAR_FACTOR + 1.0)
    if parents is not None:
        adj = tree_adjacency(parents, deform)[np.ix_(active, active)]
        nearest_bone = np.argmin(dist, axis=1)
        factor = np.maximum(factor, adj[nearest_bone[row], col] * _falloff(r, ADJACENT_FACTOR, ADJACENT_FACTOR + 1.5))
    local = np.zeros_like(W)
    local[row, col] = np.maximum(W[row, col], 0.0) * factor
    local /= np.maximum(local.sum(axis=1, keepdims=True), 1e-300)
    local[local < prune_below] = 0.0
    local /= np.maximum(local.sum(axis=1, keepdims=True), 1e-300)
    local = sp.csr_matrix(_bind_islands(wv, wf, label, local, size))
    # back to every input vertex (duplicates share their weld's row) and every bone
    return sp.csr_matrix((local.data, active[local.indices], local.indptr), shape=(n, B))[inverse]


def separate_digits(weights, skel) -> sp.csr_matrix:
    """Skin weights in which every vertex follows the phalanges of one digit at most.

    Heat diffusion shares the skin of a finger web between the two fingers, so curling one finger drags the
    web of its neighbour along. Here each vertex keeps the phalanx weights of the digit with the largest
    share; what it had on other digits' phalanges goes to the kept digit's metacarpal (the palm), so the
    web stays with the palm when the neighbour curls. Rows still sum to 1.
    """
    from . import naming

    W = sp.csr_matrix(weights)
    digit_of = np.array([naming.digit_of(b) if b.startswith(("proximal", "middle", "distal")) else 0
                         for b in skel.base_names])
    metacarpal = {d: skel.bone(naming.metacarpal(d)) for d in naming.DIGITS}
    coo = W.tocoo()
    rows, cols, vals = coo.row, coo.col, coo.data.copy()
    d_entry = digit_of[cols]
    n_digits = len(naming.DIGITS) + 1
    share = np.zeros((W.shape[0], n_digits))
    np.add.at(share, (rows, d_entry), np.where(d_entry > 0, vals, 0.0))
    keep = np.argmax(share[:, 1:], axis=1) + 1                 # the digit each vertex follows
    foreign = (d_entry > 0) & (d_entry != keep[rows])
    moved = np.zeros(W.shape[0])
    np.add.at(moved, rows[foreign], vals[foreign])
    vals[foreign] = 0.0
    touched = moved > 0
    extra = sp.csr_matrix((moved[touched], (np.flatnonzero(touched),
                                            [metacarpal[int(d)] for d in keep[touched]])), shape=W.shape)
    out = (sp.csr_matrix((vals, (rows, cols)), shape=W.shape) + extra).tocsr()
    out.eliminate_zeros()
    return out
