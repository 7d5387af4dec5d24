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

HEAT_C = 1.0              # Baran & Popovic's constant
VISIBILITY_COS = -0.2     # a bone is "visible" when it lies behind the surface (normal check)
TIE_TOLERANCE = 1.0001    # bones this close to the nearest one share it
PRUNE_BELOW = 2e-3        # drop smaller weights and renormalise, so weights stay local and sparse
NEAR_FACTOR = 1.5         # bones up to this multiple of the nearest bone's distance may share a vertex
ADJACENT_FACTOR = 3.0     # ... and the nearest bone's parent and children up to this multiple
WELD_RELATIVE = 1e-7      # duplicate-vertex tolerance relative to the mesh's size (keys below 2**24)
DEGENERATE = 1e-12        # triangles whose doubled area is below this times the mesh's size squared are dropped
GRAPH_WEIGHT = 1e-6       # a graph-Laplacian weight per triangle side joins pieces whose cotangents are all 0
MIN_DISTANCE = 1e-9       # bone distances are at least this share of the mesh's size (a vertex on a bone)
ISLAND_VERTICES = 0.5     # a loose piece with fewer vertices than half the largest piece ...
ISLAND_SIZE = 0.25        # ... and smaller than this share of the mesh's size is an accessory (ring, nail)
SIZE_RATIO = (0.05, 20.0)  # skeleton extent over mesh extent: outside, one of the two has the wrong units
NEAR_BOX = 0.1            # bones within this share of the mesh's size of its bounding box are solved for
INDEX = np.int32          # vertex indices of the welded mesh, as scipy.sparse stores them (no conversions)
SUPERLU_PANEL = 1         # SuperLU's panel size: single columns factor these sparse surface matrices 1.5 x faster
NEAR_CUT = NEAR_FACTOR + 1.0          # the near bones' locality fall-off is 0 from this ratio on ...
ADJACENT_CUT = ADJACENT_FACTOR + 1.5  # ... and the adjacent bones' from this one (not below NEAR_CUT)
SOLVE_BLOCK = 6           # right-hand sides per SuperLU solve: blocks of a few solve 1.5 x faster than all at once
CHUNK = 8192              # points per block of the bone distances (a block's arrays stay in cache)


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


def _check_skeleton(heads, tails, deform, lo, hi):
    """``(heads, tails, deform, active)``: the bones as float arrays, the deform mask (default all) and the
    indices of the deforming bones in or near the mesh's bounding box ``lo``-``hi``, the ones solved for."""
    heads = np.asarray(heads, float)
    tails = np.asarray(tails, float)
    if heads.ndim != 2 or heads.shape[1] != 3 or heads.shape != tails.shape or len(heads) == 0:
        raise SkeletonError("bones must be given as matching (B, 3) head and tail arrays")
    if not (np.isfinite(heads).all() and np.isfinite(tails).all()):
        raise SkeletonError("bone heads or tails are NaN or infinite")
    deform = np.ones(len(heads), bool) if deform is None else np.asarray(deform, bool)
    if not deform.any():
        raise SkeletonError("no bone is marked as deforming")
    size = float(np.linalg.norm(hi - lo))
    bones_size = float(np.linalg.norm(np.ptp(np.concatenate([heads, tails]), axis=0)))
    if not SIZE_RATIO[0] <= bones_size / size <= SIZE_RATIO[1]:
        raise SkeletonError(f"the skeleton is {bones_size / size:.3g} times the size of the mesh: check that both are "
                            f"in the same units")
    grow = NEAR_BOX * size
    samples = heads[:, None] + np.linspace(0, 1, 5)[None, :, None] * (tails - heads)[:, None]
    near = ((samples >= lo - grow) & (samples <= hi + grow)).all(axis=2).any(axis=1) & deform
    if not near.any():
        raise SkeletonError("no bone lies in or near the mesh: check that the skeleton and the mesh use the "
                            "same units and frame")
    return heads, tails, deform, np.flatnonzero(near)


