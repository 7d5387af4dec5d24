"""Contact between the parts of a posed skin (issue 18's measures of the named poses, :mod:`.controls`): how deep
each digit's skin lies inside another digit or the palm, how far the fingertips are from the palm's skin, the
gap between the thumb's and the index's pads, and how close the thumb comes to given phalanges.

Parts. Every skin vertex belongs to the part of its dominant bone (largest skinning weight): digit ``d`` is its
phalanges (the thumb: proximal and distal phalanx; its metacarpal carries the thenar eminence, which is palm),
part 0 (:data:`PALM`) everything else (carpus, metacarpals, forearm).

Depth. A part's faces (all three corners in the part) form an open sheet; each of its boundary loops is closed
by a fan of triangles from the loop's posed centroid, so that the part bounds a volume. A vertex of another part
is inside it when its generalised winding number with respect to that closed surface exceeds one half (Jacobson
et al. 2013: robust where a posed part folds into itself or a cap crosses the skin, where a nearest-normal sign
test is not), and its depth is its distance to that surface. The winding numbers are summed over clusters of
faces, far clusters as dipoles (Barill et al. 2018), within 0.04 of the exact sum: a few tenths of a second per
pose on the 13,792-vertex reference skin.

Band. The faces that straddle two parts belong to neither sheet, so a vertex next to another part's boundary
sits at the rim of that part's cap, where the winding number is near one half by construction, not because one
digit passes into another. Such a vertex is not tested against a part whose common boundary with its own part
lies within :data:`BAND_MM` of it (along the rest skin's edges): about one edge of the reference skin (3.3 mm
spacing), so the band is the ring of vertices at the boundary and no more. The rest is tested: measured with no
band at all, no vertex beyond that ring was found inside the part it borders, at the digit bases nor at the webs,
on any preset, built-in shape or the random poses of :mod:`.synth` (linear blend skinning's fold at a flexed
joint stays within the part or under 1 mm), so a wider band would only hide contact at the webs, where fingers
side by side do press.

Fingertips and pads. A digit's fingertip is its distal phalanx's skin within :data:`TIP_MM` of the digit's most
distal point along the bone; its pad is the part of that whose rest normal lies within 60 degrees of the bone's
volar axis (x of its ISB frame), the pulp that meets an object or the other pad.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from . import geometry, naming
from .errors import MeshError
from .skeleton import Skeleton

PALM = 0                # the part of every vertex whose dominant bone is no phalanx
N_PARTS = 6             # the palm and the five digits
BAND_MM = 4.0           # vertices this close to the boundary they share with a part are not tested against it
TIP_MM = 8.0            # a fingertip: distal-phalanx skin within this distance of the digit's most distal point
PAD_COS = 0.5           # a pad: fingertip skin whose rest normal lies within 60 degrees of the bone's volar axis
WINDING_LEAF = 32       # faces per cluster of the fast winding number
WINDING_FAR = 2.0       # a cluster farther than this many times its radius counts as one dipole
WINDING_FAN = 16        # consecutive clusters that also count as one dipole when far enough
WINDING_CHUNK = 4096    # (point, cluster) pairs evaluated face by face at a time


@dataclass(frozen=True, eq=False)
class ClosedPart:
    """One part's skin sheet with its boundary loops capped: ``faces (k, 3)`` into the skin's vertices followed by
    one centre per loop (index ``n + j`` for ``loops[j]``); its first ``n_skin`` faces are the skin's.
    ``groups (G, leaf)`` its faces in clusters that lie together at rest (:func:`clusters`), for the fast
    winding number."""

    faces: np.ndarray
    n_skin: int
    loops: tuple
    groups: np.ndarray


@dataclass(frozen=True, eq=False)
class Surfaces:
    """The closed parts of a labelled skin: ``labels (n,)`` part of each vertex (0 palm, 1-5 digits), ``closed``
    the :class:`ClosedPart` of each part, ``skip (n, N_PARTS)`` True where a vertex is not tested against a part
    (its own, or one whose boundary with it lies within the band)."""

    labels: np.ndarray
    closed: tuple
    skip: np.ndarray


@dataclass(frozen=True, eq=False)
class Parts:
    """What a skin topology and its rest shape give the measures, computed once (:func:`parts`):
    ``surfaces`` (:class:`Surfaces`), ``bones (n,)`` each vertex's dominant bone, ``faces (m, 3)``, ``tips`` and
    ``pads`` digit -> vertex ids, ``bone_names`` the skeleton's base names."""

    surfaces: Surfaces
    bones: np.ndarray
    faces: np.ndarray
    tips: dict
    pads: dict
    bone_names: tuple

    @property
    def labels(self) -> np.ndarray:
        return self.surfaces.labels


