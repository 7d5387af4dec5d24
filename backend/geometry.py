"""Mesh and implicit-surface geometry over numpy arrays.

Conventions: vertices ``(n, 3) float64``, faces ``(m, 3) int64`` counter-clockwise seen from outside,
signed distance functions negative inside.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree


# ---------------------------------------------------------------------------------------------------------
# Signed-distance primitives and blends (all vectorised over points ``p (n, 3)``)
# ---------------------------------------------------------------------------------------------------------
def sd_tapered_capsule(p, a, b, ra, rb):
    """Capsule from sphere (a, ra) to sphere (b, rb), radius interpolated along the segment."""
    a = np.asarray(a, float)
    ba = np.asarray(b, float) - a
    pa = p - a
    t = np.clip(pa @ ba / (ba @ ba), 0.0, 1.0)
    return np.linalg.norm(pa - t[:, None] * ba, axis=1) - (ra + (rb - ra) * t)


def sd_ellipsoid(p, centre, axes, semi):
    """Approximate distance to an ellipsoid; ``axes (3, 3)`` rows are its axis directions, ``semi (3,)``."""
    q = (p - np.asarray(centre, float)) @ np.asarray(axes, float).T
    semi = np.asarray(semi, float)
    k0 = np.linalg.norm(q / semi, axis=1)
    k1 = np.linalg.norm(q / (semi * semi), axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def smin(a, b, k):
    """Smooth minimum (polynomial, blend width ``k``); equals ``min`` where |a - b| >= k."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


def smax(a, b, k):
    return -smin(-a, -b, k)