def segment_distances(points, heads, tails):
    """Distances ``(n, B)`` and closest points ``(n, B, 3)`` from points to bone segments."""
    ab = tails - heads
    denom = np.maximum(np.einsum("bi,bi->b", ab, ab), 1e-300)
    t = np.clip(np.einsum("nbi,bi->nb", points[:, None, :] - heads[None], ab) / denom, 0.0, 1.0)
    closest = heads[None] + t[:, :, None] * ab[None]
    return np.linalg.norm(points[:, None, :] - closest, axis=2), closest


def _bone_distances(points, normals, heads, tails, floor=0.0):
    """Bone-major distances ``(B, n)`` from points to bone segments (as :func:`segment_distances`, transposed;
    at least ``floor``) and the dot products ``(B, n)`` of each point's normal with the vector from the bone's
    closest point to the point (positive: the bone lies behind the surface). Bone by bone on coordinate rows,
    so no ``(n, B, 3)`` array is made."""
    p = np.ascontiguousarray(np.asarray(points, float).T)                      # (3, n)
    nrm = np.ascontiguousarray(np.asarray(normals, float).T)
    ab = tails - heads
    inv_len2 = 1.0 / np.maximum(np.einsum("bi,bi->b", ab, ab), 1e-300)
    dist, dot = np.empty((len(heads), p.shape[1])), np.empty((len(heads), p.shape[1]))
    r, t = np.empty_like(p), np.empty(p.shape[1])
    for b in range(len(heads)):
        np.subtract(p, heads[b][:, None], out=r)
        np.dot(ab[b], r, out=t)
        t *= inv_len2[b]
        np.maximum(t, 0.0, out=t)                           # np.clip, without its wrapper's checks
        np.minimum(t, 1.0, out=t)
        r -= ab[b][:, None] * t                             # point minus its closest point on the bone
        np.maximum(np.sqrt(np.einsum("in,in->n", r, r)), floor, out=dist[b])
        np.einsum("in,in->n", r, nrm, out=dot[b])
    return dist, dot


def _bone_fields(points, normals, heads, tails, floor, adj=None):
    """What the weights need of the distances from every point to every bone (:func:`_bone_distances`, at least
    ``floor`` > 0), computed ``CHUNK`` points at a time so that no ``(B, n)`` distance array is made:
    ``(dvis, P, nearest, candidates)``, the distance to the nearest visible bone (inf if none) and the bones'
    shares ``P (B, n)`` in it (:func:`_nearest_bones`), the nearest bone regardless of visibility, and the
    entries ``(vertex, bone, ratio)`` in vertex order where :func:`_localised` may keep weight, with the ratio
    of the bone's distance to the nearest bone's: bones nearer than ``NEAR_CUT`` times the nearest bone's
    distance and, given the bones' tree adjacency ``adj (B, B)``, the nearest bone's neighbours nearer than
    ``ADJACENT_CUT`` times (half the entries of all bones nearer than ``ADJACENT_CUT`` times)."""
    n, B = len(points), len(heads)
    dvis, nearest, P = np.empty(n), np.empty(n, np.intp), np.empty((B, n))
    vertex, bone, ratio = [], [], []
    for lo in range(0, n, CHUNK):
        block = slice(lo, lo + CHUNK)
        dist, dot = _bone_distances(points[block], normals[block], heads, tails, floor)
        visible = np.divide(dot, dist, out=dot) >= VISIBILITY_COS
        dvis[block] = _nearest_bones(dist, visible, out=P[:, block])[0]
        dmin = dist.min(axis=0)
        for b in range(B - 1, -1, -1):                      # np.argmin(dist, axis=0), a row at a time
            nearest[block][dist[b] == dmin] = b
        near = dist < NEAR_CUT * dmin
        if adj is not None:
            near |= adj[nearest[block]].T & (dist < ADJACENT_CUT * dmin)
        v, b = np.nonzero(near.T)
        vertex.append(v + lo)
        bone.append(b)
        ratio.append(dist[b, v] / dmin[v])
    return dvis, P, nearest, (np.concatenate(vertex), np.concatenate(bone), np.concatenate(ratio))