@dataclass(frozen=True, eq=False)
class Contact:
    """The measures of one posed skin (mm).

    ``depth (n,)`` how deep each vertex lies inside another part (0 outside every other part), ``into (n,)``
    that part (-1 for none); ``pair_depth (N_PARTS, N_PARTS)`` the deepest vertex of part ``q`` (row) inside
    part ``p`` (column); ``tip_palm`` finger -> the distance from its fingertip to the palm's skin (negative: as
    deep inside it); ``pad_gap`` the least distance between the thumb's and the index's pads (0 where they
    cross); ``thumb_to`` bone base name -> the least distance from the thumb's skin to that bone's skin."""

    depth: np.ndarray
    into: np.ndarray
    pair_depth: np.ndarray
    tip_palm: dict
    pad_gap: float
    thumb_to: dict

    @property
    def deepest(self) -> float:
        """The deepest vertex of any part inside another part (mm)."""
        return float(self.depth.max()) if len(self.depth) else 0.0


def labels_of(skel: Skeleton, bones) -> np.ndarray:
    """Part ``(n,)`` of each vertex from its dominant bone ``(n,)``: the digit of a phalanx, else :data:`PALM`."""
    part = np.zeros(skel.n_bones, np.int64)
    for d in naming.DIGITS:
        for p in naming.phalanges(d):
            part[skel.bone(p)] = d
    return part[np.asarray(bones, np.int64)]


def _directed_edges(faces):
    return np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])


def boundary_loops(faces) -> list:
    """The boundary loops of a sheet of consistently oriented faces, each a vertex-id array in the order of
    the faces' own edges (so a fan ``(b, a, centre)`` over each edge ``a -> b`` keeps the orientation)."""
    e = _directed_edges(np.asarray(faces, np.int64))
    if not len(e):
        return []
    key = e[:, 0] * (e.max() + 1) + e[:, 1]
    rev = e[:, 1] * (e.max() + 1) + e[:, 0]
    boundary = e[~np.isin(rev, key)]
    out_edges: dict = {}
    for a, b in boundary:
        out_edges.setdefault(int(a), []).append(int(b))
    loops = []
    while out_edges:
        start = next(iter(out_edges))
        loop, a = [start], start
        while True:
            b = out_edges[a].pop()
            if not out_edges[a]:
                del out_edges[a]
            if b == start or b not in out_edges:
                break
            loop.append(b)
            a = b
        if len(loop) >= 3:
            loops.append(np.array(loop, np.int64))
    return loops


def close_part(faces, rest_vertices) -> ClosedPart:
    """A sheet of faces ``(k, 3)`` of a skin with rest vertices ``(n, 3)``, capped (:class:`ClosedPart`)."""
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    n = len(rest_vertices)
    loops = boundary_loops(faces)
    caps = [np.column_stack([np.roll(loop, -1), loop, np.full(len(loop), n + j)]) for j, loop in enumerate(loops)]
    closed = np.concatenate([faces] + caps) if caps else faces
    part = ClosedPart(faces=closed, n_skin=len(faces), loops=tuple(loops), groups=np.zeros((0, WINDING_LEAF), np.int64))
    V = np.concatenate([rest_vertices, _centres(part, rest_vertices)])
    return replace(part, groups=clusters(V[closed].mean(axis=1)))