# ---------------------------------------------------------------------------------------------------------
# Polygonisation: surface nets on a regular grid, then projection and relaxation on the implicit surface
# ---------------------------------------------------------------------------------------------------------
def grid_points(lo, hi, spacing):
    """Regular grid covering [lo, hi]; returns (points (nx*ny*nz, 3), shape, origin)."""
    lo = np.asarray(lo, float)
    shape = tuple(int(np.ceil((top - bottom) / spacing)) + 1 for bottom, top in zip(lo, hi))
    axes = [lo[i] + spacing * np.arange(shape[i]) for i in range(3)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return g, shape, lo


def surface_nets(values, origin, spacing):
    """Quad-dominant dual contouring of the zero level set of a sampled function (negative inside).

    ``values (nx, ny, nz)``; the surface must not reach the grid's border. Returns ``(vertices, faces)``
    with one vertex per cell the surface crosses and two triangles per crossed grid edge, outward facing.
    """
    f = np.asarray(values, float)
    inside = f < 0
    nx, ny, nz = f.shape
    cell_sum = np.zeros((nx - 1, ny - 1, nz - 1, 3))
    cell_cnt = np.zeros((nx - 1, ny - 1, nz - 1))
    for axis in range(3):
        sl0 = [slice(None)] * 3
        sl1 = [slice(None)] * 3
        sl0[axis], sl1[axis] = slice(0, -1), slice(1, None)
        f0, f1 = f[tuple(sl0)], f[tuple(sl1)]
        cross = inside[tuple(sl0)] != inside[tuple(sl1)]
        t = np.where(cross, f0 / np.where(cross, f0 - f1, 1.0), 0.0)
        idx = np.indices(f0.shape).astype(float)
        pos = np.stack([idx[0], idx[1], idx[2]], axis=-1)
        pos[..., axis] += t
        pos = pos * cross[..., None]
        others = [a for a in range(3) if a != axis]
        for d0 in (0, 1):
            for d1 in (0, 1):
                sel = [slice(None)] * 3
                sel[others[0]] = slice(d0, d0 + (f.shape[others[0]] - 1))
                sel[others[1]] = slice(d1, d1 + (f.shape[others[1]] - 1))
                cell_sum += pos[tuple(sel)]
                cell_cnt += cross[tuple(sel)]
    active = cell_cnt > 0
    vid = -np.ones(active.shape, dtype=np.int64)
    vid[active] = np.arange(active.sum())
    verts = origin + spacing * (cell_sum[active] / cell_cnt[active][:, None])

    quads = []
    for axis in range(3):
        sl0 = [slice(None)] * 3
        sl1 = [slice(None)] * 3
        sl0[axis], sl1[axis] = slice(0, -1), slice(1, None)
        cross = inside[tuple(sl0)] != inside[tuple(sl1)]
        flip = inside[tuple(sl1)]  # inside at the upper end: normal points to -axis
        u, v = [(1, 2), (2, 0), (0, 1)][axis]
        e = np.argwhere(cross)
        ok = (e[:, u] >= 1) & (e[:, v] >= 1) & (e[:, u] <= f.shape[u] - 2) & (e[:, v] <= f.shape[v] - 2)
        e = e[ok]
        fl = flip[tuple(e.T)]
        corners = []
        for du, dv in ((-1, -1), (0, -1), (0, 0), (-1, 0)):
            c = e.copy()
            c[:, u] += du
            c[:, v] += dv
            corners.append(vid[tuple(c.T)])
        q = np.stack(corners, axis=1)
        q[fl] = q[fl][:, ::-1]
        quads.append(q)
    quads = np.concatenate(quads)
    return verts, quads_to_triangles(verts, quads)


def quads_to_triangles(verts, quads):
    """Split each quad along its shorter diagonal."""
    a, b, c, d = quads.T
    ac = np.linalg.norm(verts[a] - verts[c], axis=1)
    bd = np.linalg.norm(verts[b] - verts[d], axis=1)
    use_ac = ac <= bd
    t1 = np.where(use_ac[:, None], np.stack([a, b, c], 1), np.stack([a, b, d], 1))
    t2 = np.where(use_ac[:, None], np.stack([a, c, d], 1), np.stack([b, c, d], 1))
    return np.concatenate([t1, t2]).astype(np.int64)


def sdf_gradient(sdf, p, h):
    """Central-difference gradient of ``sdf`` at ``p (n, 3)``."""
    offsets = np.eye(3) * h
    stacked = np.concatenate([p + o for o in offsets] + [p - o for o in offsets])
    vals = sdf(stacked).reshape(6, len(p))
    return (vals[:3] - vals[3:]).T / (2 * h)


def project_to_surface(sdf, p, h, iterations=4):
    """Newton steps onto the zero level set along the gradient."""
    p = np.array(p, float)
    for _ in range(iterations):
        g = sdf_gradient(sdf, p, h)
        f = sdf(p)
        p -= (f / np.maximum(np.einsum("ij,ij->i", g, g), 1e-12))[:, None] * g
    return p


def relax_on_surface(sdf, verts, faces, h, iterations=4, step=0.5):
    """Tangential umbrella smoothing (towards uniform vertex spacing), re-projected onto the surface."""
    n = len(verts)
    A = adjacency(faces, n)
    deg = np.asarray(A.sum(axis=1)).ravel()
    p = verts.copy()
    for _ in range(iterations):
        centroid = (A @ p) / deg[:, None]
        g = sdf_gradient(sdf, p, h)
        nrm = g / np.linalg.norm(g, axis=1, keepdims=True)
        d = centroid - p
        d -= np.einsum("ij,ij->i", d, nrm)[:, None] * nrm
        p = project_to_surface(sdf, p + step * d, h, iterations=2)
    return p


# ---------------------------------------------------------------------------------------------------------
# Mesh utilities
# ---------------------------------------------------------------------------------------------------------
def subdivide_to_quads(vertices, faces):
    """One level of Catmull-Clark *topology* on triangles (face centres and edge midpoints, each triangle
    becomes three quads, here split into six triangles), without smoothing: the vertex count Blender's
    Subdivision modifier gives (V + E + F)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    inv = inv.ravel().reshape(3, -1).T + len(v)           # edge-midpoint ids: (01, 12, 20) per face
    centres = np.arange(len(f)) + len(v) + len(uniq)
    nv = np.concatenate([v, v[uniq].mean(axis=1), v[f].mean(axis=1)])
    a, b, c = f.T
    m01, m12, m20 = inv.T
    quads = [(a, m01, centres, m20), (b, m12, centres, m01), (c, m20, centres, m12)]
    tris = []
    for q0, q1, q2, q3 in quads:
        tris += [np.stack([q0, q1, q2], 1), np.stack([q0, q2, q3], 1)]
    return nv, np.concatenate(tris)


def subdivide_triangles(vertices, faces):
    """Midpoint subdivision: every triangle becomes four (no smoothing); vertex count V + E."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    uniq, inv = np.unique(e, axis=0, return_inverse=True)
    m01, m12, m20 = (inv.ravel().reshape(3, -1) + len(v))
    a, b, c = f.T
    nv = np.concatenate([v, v[uniq].mean(axis=1)])
    return nv, np.concatenate([np.stack(t, 1) for t in ((a, m01, m20), (b, m12, m01), (c, m20, m12), (m01, m12, m20))])


def face_normal_rows(verts, faces) -> np.ndarray:
    """Unnormalised face normals as coordinate rows ``(3, m)``: np.cross's products, on long contiguous rows
    instead of rows of three."""
    rows = np.ascontiguousarray(np.asarray(verts, float).T)
    faces = np.asarray(faces)
    a = np.take(rows, faces[:, 0], axis=1)
    e1 = np.take(rows, faces[:, 1], axis=1)
    e1 -= a
    e2 = np.take(rows, faces[:, 2], axis=1)
    e2 -= a
    return np.stack([e1[j] * e2[k] - e1[k] * e2[j] for j, k in ((1, 2), (2, 0), (0, 1))])


def face_normals(verts, faces, normalise=True):
    """Face normals ``(m, 3)``, of length twice the triangle's area unless ``normalise``."""
    n = np.ascontiguousarray(face_normal_rows(verts, faces).T)
    if normalise:
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return n


def face_areas(verts, faces):
    return 0.5 * np.linalg.norm(face_normals(verts, faces, normalise=False), axis=1)


def _sum_at_corners(faces, values, n):
    """``out[i] = sum of values[f]`` over the faces f with i as a corner, ``values (F,)`` or ``(F, k)``; adds in
    the order of ``np.add.at`` corner by corner (so the sums are the same to the bit), with ``np.bincount``."""
    corners = np.asarray(faces).T.ravel()                   # every face's first corner, then second, third
    values = np.asarray(values, float)
    if values.ndim == 1:
        return np.bincount(corners, np.tile(values, 3), minlength=n)
    return np.stack([np.bincount(corners, np.tile(values[:, c], 3), minlength=n) for c in range(values.shape[1])],
                    axis=1)


def vertex_normals(verts, faces):
    """Area-weighted vertex normals (unit; zero for unreferenced vertices)."""
    corners = np.asarray(faces).T.ravel()
    vn = np.stack([np.bincount(corners, np.tile(row, 3), minlength=len(verts))
                   for row in face_normal_rows(verts, faces)], axis=1)       # as _sum_at_corners
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


def vertex_areas(verts, faces):
    """Lumped (barycentric) area per vertex."""
    return _sum_at_corners(faces, face_areas(verts, faces) / 3.0, len(verts))


def adjacency(faces, n):
    """Symmetric 0/1 vertex adjacency matrix (csr)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(float)
    return A.tocsr()


def connected_components(faces, n):
    """Component label per vertex (isolated vertices get their own)."""
    from scipy.sparse.csgraph import connected_components as cc

    return cc(adjacency(faces, n), directed=False)[1]


def mesh_topology_report(verts, faces) -> dict:
    """Watertightness, winding, Euler characteristic and components of a triangle mesh."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    directed = np.unique(e, axis=0)
    watertight = bool(np.all(counts == 2))
    winding = watertight and len(directed) == len(e)  # each undirected edge used once in each direction
    used = np.unique(faces)
    euler = len(used) - len(counts) + len(faces)
    labels = connected_components(faces, len(verts))
    return {"watertight": watertight, "winding_consistent": bool(winding), "euler": int(euler),
            "components": int(len(np.unique(labels[used]))), "unreferenced": int(len(verts) - len(used))}


# ---------------------------------------------------------------------------------------------------------
# Closest points, rays, intersections
# ---------------------------------------------------------------------------------------------------------
def similarity(src, dst, scale=True):
    """Least-squares similarity ``(s, R, t)`` with ``dst ~ s R src + t`` for corresponding points ``src``,
    ``dst`` ``(n, 3) float`` (Umeyama 1991); ``scale=False`` gives the rigid motion (Kabsch), ``s = 1``."""
    src, dst = np.asarray(src, float), np.asarray(dst, float)
    ms, md = src.mean(0), dst.mean(0)
    a, b = src - ms, dst - md
    U, S, Vt = np.linalg.svd(b.T @ a)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    s = np.trace(np.diag(S) @ D) / (a ** 2).sum() if scale else 1.0
    return s, R, md - s * R @ ms


def closest_on_triangles(p, a, b, c):
    """Closest points on triangles (a, b, c) to points p, all ``(n, 3)``; returns (points, barycentric)."""
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    denom = va + vb + vc
    safe = np.where(np.abs(denom) > 1e-300, denom, 1.0)
    v = vb / safe
    w = vc / safe
    bary = np.stack([1 - v - w, v, w], axis=1)  # interior
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = np.nan_to_num(d1 / (d1 - d3))
        t_ac = np.nan_to_num(d2 / (d2 - d6))
        t_bc = np.nan_to_num((d4 - d3) / ((d4 - d3) + (d5 - d6)))
    cases = [
        (d1 <= 0) & (d2 <= 0),
        (d3 >= 0) & (d4 <= d3),
        (vc <= 0) & (d1 >= 0) & (d3 <= 0),
        (d6 >= 0) & (d5 <= d6),
        (vb <= 0) & (d2 >= 0) & (d6 <= 0),
        (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0),
    ]
    done = np.zeros(len(p), bool)
    for case, cond in enumerate(cases):
        sel = np.flatnonzero(cond & ~done)
        done |= cond
        if not len(sel):
            continue
        if case == 0:
            bary[sel] = (1.0, 0.0, 0.0)
        elif case == 1:
            bary[sel] = (0.0, 1.0, 0.0)
        elif case == 2:
            bary[sel] = np.column_stack([1 - t_ab[sel], t_ab[sel], np.zeros(len(sel))])
        elif case == 3:
            bary[sel] = (0.0, 0.0, 1.0)
        elif case == 4:
            bary[sel] = np.column_stack([1 - t_ac[sel], np.zeros(len(sel)), t_ac[sel]])
        else:
            bary[sel] = np.column_stack([np.zeros(len(sel)), 1 - t_bc[sel], t_bc[sel]])
    pts = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return pts, bary


PLANE_MARGIN = 1e-9     # mm: a face's plane must lie this much farther than a point's best answer to skip it
SLIVER = 1e-6           # a face with twice its area under this share of its longest edge squared has no plane


class MeshQuery:
    """Closest-point queries against a fixed triangle mesh (KD-tree over face centroids): exact by default
    (:meth:`closest`), or on the nearest centroids' faces only (``widen=False``)."""

    def __init__(self, verts, faces):
        self.verts = np.asarray(verts, float)
        self.faces = np.asarray(faces, np.int64)
        tri = self.verts[self.faces]
        # each triangle's corners as three contiguous (m, 3) arrays: a candidate set's corners are then three
        # plain gathers, and the arithmetic on them runs on contiguous rows
        self.corners = tuple(np.ascontiguousarray(tri[:, i]) for i in range(3))
        self.centroids = tri.mean(axis=1)
        self.radii = np.linalg.norm(tri - self.centroids[:, None], axis=2).max(axis=1)
        self.radius_p90 = float(np.percentile(self.radii, 90))
        self.radius_max = float(self.radii.max())
        # each face's plane (unit normal n, offset n . a): a point's distance to the plane bounds its distance
        # to the face from below. A (nearly) degenerate face's normal is rounding noise, not its plane: zero
        # there, so that the bound is 0 and never passes the face over
        raw = face_normals(self.verts, self.faces, normalise=False)        # twice the area, along the normal
        edges = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 1], tri[:, 0] - tri[:, 2]], axis=1)
        longest = (edges ** 2).sum(axis=2).max(axis=1)
        length = np.linalg.norm(raw, axis=1)
        flat = length <= SLIVER * longest
        self.plane_normals = np.where(flat[:, None], 0.0, raw / np.where(flat, 1.0, length)[:, None])
        self.plane_offsets = np.einsum("ij,ij->i", self.plane_normals, self.corners[0])
        self.tree = cKDTree(self.centroids)

    def closest(self, points, k=12, max_dist=np.inf, widen=True):
        """Closest points ``(n, 3)``, distances ``(n,)``, face ids ``(n,)`` and barycentrics ``(n, 3)``.

        Candidates are the faces with the ``k`` nearest centroids; points whose answer a farther face could
        still beat (by the 90th-percentile face radius) are searched again with ``8 k`` candidates. The
        nearest centroid's face is measured first, and another candidate only if it can beat that: its
        centroid's distance less its radius, and the distance to its plane, bound its distance from below.

        ``max_dist``: only answers up to this distance are needed exactly. A point farther from the mesh gets
        a point of the mesh farther than ``max_dist`` (its nearest centroid's face, or the best of the first
        candidates), not necessarily the closest: a scan's cut-off forearm then costs no wide search.
        ``widen=False`` skips the wider search: the answer is the closest point on the first ``k`` candidates.
        On a scanned hand that is the closest point for all but about 1% of the points near it, which get one
        up to 0.3 mm farther, in a third of the time.
        """
        points = np.asarray(points, float)
        n = len(points)
        best_d = np.full(n, np.inf)
        best_f = np.zeros(n, np.int64)
        best_b = np.zeros((n, 3))
        todo = np.arange(n)
        # with max_dist, only centroids within max_dist + the largest radius can carry a face within max_dist:
        # the first search looks no farther, and a point with no centroid there takes its nearest one's face
        bound = max_dist + self.radius_max if np.isfinite(max_dist) else np.inf
        for wider, kk in enumerate((k, 8 * k) if widen else (k,)):
            kk = min(kk, len(self.faces))
            if not len(todo):
                break
            dc, fi = self.tree.query(points[todo], k=kk, distance_upper_bound=bound if not wider else np.inf)
            dc, fi = dc.reshape(len(todo), -1), fi.reshape(len(todo), -1)
            if not wider:
                far = ~np.isfinite(dc[:, 0])            # no face of the mesh is within max_dist
                if far.any():
                    self._keep_nearer(points, todo[far], self.tree.query(points[todo[far]], k=1)[1], best_d,
                                      best_f, best_b)
                    todo, dc, fi = todo[~far], dc[~far], fi[~far]
                # the nearest centroid's face first: its distance prunes the others
                self._keep_nearer(points, todo, fi[:, 0], best_d, best_f, best_b)
                fi = np.where(np.isfinite(dc), fi, 0)   # (unfilled columns: inf distance, never a candidate)
            can = dc - self.radii[fi] <= best_d[todo][:, None]
            if not wider:
                can[:, 0] = False   # (measured; the wider search measures its candidates anew: ties may reorder them)
            row, col = np.nonzero(can)
            face = fi[row, col]
            # and only if its plane is not farther than the best (a margin far above rounding: a candidate
            # passed over could not have been taken)
            q = points[todo[row]]
            plane = np.abs(np.einsum("ij,ij->i", self.plane_normals[face], q) - self.plane_offsets[face])
            near = plane <= best_d[todo[row]] + PLANE_MARGIN
            row, col, face, q = row[near], col[near], face[near], q[near]
            cp, bary = closest_on_triangles(q, *self._corners_of(face))
            d = np.full(can.shape, np.inf)
            d[row, col] = np.linalg.norm(cp - q, axis=1)
            at = d.argmin(axis=1)                       # each point's nearest candidate (the first of ties)
            rows = np.flatnonzero(d[np.arange(len(todo)), at] < best_d[todo])
            # the candidates' positions in (row, col) order: one per measured entry
            pos = np.full(can.shape, -1)
            pos[row, col] = np.arange(len(row))
            sel = pos[rows, at[rows]]
            best_d[todo[rows]] = d[rows, at[rows]]
            best_f[todo[rows]] = face[sel]
            best_b[todo[rows]] = bary[sel]
            todo = todo[(dc[:, -1] - self.radius_p90 < np.minimum(best_d[todo], max_dist)) & (kk < len(self.faces))]
        pts = np.einsum("ni,nij->nj", best_b, np.stack(self._corners_of(best_f), axis=1))
        return pts, best_d, best_f, best_b

    def _corners_of(self, face) -> tuple:
        """The corners ``(a, b, c)``, each ``(len(face), 3)``, of the triangles ``face``."""
        return tuple(corner[face] for corner in self.corners)

    def _keep_nearer(self, points, todo, face, best_d, best_f, best_b):
        """Points ``todo`` take their closest point on ``face`` (one each) where it is nearer than their best."""
        q = points[todo]
        cp, bary = closest_on_triangles(q, *self._corners_of(face))
        d = np.linalg.norm(cp - q, axis=1)
        better = d < best_d[todo]
        sel = todo[better]
        best_d[sel], best_f[sel], best_b[sel] = d[better], face[better], bary[better]