def _weld(key):
    """``(rep, inverse)`` of the distinct rows of a non-negative integer ``key (n, 3)`` below ``2**31``, as
    ``np.unique(key, axis=0, return_index=True, return_inverse=True)`` gives them (rows in lexicographic order,
    each represented by its first occurrence): one unstable sort by the first two columns packed into one
    integer (several times faster than a stable one), then, for the rows that share those two columns
    (duplicates, rare otherwise), a sort by the last column and the row's index."""
    packed = (key[:, 0] << 31) | key[:, 1]
    order = np.argsort(packed)
    sorted_packed = packed[order]
    tie = sorted_packed[1:] == sorted_packed[:-1]
    if tie.any():
        runs = np.zeros(len(key), bool)                     # the sorted positions of rows in a tie
        runs[1:] = tie
        runs[:-1] |= tie
        at = np.flatnonzero(runs)
        rows = order[at]
        order[at] = rows[np.lexsort((rows, key[rows, 2], packed[rows]))]
    sorted_last = key[order, 2]
    new = np.ones(len(key), bool)
    new[1:] = (sorted_packed[1:] != sorted_packed[:-1]) | (sorted_last[1:] != sorted_last[:-1])
    group = np.cumsum(new) - 1
    inverse = np.empty(len(key), INDEX)
    inverse[order] = group
    return order[new], inverse


def _face_geometry(v, f):
    """``(e01, e02, rows, area2)``: the edges from every face's first corner to its second and third and the
    faces' unnormalised normals ``e01 x e02`` (as :func:`geometry.face_normal_rows` computes them, to the bit),
    all as coordinate rows ``(3, m)``, and the normals' lengths (twice the faces' areas). The normals, the
    weld's degenerate-triangle test and the Laplacian all use these, computed once."""
    p = np.ascontiguousarray(np.asarray(v, float).T)
    a, e01, e02 = (np.take(p, f[:, k], axis=1) for k in range(3))
    e01 -= a
    e02 -= a
    for i, (j, k) in enumerate(((1, 2), (2, 0), (0, 1))):       # a's rows are free for the normals
        np.multiply(e01[j], e02[k], out=a[i])
        a[i] -= e01[k] * e02[j]
    return e01, e02, a, np.sqrt(np.einsum("im,im->m", a, a))


def _welded_mesh(v, f, lo, size):
    """``(wv, wf, geometry, inverse)``: the mesh with duplicate vertices welded (``WELD_RELATIVE``) and
    degenerate triangles dropped (faces as ``INDEX``), its faces' edges, normals and doubled areas
    (:func:`_face_geometry`) and the welded vertex of every input vertex."""
    rep, inverse = _weld(np.round((v - lo) / (WELD_RELATIVE * size)).astype(np.int64))
    wv = v[rep]
    wf = inverse[f]
    geometry = _face_geometry(wv, wf)
    ok = ((wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 0] != wf[:, 2])
          & (geometry[3] > DEGENERATE * size * size))
    if ok.all():
        return wv, wf, geometry, inverse
    return wv, wf[ok], tuple(x[..., ok] for x in geometry), inverse


def _vertex_normals(faces, face_rows, n):
    """Area-weighted unit vertex normals ``(n, 3)`` from the faces' unnormalised normals ``(3, m)`` (as
    :func:`geometry.vertex_normals` computes them from the mesh, to the bit), on coordinate rows: the result is
    the transpose of a ``(3, n)`` array."""
    corners = faces.T.ravel()
    vn = np.stack([np.bincount(corners, np.tile(row, 3), minlength=n) for row in face_rows])
    vn /= np.maximum(np.sqrt(vn[0] * vn[0] + vn[1] * vn[1] + vn[2] * vn[2]), 1e-300)
    return vn.T