def _band_skip(labels, faces, rest_vertices, band_mm) -> np.ndarray:
    """``skip (n, N_PARTS)``: a vertex's own part, and every part whose boundary with its own part lies within
    ``band_mm`` of it along the edges of the rest skin."""
    n = len(labels)
    skip = np.zeros((n, N_PARTS), bool)
    skip[np.arange(n), labels] = True
    e = np.unique(np.sort(_directed_edges(faces), axis=1), axis=0)
    length = np.linalg.norm(rest_vertices[e[:, 0]] - rest_vertices[e[:, 1]], axis=1)
    graph = sp.coo_matrix((length, (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    la, lb = labels[e[:, 0]], labels[e[:, 1]]
    cross = la != lb
    for p, q in {tuple(sorted(x)) for x in zip(la[cross], lb[cross])}:
        meet = cross & (((la == p) & (lb == q)) | ((la == q) & (lb == p)))
        sources = np.unique(e[meet].ravel())
        dist = dijkstra(graph, directed=False, indices=sources, min_only=True, limit=band_mm)
        near = dist < band_mm
        skip[near & (labels == q), p] = True
        skip[near & (labels == p), q] = True
    return skip


def surfaces(labels, faces, rest_vertices, band_mm: float = BAND_MM) -> Surfaces:
    """The :class:`Surfaces` of a skin with a part label ``(n,)`` per rest vertex ``(n, 3)``."""
    labels = np.asarray(labels, np.int64)
    v, f = np.asarray(rest_vertices, float), np.asarray(faces, np.int64)
    in_part = labels[f]
    closed = tuple(close_part(f[(in_part == p).all(axis=1)], v) for p in range(N_PARTS))
    return Surfaces(labels=labels, closed=closed, skip=_band_skip(labels, f, v, band_mm))


def parts(skel: Skeleton, rest_vertices, faces, weights, band_mm: float = BAND_MM) -> Parts:
    """The :class:`Parts` of a skin: rest vertices ``(n, 3)`` bound to ``skel`` by ``weights (n, B)``."""
    v = np.asarray(rest_vertices, float)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or weights.shape != (len(v), skel.n_bones):
        raise MeshError(f"expected vertices (n, 3), faces (m, 3) and weights (n, {skel.n_bones}); got "
                        f"{v.shape}, {f.shape} and {weights.shape}")
    bones = np.asarray(weights.argmax(axis=1)).ravel()
    normals = geometry.vertex_normals(v, f)
    tips, pads = {}, {}
    for d in naming.DIGITS:
        b = skel.bone(naming.distal(d))
        ids = np.flatnonzero(bones == b)
        if not len(ids):
            raise MeshError(f"no skin vertex follows {naming.distal(d)}: the weights do not bind the digit")
        far = ids[np.argmax((v[ids] - skel.heads[b]) @ -skel.frames[b][1])]    # y runs toward the root
        tips[d] = ids[np.linalg.norm(v[ids] - v[far], axis=1) < TIP_MM]
        pads[d] = tips[d][normals[tips[d]] @ skel.frames[b][0] > PAD_COS]       # x is volar
    return Parts(surfaces=surfaces(labels_of(skel, bones), f, v, band_mm), bones=bones, faces=f, tips=tips,
                 pads=pads, bone_names=skel.base_names)


def _centres(part: ClosedPart, vertices) -> np.ndarray:
    return np.array([vertices[loop].mean(axis=0) for loop in part.loops]).reshape(-1, 3)


def clusters(centroids, leaf=WINDING_LEAF) -> np.ndarray:
    """``(G, leaf)`` face ids (-1 pads a short row): the faces split at the median of their centroids' widest
    coordinate until at most ``leaf`` remain."""
    out, todo = [], [np.arange(len(centroids))]
    while todo:
        ids = todo.pop()
        if len(ids) <= leaf:
            out.append(ids)
            continue
        c = centroids[ids]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = ids[np.argsort(c[:, axis], kind="stable")]
        todo += [order[:len(order) // 2], order[len(order) // 2:]]
    padded = np.full((len(out), leaf), -1, np.int64)
    for g, ids in enumerate(out):
        padded[g, :len(ids)] = ids
    return padded


def _dot(a, b):
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _solid_angles(a, b, c) -> np.ndarray:
    """Signed solid angles of triangles with corners ``a, b, c (..., 3)`` relative to the point seen from (van
    Oosterom & Strackee 1983); positive where the triangle turns counter-clockwise seen from that point."""
    la, lb, lc = np.sqrt(_dot(a, a)), np.sqrt(_dot(b, b)), np.sqrt(_dot(c, c))
    det = (a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
           + a[..., 1] * (b[..., 2] * c[..., 0] - b[..., 0] * c[..., 2])
           + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0]))
    den = la * lb * lc + _dot(a, b) * lc + _dot(b, c) * la + _dot(c, a) * lb
    return 2.0 * np.arctan2(det, den)


def _dipoles(offset, normal) -> np.ndarray:
    """Solid angles ``(...)`` of far clusters: area vectors ``normal (..., 3)`` at ``offset (..., 3)`` from a point."""
    return _dot(offset, normal) / np.maximum(_dot(offset, offset), 1e-300) ** 1.5


def winding_numbers(vertices, faces, points, groups=None, far=WINDING_FAR) -> np.ndarray:
    """Generalised winding numbers ``(k,)`` of points ``(k, 3)`` with respect to a triangle mesh (Jacobson et al.
    2013, "Robust inside-outside segmentation using generalized winding numbers"): 1 inside a closed, outward
    oriented surface, 0 outside, and robust to its self-intersections. ``groups`` (:func:`clusters`, made from
    these faces when None): a cluster, or a run of :data:`WINDING_FAN` consecutive ones, farther than ``far``
    times its radius counts as one dipole, its area vector at its centre (Barill et al. 2018, "Fast winding
    numbers for soups and clouds"); nearer clusters count face by face."""
    points = np.asarray(points, float).reshape(-1, 3)
    V, F = np.asarray(vertices, float), np.asarray(faces, np.int64)
    if not len(points) or not len(F):
        return np.zeros(len(points))
    tri = V[F]
    if groups is None:
        groups = clusters(tri.mean(axis=1))
    valid = groups >= 0
    ids = np.where(valid, groups, 0)
    area = 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    corners = tri[ids]                                                # (G, leaf, 3, 3)
    count = valid.sum(axis=1)
    centre = (corners * valid[:, :, None, None]).sum(axis=(1, 2)) / (3.0 * count)[:, None]
    spoke = corners - centre[:, None, None]
    radius = np.sqrt(np.where(valid[:, :, None], _dot(spoke, spoke), 0.0).max(axis=(1, 2)))
    normal = (area[ids] * valid[:, :, None]).sum(axis=1)
    # runs of consecutive clusters (neighbours in the median split) with their own dipole and radius
    G = len(groups)
    run = np.arange(G) // WINDING_FAN
    n_runs = run[-1] + 1
    run_count = np.bincount(run, count, n_runs)
    run_centre = np.stack([np.bincount(run, centre[:, i] * count, n_runs) for i in range(3)], axis=1)
    run_centre /= run_count[:, None]
    run_radius = np.zeros(n_runs)
    np.maximum.at(run_radius, run, np.linalg.norm(centre - run_centre[run], axis=1) + radius)
    run_normal = np.stack([np.bincount(run, normal[:, i], n_runs) for i in range(3)], axis=1)
    offset = run_centre[None] - points[:, None]                       # (k, R, 3)
    near = _dot(offset, offset) <= (far * run_radius[None]) ** 2
    total = np.where(near, 0.0, _dipoles(offset, run_normal[None])).sum(axis=1)
    q, r = np.nonzero(near)
    q = np.repeat(q, WINDING_FAN)
    g = (r[:, None] * WINDING_FAN + np.arange(WINDING_FAN)).ravel()
    keep = g < G
    q, g = q[keep], g[keep]
    offset = centre[g] - points[q]
    leaf_near = _dot(offset, offset) <= (far * radius[g]) ** 2
    total += np.bincount(q, np.where(leaf_near, 0.0, _dipoles(offset, normal[g])), minlength=len(points))
    q, g = q[leaf_near], g[leaf_near]
    for chunk in range(0, len(q), WINDING_CHUNK):
        qs, gs = q[chunk:chunk + WINDING_CHUNK], g[chunk:chunk + WINDING_CHUNK]
        rel = corners[gs] - points[qs][:, None, None]                 # (c, leaf, 3, 3)
        omega = np.where(valid[gs], _solid_angles(rel[:, :, 0], rel[:, :, 1], rel[:, :, 2]), 0.0)
        total += np.bincount(qs, omega.sum(axis=1), minlength=len(points))
    return total / (4.0 * np.pi)


def signed_distances(part: ClosedPart, vertices, points) -> np.ndarray:
    """Depths ``(k,)`` of points ``(k, 3)`` inside a capped part of the skin posed at ``vertices (n, 3)``, as
    negative distances to its surface (inside: winding number above one half), ``inf`` for points outside."""
    points = np.asarray(points, float).reshape(-1, 3)
    if not len(points) or not len(part.faces):
        return np.full(len(points), np.inf)
    V = np.concatenate([vertices, _centres(part, vertices)])
    inside = winding_numbers(V, part.faces, points, part.groups) > 0.5
    out = np.full(len(points), np.inf)
    if inside.any():
        out[inside] = -geometry.MeshQuery(V, part.faces).closest(points[inside])[1]
    return out


def _distance_to_faces(vertices, faces, points) -> float:
    """The least distance from points ``(k, 3)`` to a set of faces of the posed skin (inf when either is empty)."""
    if not len(faces) or not len(points):
        return float("inf")
    return float(geometry.MeshQuery(vertices, faces).closest(points)[1].min())


def depths(surf: Surfaces, vertices):
    """``(depth (n,), into (n,), pair_depth (N_PARTS, N_PARTS))`` of the skin posed at ``vertices (n, 3)``, as in
    :class:`Contact`."""
    v = np.asarray(vertices, float)
    n = len(v)
    depth, into = np.zeros(n), np.full(n, -1, np.int64)
    pair = np.zeros((N_PARTS, N_PARTS))
    for p, part in enumerate(surf.closed):
        if not part.n_skin:
            continue
        used = np.unique(part.faces[:part.n_skin])
        lo, hi = v[used].min(axis=0), v[used].max(axis=0)
        cand = np.flatnonzero(~surf.skip[:, p] & (v >= lo).all(axis=1) & (v <= hi).all(axis=1))
        d = -signed_distances(part, v, v[cand])
        hit = d > 0
        cand, d = cand[hit], d[hit]
        deeper = d > depth[cand]
        depth[cand[deeper]], into[cand[deeper]] = d[deeper], p
        np.maximum.at(pair[:, p], surf.labels[cand], d)
    return depth, into, pair


def measure(pp: Parts, vertices, thumb_bones=(naming.middle(2), naming.middle(3))) -> Contact:
    """The :class:`Contact` of the skin posed at ``vertices (n, 3)`` (same topology as ``pp``); ``thumb_bones``
    the bones whose skin the thumb's distance is measured to."""
    v = np.asarray(vertices, float)
    if v.shape != (len(pp.labels), 3) or not np.isfinite(v).all():
        raise MeshError(f"expected {len(pp.labels)} finite posed vertices, got an array of shape {v.shape}")
    depth, into, pair = depths(pp.surfaces, v)
    palm_part = pp.surfaces.closed[PALM]
    palm = geometry.MeshQuery(v, palm_part.faces[:palm_part.n_skin])
    tip_palm = {}
    for d in naming.FINGERS:
        ids = pp.tips[d]
        inside = depth[ids][into[ids] == PALM]
        tip_palm[d] = -float(inside.max()) if len(inside) else float(palm.closest(v[ids])[1].min())
    pad_gap = min(_pad_gap(v, pp, 1, 2), _pad_gap(v, pp, 2, 1))
    thumb = np.flatnonzero(pp.labels == 1)
    thumb_to = {}
    for name in thumb_bones:
        b = pp.bone_names.index(name)
        thumb_to[name] = _distance_to_faces(v, _faces_within(pp.faces, np.flatnonzero(pp.bones == b)), v[thumb])
    return Contact(depth=depth, into=into, pair_depth=pair, tip_palm=tip_palm, pad_gap=pad_gap, thumb_to=thumb_to)


def _pad_gap(v, pp: Parts, a: int, b: int) -> float:
    """The least distance from digit ``a``'s pad vertices to digit ``b``'s pad surface."""
    if not len(pp.pads[a]) or not len(pp.pads[b]):
        return float("inf")
    return _distance_to_faces(v, _faces_touching(pp.faces, pp.pads[b]), v[pp.pads[a]])


def _faces_within(faces, ids) -> np.ndarray:
    """The faces whose three corners are all among ``ids``."""
    mask = np.zeros(faces.max() + 1, bool)
    mask[ids] = True
    return faces[mask[faces].all(axis=1)]


def _faces_touching(faces, ids) -> np.ndarray:
    """The faces with a corner among ``ids`` (the surface of a patch of vertices, to its one-ring)."""
    mask = np.zeros(faces.max() + 1, bool)
    mask[ids] = True
    return faces[mask[faces].any(axis=1)]