def ray_hits(origins, directions, verts, faces, eps=1e-9):
    """Distances ``(r, m)`` along each ray to each triangle (inf where missed), Moller-Trumbore."""
    tri = verts[faces]
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    out = np.full((len(origins), len(faces)), np.inf)
    for r, (o, d) in enumerate(zip(origins, directions)):
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > eps
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = o - tri[:, 0]
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        v = (qv @ d) * inv
        t = np.einsum("ij,ij->i", e2, qv) * inv
        hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > eps)
        out[r, hit] = t[hit]
    return out


def first_hit(origin, direction, verts, faces):
    """Nearest intersection point of one ray with the mesh, or ``None``."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    t = ray_hits(np.asarray([origin], float), d[None], verts, faces)[0]
    if not np.isfinite(t.min()):
        return None
    return np.asarray(origin, float) + t.min() * d


def last_hit(origin, direction, verts, faces):
    """Farthest intersection point of one ray with the mesh, or ``None``."""
    d = np.asarray(direction, float)
    d = d / np.linalg.norm(d)
    t = ray_hits(np.asarray([origin], float), d[None], verts, faces)[0]
    t = t[np.isfinite(t)]
    if not len(t):
        return None
    return np.asarray(origin, float) + t.max() * d


def points_inside(points, verts, faces):
    """Inside test by ray parity along a fixed, slightly skewed direction."""
    d = np.array([0.5773, 0.5774, 0.5775])
    d /= np.linalg.norm(d)
    t = ray_hits(np.asarray(points, float), np.tile(d, (len(points), 1)), verts, faces)
    return (np.isfinite(t).sum(axis=1) % 2) == 1


def _segments_cross_triangles(p0, p1, a, b, c, eps=1e-12):
    d = p1 - p0
    e1, e2 = b - a, c - a
    pv = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, pv)
    ok = np.abs(det) > eps
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = p0 - a
    u = np.einsum("ij,ij->i", tv, pv) * inv
    qv = np.cross(tv, e1)
    v = np.einsum("ij,ij->i", d, qv) * inv
    t = np.einsum("ij,ij->i", e2, qv) * inv
    tol = 1e-9
    return ok & (u > tol) & (v > tol) & (u + v < 1 - tol) & (t > tol) & (t < 1 - tol)


def self_intersections(verts, faces) -> np.ndarray:
    """Pairs ``(k, 2)`` of faces that share no vertex and intersect."""
    tri = verts[faces]
    cen = tri.mean(axis=1)
    rad = np.linalg.norm(tri - cen[:, None], axis=2).max(axis=1)
    pairs = cKDTree(cen).query_pairs(2 * rad.max(), output_type="ndarray")
    if not len(pairs):
        return np.zeros((0, 2), np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    close = np.linalg.norm(cen[i] - cen[j], axis=1) <= rad[i] + rad[j]
    i, j = i[close], j[close]
    shared = (faces[i][:, :, None] == faces[j][:, None, :]).any(axis=(1, 2))
    i, j = i[~shared], j[~shared]
    hit = np.zeros(len(i), bool)
    for (A, Bt) in ((i, j), (j, i)):
        ta, tb = tri[A], tri[Bt]
        for s, e in ((0, 1), (1, 2), (2, 0)):
            hit |= _segments_cross_triangles(ta[:, s], ta[:, e], tb[:, 0], tb[:, 1], tb[:, 2])
    return np.stack([i[hit], j[hit]], axis=1)


EMBED_TOLERANCE_MM = 1e-9     # an embedded point is reproduced within this (Newton converges to ~1e-13)
EMBED_BARY_SLACK = 0.25       # a solution whose barycentrics leave its triangle by more is tried elsewhere


def _embed_newton(points, tri_v, tri_n, bary, iterations):
    """Newton's iterations of :func:`embed` for points ``(n, 3)`` in the triangles ``tri_v (n, 3, 3)`` with
    corner normals ``tri_n``, from barycentrics ``bary (n, 3)``: ``(coords (n, 3), residual (n,) mm)``."""
    x = np.column_stack([bary[:, 1], bary[:, 2], np.zeros(len(points))])
    n_interp = np.einsum("ni,nij->nj", bary, tri_n)
    x[:, 2] = np.einsum("ij,ij->i", points - np.einsum("ni,nij->nj", bary, tri_v), n_interp) / np.maximum(
        np.einsum("ij,ij->i", n_interp, n_interp), 1e-12)
    for _ in range(iterations):
        b = np.column_stack([1 - x[:, 0] - x[:, 1], x[:, 0], x[:, 1]])
        q = tri_v + x[:, 2, None, None] * tri_n
        r = np.einsum("ni,nij->nj", b, q) - points
        J = np.stack([q[:, 1] - q[:, 0], q[:, 2] - q[:, 0], np.einsum("ni,nij->nj", b, tri_n)], axis=2)
        x -= np.linalg.solve(J, r[:, :, None])[:, :, 0]
    b = np.column_stack([1 - x[:, 0] - x[:, 1], x[:, 0], x[:, 1]])
    residual = np.linalg.norm(np.einsum("ni,nij->nj", b, tri_v + x[:, 2, None, None] * tri_n) - points, axis=1)
    return x, np.where(np.isfinite(residual), residual, np.inf)


def _excursion(x) -> np.ndarray:
    """How far barycentric coordinates ``(b1, b2, h)`` rows lie outside their triangle (0 inside)."""
    b = np.column_stack([1 - x[:, 0] - x[:, 1], x[:, 0], x[:, 1]])
    return np.maximum(-b, 0).max(axis=1)


def embed(points, verts, faces, iterations=30):
    """Embed points in a triangle mesh (each point in one triangle): face ids ``(n,)`` and coordinates
    ``(n, 3)`` = (b1, b2, h) such that ``p = sum_k b_k (v_k + h n_k)`` with ``b0 = 1 - b1 - b2`` and unit vertex
    normals ``n_k``. Solved by Newton from the closest point, so the rest shape is reproduced exactly and a
    deformed mesh carries the points smoothly (:func:`unembed`). Where Newton does not converge there or runs
    far outside the triangle (a point above a sharp fold of the mesh, whose normals there cross), the
    triangles around the closest one are tried and the converged solution nearest its own triangle kept."""
    points = np.asarray(points, float)
    _, _, fid, bary = MeshQuery(verts, faces).closest(points)
    vn = vertex_normals(verts, faces)
    x, residual = _embed_newton(points, verts[faces[fid]], vn[faces[fid]], bary, iterations)
    bad = np.where((residual > EMBED_TOLERANCE_MM) | (_excursion(x) > EMBED_BARY_SLACK))[0]
    if len(bad):
        fid, x = fid.copy(), x.copy()
        corner_faces = sp.csr_matrix((np.ones(faces.size), (faces.ravel(), np.repeat(np.arange(len(faces)), 3))),
                                     shape=(len(verts), len(faces)))
        for i in bad:
            ring = np.unique(corner_faces[faces[fid[i]]].indices)       # faces touching the closest one
            p = np.repeat(points[i][None], len(ring), axis=0)
            a, b_, c = (verts[faces[ring, k]] for k in range(3))
            _, start = closest_on_triangles(p, a, b_, c)
            xs, rs = _embed_newton(p, verts[faces[ring]], vn[faces[ring]], start, iterations)
            score = np.where(rs <= EMBED_TOLERANCE_MM, _excursion(xs), np.inf)
            best = int(np.argmin(score))
            better = residual[i] > EMBED_TOLERANCE_MM or score[best] < _excursion(x[i:i + 1])[0]
            if np.isfinite(score[best]) and better:
                fid[i], x[i] = ring[best], xs[best]
    return fid, x


def unembed(verts, faces, fid, coords):
    """Positions ``(n, 3)`` of points embedded by :func:`embed` on a deformed copy of the mesh."""
    vn = vertex_normals(verts, faces)
    tri = faces[fid]
    b = np.column_stack([1 - coords[:, 0] - coords[:, 1], coords[:, 0], coords[:, 1]])
    q = verts[tri] + coords[:, 2, None, None] * vn[tri]
    return np.einsum("ni,nij->nj", b, q)


@dataclass(frozen=True, eq=False)
class Embedding:
    """Points embedded in a triangle mesh by :func:`embed`, as a matrix: ``blend (k, n)`` sparse holds each
    point's barycentric weights on its triangle's corners and ``height (k,)`` its offset along the
    interpolated normal, so that :meth:`positions` is :func:`unembed` with two sparse products, for meshes
    deformed again and again (an animation's frames)."""

    faces: np.ndarray
    blend: sp.csr_matrix
    height: np.ndarray

    @classmethod
    def of(cls, n_vertices, faces, fid, coords) -> "Embedding":
        faces = np.asarray(faces, np.int64)
        coords = np.asarray(coords, float)
        b = np.column_stack([1 - coords[:, 0] - coords[:, 1], coords[:, 0], coords[:, 1]])
        k = len(coords)
        blend = sp.csr_matrix((b.ravel(), (np.repeat(np.arange(k), 3), faces[fid].ravel())), shape=(k, n_vertices))
        return cls(faces=faces, blend=blend, height=coords[:, 2].copy())

    def positions(self, verts, normals=None) -> np.ndarray:
        """``sum_k b_k (v_k + h n_k)`` of every point on the mesh with vertices ``verts (n, 3)``; ``normals
        (n, 3)`` its unit vertex normals where the caller has them (else :func:`vertex_normals`)."""
        verts = np.asarray(verts, float)
        normals = vertex_normals(verts, self.faces) if normals is None else normals
        return self.blend @ verts + self.height[:, None] * (self.blend @ normals)


def polygonise(sdf, lo, hi, spacing, offset=(0.0, 0.0, 0.0), relax_iterations=4):
    """Closed triangle mesh of the zero level set of ``sdf`` inside the box [lo, hi].

    Samples a coarse grid first and evaluates the fine grid only in a band around the surface; surface nets
    on the fine grid, then vertices are projected onto the exact level set and relaxed tangentially.
    ``offset`` shifts the grid (in units of ``spacing``), which changes the sampling but not the surface.
    """
    from scipy.interpolate import RegularGridInterpolator

    lo = np.asarray(lo, float) - spacing * (2 + np.asarray(offset, float))
    hi = np.asarray(hi, float) + 2 * spacing
    coarse = 4 * spacing
    cg, cshape, corigin = grid_points(lo - coarse, hi + coarse, coarse)
    cvals = sdf(cg).reshape(cshape)
    axes = [corigin[i] + coarse * np.arange(cshape[i]) for i in range(3)]
    interp = RegularGridInterpolator(axes, cvals)
    g, shape, origin = grid_points(lo, hi, spacing)
    vals = interp(g)
    band = np.abs(vals) < 2.0 * coarse
    vals[band] = sdf(g[band])
    verts, faces = surface_nets(vals.reshape(shape), origin, spacing)
    h = 0.05 * spacing
    verts = project_to_surface(sdf, verts, h, iterations=3)
    if relax_iterations:
        verts = relax_on_surface(sdf, verts, faces, h, iterations=relax_iterations)
    return verts, faces


def points_on(vertices, faces, fid, bary) -> np.ndarray:
    """``(k, 3)`` points at barycentric coordinates ``bary (k, 3)`` of triangles ``fid (k,)`` of a mesh."""
    return np.einsum("ni,nij->nj", bary, vertices[faces[fid]])


def mesh_volume(verts, faces) -> float:
    """Volume enclosed by a closed, outward-wound triangle mesh (divergence theorem: the sum over faces of
    ``a . (b x c) / 6``), in the cube of the vertices' unit; negative for an inward-wound one. A
    self-intersecting mesh counts a region its surface wraps twice twice."""
    v = np.asarray(verts, float)
    f = np.asarray(faces)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def plane_basis(normal) -> np.ndarray:
    """``(2, 3)`` orthonormal directions spanning the plane of unit ``normal``."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(u) < 0.5:
        u = np.cross(n, [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    return np.array([u, np.cross(n, u)])


def section_graph(verts, faces, point, normal):
    """Where the plane through ``point`` with ``normal`` cuts a triangle mesh, as a graph: ``(points (k, 3),
    segments (s, 2))``, one point on every crossed edge and, for every crossed triangle, the segment joining
    its two crossed edges' points (node indices); ``None`` when the plane misses the mesh. A vertex on the
    plane counts as lying on its positive side, so every crossed edge has one end on each side."""
    v = np.asarray(verts, float)
    f = np.asarray(faces, np.int64)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    d = (v - np.asarray(point, float)) @ n
    above = d >= 0
    s = above[f]
    f = f[s.any(axis=1) & ~s.all(axis=1)]
    if not len(f):
        return None
    edges = np.stack([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]], axis=1)          # (m, 3, 2)
    crossed = above[edges[..., 0]] != above[edges[..., 1]]                           # two per triangle
    nodes, seg = np.unique(np.sort(edges[crossed], axis=1), axis=0, return_inverse=True)
    a, b = nodes[:, 0], nodes[:, 1]
    t = d[a] / (d[a] - d[b])
    return v[a] + t[:, None] * (v[b] - v[a]), seg.reshape(-1, 2)


def plane_sections(verts, faces, point, normal) -> list:
    """The section of a triangle mesh by the plane through ``point`` with ``normal``: its loops (and, for an
    open mesh, open chains) as ``(k, 3)`` point arrays in walking order (:func:`section_graph`'s segments
    walked)."""
    graph = section_graph(verts, faces, point, normal)
    if graph is None:
        return []
    pts, inv = graph
    links = [[] for _ in range(len(pts))]
    for s, (i, j) in enumerate(inv):
        links[i].append((j, s))
        links[j].append((i, s))
    used = np.zeros(len(inv), bool)
    out = []
    for startnode in sorted(range(len(pts)), key=lambda i: len(links[i])):     # chains start at their ends
        if all(used[s] for _, s in links[startnode]):
            continue
        chain, node = [startnode], startnode
        while True:
            nxt = [(j, s) for j, s in links[node] if not used[s]]
            if not nxt:
                break
            j, s = nxt[0]
            used[s] = True
            if j == startnode:
                break
            chain.append(j)
            node = j
        out.append(pts[chain])
    return out


def section_area(verts, faces, point, normal) -> float:
    """Area of the plane section of a closed mesh around ``point``: the smallest closed loop of
    :func:`plane_sections` that encloses ``point`` in the plane (0 when none does)."""
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    u, w = plane_basis(n)
    best = 0.0
    for loop in plane_sections(verts, faces, point, n):
        q = np.column_stack([(loop - point) @ u, (loop - point) @ w])
        if len(q) < 3:
            continue
        x, y = q[:, 0], q[:, 1]
        xn, yn = np.roll(x, -1), np.roll(y, -1)
        crosses = ((y > 0) != (yn > 0)) & (x + (0 - y) * (xn - x) / np.where(yn != y, yn - y, 1.0) > 0)
        if crosses.sum() % 2 == 1:
            area = 0.5 * abs(np.dot(x, yn) - np.dot(xn, y))
            best = area if best == 0.0 else min(best, area)
    return best