def cotangent_laplacian(v, f, faces=None):
    """Symmetric positive semi-definite Laplacian (CSC) with clamped cotangent weights, and lumped areas.

    Every triangle side once (from its start to its end corner) and half of every diagonal entry go into one
    COO matrix ``U``, summed into CSC once, and ``L = U + U^T``: exactly symmetric, from half the entries of
    an assembly of both directions. ``GRAPH_WEIGHT`` on every triangle side keeps pieces joined where every
    cotangent is zero (needle triangles). ``faces``: the faces' edges, normals and doubled areas
    (:func:`_face_geometry`), if known."""
    n, m = len(v), len(f)
    e01, e02, _, areas2 = _face_geometry(v, f) if faces is None else faces
    e12 = e02 - e01
    # the sides (0, 1), (1, 2), (2, 0) weigh half the cotangents of the angles at corners 2, 0, 1: the dot
    # product of the angle's edges over twice the triangle's area, clamped at 0
    side = np.empty((3, m))
    np.einsum("im,im->m", e02, e12, out=side[0])
    np.einsum("im,im->m", e01, e02, out=side[1])
    np.negative(np.einsum("im,im->m", e01, e12, out=side[2]), out=side[2])
    np.maximum(side, 0.0, out=side)
    side *= 0.5 / np.maximum(areas2, 1e-300)
    side += GRAPH_WEIGHT
    side = side.ravel()
    start, end = f.T.ravel(), f[:, [1, 2, 0]].T.ravel()
    diag = np.arange(n, dtype=f.dtype)
    half_degree = 0.5 * (np.bincount(start, side, minlength=n) + np.bincount(end, side, minlength=n))
    np.negative(side, out=side)
    U = sp.coo_matrix((np.concatenate([side, half_degree]), (np.concatenate([start, diag]),
                                                             np.concatenate([end, diag]))), shape=(n, n)).tocsc()
    L = (U + U.T).tocsc()
    # lumped areas, added corner by corner as np.add.at would
    mass = np.bincount(start, np.tile(areas2 / 6.0, 3), minlength=n)
    return L, mass


def _pieces(L):
    """The connected piece of every vertex of the symmetric Laplacian ``L`` (CSC): its arrays read as a CSR
    matrix are ``L`` again, whose strongly connected components are the connected ones (no transpose made)."""
    return connected_components(sp.csr_matrix((L.data, L.indices, L.indptr), shape=L.shape), directed=True,
                                connection="strong")[1]


def _nearest_bones(dist, visible=None, out=None):
    """``(dmin, P)``: each vertex's distance to its nearest bone among the ``visible (B, n)`` ones (all by
    default; inf where there is none) and the share ``P (B, n)`` of each bone in it (1 for the nearest, split
    equally between ties), written to ``out`` if given. The distances are positive, so ``dist / visible`` is
    the distance to a visible bone and inf to another (twice as fast as ``np.where``)."""
    if visible is None:
        d = dist
    else:
        with np.errstate(divide="ignore"):
            d = dist / visible
    dmin = d.min(axis=0)
    P = d <= dmin * TIE_TOLERANCE
    P[:, np.isinf(dmin)] = False
    return dmin, np.divide(P, np.maximum(P.sum(axis=0), 1), out=out)


def _blind(dvis, label, in_face):
    """The vertices to bind to their nearest bones regardless of visibility: those of every connected piece
    that sees no bone (a ring's inside, a shell: no finite distance to a visible bone, ``dvis``), and those in
    no triangle (not solved for: these shares are their weights)."""
    sees = np.bincount(label[in_face & np.isfinite(dvis)], minlength=label.max() + 1) > 0
    return ~in_face | ~sees[label]


def _solve_heat(L, screen, P):
    """Bone-major heat equilibria ``W (B, n)``: ``(L + diag(screen)) w_b = screen * P_b``, in place of ``P``.

    One sparse LU of the symmetric positive definite matrix in SuperLU's symmetric mode (a minimum-degree
    ordering of A + A^T, the diagonal as pivots: a fraction of the default ordering's fill) with panels of
    ``SUPERLU_PANEL`` columns, then the right-hand sides of the bones with a source (the others' heat is 0),
    ``SOLVE_BLOCK`` at a time. ``screen`` is added where ``L`` (CSC) holds its diagonal, which every vertex of
    a triangle has (its degree, at least ``GRAPH_WEIGHT``): no sparse sum to build."""
    A = L.copy()
    A.data[np.flatnonzero(L.indices == np.repeat(np.arange(len(screen), dtype=L.indices.dtype),
                                                 np.diff(L.indptr)))] += screen
    lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, panel_size=SUPERLU_PANEL,
              options={"SymmetricMode": True})
    P *= screen
    sources = np.flatnonzero(P.max(axis=1) > 0)             # (the sources are not negative)
    heat = P if len(sources) == len(P) else P[sources]      # solved in blocks of rows, views where all are
    for lo in range(0, len(heat), SOLVE_BLOCK):
        block = heat[lo:lo + SOLVE_BLOCK]
        block[:] = lu.solve(block.T).T                      # bone-major rows are the solver's columns
    if heat is not P:
        P[sources] = heat
    return P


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


def _localised(W, candidates, nearest, adj, prune_below):
    """Local weights as a CSR ``(n, B)`` from the bone-major heat ``W (B, n)``, the candidate entries
    ``(vertex, bone, ratio)`` and the nearest bone of every vertex (as :func:`_bone_fields` gives them).

    A bone keeps its heat where it is nearly as near as the nearest bone (``NEAR_FACTOR``) and, given the
    bones' tree adjacency ``adj (B, B)``, the nearest bone's parent and children a little farther out
    (``ADJACENT_FACTOR``), with a soft fall-off so weights stay continuous; each vertex's weights are
    normalised, those below ``prune_below`` dropped and the rest normalised again. The candidates (with the
    same ``adj``) are all the entries whose fall-off is not 0. The adjacent bones' fall-off starts where the
    near one has ended, so it is the larger of the two wherever it applies: each entry takes one fall-off, in
    one pass. Pruned entries are set to 0 (which leaves the sums as they were) and removed once, at the end."""
    B, n = W.shape
    vertex, bone, r = candidates
    if adj is None:
        factor = _falloff(r, NEAR_FACTOR, NEAR_CUT)
    else:
        adjacent = np.take(adj, nearest[vertex] * B + bone)
        factor = _falloff(r, np.where(adjacent, ADJACENT_FACTOR, NEAR_FACTOR),
                          np.where(adjacent, ADJACENT_CUT, NEAR_CUT))
    val = np.take(W, bone * n + vertex)
    np.maximum(val, 0.0, out=val)
    val *= factor
    for _ in range(2):          # normalise, prune, normalise
        val /= np.maximum(np.bincount(vertex, val, minlength=n), 1e-300)[vertex]
        val *= val >= prune_below
    keep = np.flatnonzero(val > 0)
    indptr = np.zeros(n + 1, keep.dtype)
    np.cumsum(np.bincount(vertex[keep], minlength=n), out=indptr[1:])
    return sp.csr_matrix((val[keep], bone[keep], indptr), shape=(n, B))


def _bind_islands(v, f, label, in_face, W, size):
    """Small loose pieces (a ring, a nail shell) move rigidly with the skin under them: every vertex of
    such a piece takes the weights of the main surface at the point nearest the piece's centroid (a ring's
    centroid lies on its finger's axis, a nail's just above its fingertip). ``W`` and the result are CSR."""
    from .geometry import MeshQuery

    face_label = label[f[:, 0]]
    counts = np.bincount(label[in_face], minlength=label.max() + 1)
    big = counts.max()
    islands = [c for c in np.flatnonzero(np.bincount(face_label, minlength=len(counts)))
               if counts[c] < ISLAND_VERTICES * big
               and np.linalg.norm(np.ptp(v[label == c], axis=0)) < ISLAND_SIZE * size]
    if not islands:
        return W
    main_faces = f[~np.isin(face_label, islands)]
    query = MeshQuery(v, main_faces)
    kept = np.ones(W.shape[0])
    rows, cols, vals = [], [], []
    for c in islands:
        members = np.flatnonzero(label == c)
        _, _, fid, bary = query.closest(v[members].mean(axis=0, keepdims=True))
        row = sp.csr_matrix(bary) @ W[main_faces[fid[0]]]
        kept[members] = 0.0
        rows.append(np.repeat(members, row.nnz))
        cols.append(np.tile(row.indices, len(members)))
        vals.append(np.tile(row.data, len(members)))
    replaced = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=W.shape)
    W = (sp.diags(kept) @ W + replaced).tocsr()
    W.eliminate_zeros()
    return W


def _has_deform_ancestor(parents, deform, b):
    p = parents[b]
    while p >= 0:
        if deform[p]:
            return True
        p = parents[p]
    return False


def heat_weights(vertices, faces, heads, tails, deform=None, parents=None, prune_below: float = PRUNE_BELOW):
    """Skin weights ``(n, B)`` (scipy CSR) for a mesh and bone segments ``heads``/``tails (B, 3)``.

    ``deform (B,)`` marks the bones that may receive weight (default all). With ``parents (B,)`` (-1 for
    roots) a vertex keeps weight only from bones next to its nearest bone in the tree, or nearly as near
    as it (``NEAR_FACTOR``): heat diffusion alone leaks a percent or two across the finger webs, which moves
    a neighbouring finger visibly when one finger curls. Rows sum to 1, entries are in [0, 1]. Raises
    :class:`MeshError` / :class:`SkeletonError` with a reason for unusable input.
    """
    v, f = _check_mesh(vertices, faces)
    rows = np.ascontiguousarray(v.T)                        # extremes along rows: 20 x faster than columns
    lo, hi = rows.min(axis=1), rows.max(axis=1)
    size = float(np.linalg.norm(hi - lo))
    if size <= 0:
        raise MeshError("the mesh has zero size")
    heads, tails, deform, active = _check_skeleton(heads, tails, deform, lo, hi)

    wv, wf, face_geometry, inverse = _welded_mesh(v, f, lo, size)
    n = len(wv)
    in_face = np.zeros(n, bool)
    in_face[wf.ravel()] = True
    normals, floor = _vertex_normals(wf, face_geometry[2], n), MIN_DISTANCE * size
    bone_heads, bone_tails = heads[active], tails[active]
    adj = None if parents is None else tree_adjacency(parents, deform)[np.ix_(active, active)]
    dvis, P, nearest, candidates = _bone_fields(wv, normals, bone_heads, bone_tails, floor, adj)
    L, mass = cotangent_laplacian(wv, wf, face_geometry)
    label = _pieces(L)
    blind = _blind(dvis, label, in_face)
    if blind.any():
        dist, _ = _bone_distances(wv[blind], normals[blind], bone_heads, bone_tails, floor)
        dvis[blind], P[:, blind] = _nearest_bones(dist)
    # the heat equilibrium on the vertices of triangles; the others keep their nearest bones
    if in_face.all():
        W = _solve_heat(L, mass * HEAT_C / dvis ** 2, P)
    else:
        W, solved = P.copy(), np.flatnonzero(in_face)
        W[:, solved] = _solve_heat(L[solved][:, solved], mass[solved] * HEAT_C / dvis[solved] ** 2, P[:, solved])
    local = _bind_islands(wv, wf, label, in_face, _localised(W, candidates, nearest, adj, prune_below), size)
    # back to every input vertex (duplicates share their weld's row) and every bone
    return sp.csr_matrix((local.data, active[local.indices], local.indptr), shape=(n, len(heads)))[inverse]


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
