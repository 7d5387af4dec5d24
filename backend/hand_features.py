"""The digits and the wrist of any hand mesh, found from its surface alone (no pose, orientation, elongation
or resolution assumed): where :mod:`.rigging` starts its fit.

Geodesic distances run along the surface (Dijkstra on the edge graph of the skin, its largest part by
area, split seams welded): a fingertip stays a geodesic extremity when the finger is curled against the
palm, spread or clawed, because the shortest way to it still runs along the finger. :func:`find_digits`:

1. **Extremities**: the maxima of the mean geodesic distance to a farthest-point sample of the surface
   (:func:`farthest_points`), each with its persistence (:func:`persistent_maxima`: how far the value
   descends from it before its region meets a higher maximum's; a digit's is about its length beyond the
   web, a skin bump's a millimetre).
2. **Digits**: an extremity's rings of equal geodesic distance (:func:`rings`, exact level curves however
   coarse the mesh) stay narrow for a digit's length (a tube) and widen at once at a wrist end. A hand has
   five; fewer is no hand, refused with the count. A digit ends where its rings widen into the palm: its
   base and its length along the surface, which no pose changes.
3. **The wrist end**: an open boundary long enough to be a cut; else a flat cap (:func:`flat_cap`); else
   the widest persistent extremity (a forearm); else the place farthest from the five digits.
4. **Which digit is which**: the thumb's base lies nearest the wrist end along the surface; the fingers
   follow along the knuckle line from the thumb's side.

Then :func:`wrist_at` finds the wrist: the ring of equal geodesic distance from the wrist end at the
reference's palm length (:class:`Proportions`, measured on the reference by these same definitions;
scaled by the fingers' lengths) before the fingers' bases; its extremes across are the radial and ulnar
wrist points. :func:`side_from_shape` tells the side from the fingers' curl, with a confidence (none for
a flat hand, where the fit must decide). Everything is in millimetres, in the mesh's frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra

from . import geometry, naming
from .errors import MeshError

# Modelling choices, each measured on the rigging family (tests/shapes.py; docs/rigging.md has the figures).
# --- Sampling and extremities ------------------------------------------------------------------------------
FARTHEST_SAMPLES = 12        # farthest-point samples whose mean geodesic distance has the extremities as maxima
WELD_FRACTION = 1e-6         # vertices closer than this fraction of the mesh's extent are one (split seams)
# An extremity counts when its persistence (mm of mean geodesic distance) is at least this share of the
# most persistent finite one's and this many mm: a digit's came to 28-68 mm on the family, a skin bump's
# under 1.5 mm, a cut's own rim maxima 7-27 mm (no digits: they lie on the cut, or are blunt).
MIN_PERSISTENCE_SHARE = 0.15
MIN_PERSISTENCE_MM = 10.0
# --- Digit profiles: rings of equal geodesic distance from an extremity ------------------------------------
RING_STEP_MM = 2.0           # one ring every this many mm from the tip ...
PROFILE_REACH_MM = 160.0     # ... up to this (a thumb with its metacarpal: ~120 mm)
DIGIT_PROBE_MM = (12.0, 26.0)   # a digit's rings between these distances from its tip ...
DIGIT_MAX_RADIUS_MM = 14.0   # ... have radii under this (the family's: 5-10 mm; a wrist end's reach 15-27)
BASE_WIDENING = 1.6          # a digit ends where its ring's radius first exceeds this times its median radius


@dataclass(frozen=True, eq=False)
class Extremity:
    """A maximum of the mean geodesic distance: its ``vertex``, ``persistence`` (mm; ``inf`` for the highest)
    and the ``saddle`` vertex where its region meets a higher one's."""

    vertex: int
    persistence: float
    saddle: int


@dataclass(frozen=True, eq=False)
class Digit:
    """One digit: its ``tip`` vertex and point, its ``base`` (the centre of its last narrow ring, inside the
    digit where it meets the palm), its ``length`` (mm along the surface from the tip to the base) and the
    centres of its rings from the tip (``axis (k, 3)``)."""

    tip_vertex: int
    tip: np.ndarray
    base: np.ndarray
    length: float
    axis: np.ndarray


# ---------------------------------------------------------------------------------------------------------
# The surface and its geodesics
# ---------------------------------------------------------------------------------------------------------
def weld(vertices, faces, fraction=WELD_FRACTION):
    """Faces over welded vertices: vertices closer than ``fraction`` of the extent are one (a mesh split at
    its UV seams is one surface). Returns ``(welded id of each vertex (n,), faces (m, 3))``."""
    v = np.asarray(vertices, float)
    if not len(v):
        return np.zeros(0, np.int64), np.asarray(faces, np.int64)
    tol = max(float(np.ptp(v, axis=0).max()) * fraction, 1e-12)
    q = np.round((v - v.min(axis=0)) / tol).astype(np.int64)
    span = q.max(axis=0) + 1
    _, inv = np.unique((q[:, 0] * span[1] + q[:, 1]) * span[2] + q[:, 2], return_inverse=True)
    inv = inv.ravel()
    return inv, inv[np.asarray(faces, np.int64)]


def welded_faces(vertices, faces) -> np.ndarray:
    """``(m, 3)`` the faces over one representative vertex of each welded group (:func:`weld`; its lowest
    id), so that a split seam is no boundary."""
    wid, wf = weld(vertices, faces)
    first = np.full(int(wid.max()) + 1 if len(wid) else 0, len(wid), np.int64)
    np.minimum.at(first, wid, np.arange(len(wid)))
    return first[wf]


def _edge_keys(faces, n):
    """``(3m,)`` int64 keys ``min * n + max`` of the faces' edges (one per face side) and the edges ``(3m, 2)``."""
    e = np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1)
    return e[:, 0] * np.int64(n) + e[:, 1], e


def skin_part(vertices, faces):
    """The skin: the largest connected part by area, its parts joined across split seams (:func:`weld`).
    Returns ``(vertex ids of the part (k,), its faces renumbered (m, 3))``; loose shells (nails, rings,
    eyes) are left out."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(v)
    wid, wf = weld(v, f)
    m = int(wid.max()) + 1 if n else 0
    good = (wf[:, 0] != wf[:, 1]) & (wf[:, 1] != wf[:, 2]) & (wf[:, 0] != wf[:, 2])
    comp = geometry.connected_components(wf[good], m)
    area = np.bincount(comp[wf[good, 0]], weights=geometry.face_areas(v, f[good]), minlength=comp.max() + 1)
    keep = np.flatnonzero(comp[wid] == int(np.argmax(area)))
    remap = -np.ones(n, np.int64)
    remap[keep] = np.arange(len(keep))
    return keep, remap[f[np.all(remap[f] >= 0, axis=1)]]


def surface_graph(vertices, faces) -> sp.csr_matrix:
    """``(n, n)`` symmetric sparse edge lengths of a triangle mesh, its vertices welded (:func:`weld`: a
    seam's two copies are joined by a zero-length edge, stored as a tiny one so that it counts)."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(v)
    wid, _ = weld(v, f)
    order = np.argsort(wid, kind="stable")
    same = np.flatnonzero(np.diff(wid[order]) == 0)
    keys, _ = _edge_keys(f, n)
    seams = np.sort(np.column_stack([order[same], order[same + 1]]), axis=1)
    keys = np.concatenate([keys, seams[:, 0] * np.int64(n) + seams[:, 1]])
    keys = np.unique(keys)
    e = np.column_stack([keys // n, keys % n])
    e = e[e[:, 0] != e[:, 1]]
    w = np.maximum(np.linalg.norm(v[e[:, 0]] - v[e[:, 1]], axis=1), 1e-9)
    g = sp.coo_matrix((np.concatenate([w, w]), (np.concatenate([e[:, 0], e[:, 1]]),
                                                np.concatenate([e[:, 1], e[:, 0]]))), shape=(n, n))
    return g.tocsr()


def geodesic(graph, sources, limit=np.inf) -> np.ndarray:
    """``(n,)`` geodesic distance (along the edges) from the nearest of ``sources``; ``inf`` beyond ``limit``."""
    # (directed: the graph holds both directions of every edge, so scipy need not add its transpose each call)
    return dijkstra(graph, directed=True, indices=np.atleast_1d(sources), limit=limit, min_only=True)


def farthest_points(graph, k, start=0):
    """``k`` farthest-point samples of the surface (the first the vertex farthest from ``start``) and
    their geodesic distances ``(k, n)``."""
    d = geodesic(graph, [start])
    d[~np.isfinite(d)] = -1.0
    ids, rows = [], []
    nearest = np.full(graph.shape[0], np.inf)
    nxt = int(np.argmax(d))
    for _ in range(k):
        ids.append(nxt)
        row = geodesic(graph, [nxt])
        rows.append(row)
        nearest = np.minimum(nearest, row)
        nxt = int(np.argmax(np.where(np.isfinite(nearest), nearest, -1.0)))
    return np.array(ids), np.array(rows)


def persistent_maxima(values, graph) -> list:
    """The maxima of ``values (n,)`` over the graph with their persistence (0-dimensional, superlevel sets:
    sweeping down from the highest value, a maximum's region is born at it and dies, merged into an older
    one's, at a saddle). Highest persistence first; the highest maximum's persistence is ``inf``."""
    values = np.asarray(values, float)
    n = len(values)
    order = np.argsort(-values, kind="stable")
    rank = np.empty(n, np.int64)
    rank[order] = np.arange(n)
    indptr, indices = graph.indptr, graph.indices
    parent = np.full(n, -1, np.int64)
    peak = np.full(n, -1, np.int64)
    par = parent.tolist()
    pk = peak.tolist()
    rk = rank.tolist()
    val = values.tolist()
    ip, ix = indptr.tolist(), indices.tolist()
    out = []

    def find(a):
        root = a
        while par[root] != root:
            root = par[root]
        while par[a] != root:
            par[a], a = root, par[a]
        return root

    for v in order.tolist():
        r_v = rk[v]
        roots = {find(u) for u in ix[ip[v]:ip[v + 1]] if rk[u] < r_v}
        if not roots:
            par[v] = v
            pk[v] = v
            continue
        ranked = sorted(roots, key=lambda r: rk[pk[r]])
        keep = ranked[0]
        for r in ranked[1:]:
            out.append(Extremity(pk[r], val[pk[r]] - val[v], v))
            par[r] = keep
        par[v] = keep
    for v in range(n):
        if par[v] == v:
            out.append(Extremity(pk[v], np.inf, pk[v]))
    out.sort(key=lambda e: -e.persistence)
    return out


def rim_edges(faces) -> np.ndarray:
    """``(k, 2)`` the edges used by one face only (the open boundary), each as it runs in its face."""
    f = np.asarray(faces, np.int64)
    n = int(f.max()) + 1 if len(f) else 0
    keys, _ = _edge_keys(f, n)
    _, inv, counts = np.unique(keys, return_inverse=True, return_counts=True)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    return e[counts[inv.ravel()] == 1]


def boundary_loops(faces) -> list:
    """The open boundary of a mesh as loops: one vertex-id array per connected run of boundary edges
    (edges used by one face only), longest first by vertex count."""
    f = np.asarray(faces, np.int64)
    rim = rim_edges(f)
    if not len(rim):
        return []
    ids, inv = np.unique(rim, return_inverse=True)
    inv = inv.reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(rim)), (inv[:, 0], inv[:, 1])), shape=(len(ids), len(ids)))
    k, lab = connected_components(g, directed=False)
    loops = [ids[lab == c] for c in range(k)]
    return sorted(loops, key=len, reverse=True)


def _crossings(vertices, edges, distance, step, reach):
    """Where the levels ``step, 2 step, ...`` (under ``reach``) of ``distance (n,)`` cross the mesh's
    ``edges (E, 2)`` (linear along each edge, exact however coarse the mesh): ``(level index (k,), points
    (k, 3))``, level ``i`` being ``(i + 1) step``."""
    da, db = distance[edges[:, 0]], distance[edges[:, 1]]
    finite = np.isfinite(da) & np.isfinite(db)
    e, da, db = edges[finite], da[finite], db[finite]
    lo, hi = np.minimum(da, db), np.maximum(da, db)
    first = np.floor(lo / step).astype(np.int64) + 1            # the levels k step with lo < k step <= hi
    last = np.floor(np.minimum(hi, reach - 1e-9) / step).astype(np.int64)
    ok = last >= first
    e, da, db, first, last = e[ok], da[ok], db[ok], first[ok], last[ok]
    count = last - first + 1
    rows = np.repeat(np.arange(len(e)), count)
    k = first[rows] + np.arange(len(rows)) - np.repeat(np.cumsum(count) - count, count)
    w = ((k * step - da[rows]) / (db[rows] - da[rows]))[:, None]
    v = np.asarray(vertices, float)
    return k - 1, v[e[rows, 0]] * (1 - w) + v[e[rows, 1]] * w


def level_points(vertices, edges, distance, level) -> np.ndarray:
    """``(k, 3)`` the points where the curve of equal ``distance (n,)`` at ``level`` crosses the ``edges``."""
    da, db = distance[edges[:, 0]], distance[edges[:, 1]]
    sel = (np.minimum(da, db) < level) & (np.maximum(da, db) >= level) & np.isfinite(da) & np.isfinite(db)
    w = ((level - da[sel]) / (db[sel] - da[sel]))[:, None]
    v = np.asarray(vertices, float)
    return v[edges[sel, 0]] * (1 - w) + v[edges[sel, 1]] * w


def rings(vertices, edges, distance, step=RING_STEP_MM, reach=PROFILE_REACH_MM):
    """The rings of equal geodesic ``distance`` every ``step`` mm up to ``reach``: their levels ``(k,)``,
    ``centres (k, 3)`` and ``radii (k,)`` (RMS distance of the ring's points from its centre; ``nan`` where
    the level does not cross the mesh)."""
    levels = np.arange(step, reach, step)
    k, p = _crossings(vertices, edges, distance, step, reach)
    m = len(levels)
    k = np.minimum(k, m - 1)
    count = np.bincount(k, minlength=m).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        centres = np.column_stack([np.bincount(k, weights=p[:, a], minlength=m) for a in range(3)]) / count[:, None]
        sq = np.bincount(k, weights=(p ** 2).sum(axis=1), minlength=m) / count
    radii = np.sqrt(np.maximum(sq - (centres ** 2).sum(axis=1), 0.0))
    return levels, centres, radii


# ---------------------------------------------------------------------------------------------------------
# The hand
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Surface:
    """The skin's geodesic context: ``vertices (n, 3)``, ``faces``, ``graph`` (edge lengths), ``edges (E, 2)``."""

    vertices: np.ndarray
    faces: np.ndarray
    graph: sp.csr_matrix
    edges: np.ndarray

    @classmethod
    def of(cls, vertices, faces) -> "Surface":
        g = surface_graph(vertices, faces)
        return cls(np.asarray(vertices, float), np.asarray(faces, np.int64), g, np.array(sp.triu(g).nonzero()).T)


def _profile(surface: Surface, vertex):
    """Rings of equal geodesic distance from ``vertex``: ``(distances (n,), levels, centres, radii)``."""
    d = geodesic(surface.graph, [vertex])      # (unlimited: a long edge must cross the levels it spans)
    return (d,) + rings(surface.vertices, surface.edges, d)


def _is_digit(levels, radii) -> bool:
    """A tube: its rings between :data:`DIGIT_PROBE_MM` from the tip all narrower than :data:`DIGIT_MAX_RADIUS_MM`."""
    probe = (levels >= DIGIT_PROBE_MM[0]) & (levels <= DIGIT_PROBE_MM[1])
    r = radii[probe]
    return bool(len(r) and np.all(np.isfinite(r)) and r.max() <= DIGIT_MAX_RADIUS_MM)


def _digit(surface: Surface, vertex, profile) -> Digit:
    """The digit at the extremity ``vertex``: it ends at the first ring beyond the probe whose radius exceeds
    :data:`BASE_WIDENING` times the median radius of the rings before it (or where the rings stop)."""
    _, levels, centres, radii = profile
    start = int(np.searchsorted(levels, DIGIT_PROBE_MM[0]))
    end = len(levels) - 1
    for k in range(int(np.searchsorted(levels, DIGIT_PROBE_MM[1])), len(levels)):
        if not np.isfinite(radii[k]) or radii[k] > BASE_WIDENING * np.median(radii[start:k]):
            end = k - 1
            break
    return Digit(tip_vertex=int(vertex), tip=surface.vertices[vertex].copy(), base=centres[end].copy(),
                 length=float(levels[end]), axis=centres[:end + 1].copy())


# --- The wrist end ------------------------------------------------------------------------------------------
MIN_CUT_PERIMETER_MM = 90.0  # an open boundary this long is a cut (a digit's circumference is under 2 pi 14 mm)
CUT_CLEARANCE_MM = 20.0      # no digit's tip lies this near a cut along the surface (the cut's own rim maxima do)
CAP_ANGLE_DEG = 8.0          # a flat cap's neighbouring faces turn less than this ...
CAP_FLATNESS_MM = 2.0        # ... lie this near its plane (the reference's own cap: 1.0 mm) ...
CAP_MIN_AREA_MM2 = 700.0     # ... and cover at least this (a disc of 15 mm radius; a wrist's cut ~1,800 mm^2)
CAP_REACH_MM = 40.0          # a cap is the wrist end when the widest extremity lies this near it (or there is none)


def flat_cap(surface: Surface, avoid=None) -> np.ndarray | None:
    """The vertices of the largest flat cap of the skin: a connected region of faces, neighbours turning less
    than :data:`CAP_ANGLE_DEG`, within :data:`CAP_FLATNESS_MM` of its plane, covering at least
    :data:`CAP_MIN_AREA_MM2`, compact (its extent across at least a third of its length: a low-poly
    forearm's flat strips are long) and holding none of the ``avoid (n,)`` bool vertices (the digits);
    ``None`` when there is none."""
    v, f = surface.vertices, welded_faces(surface.vertices, surface.faces)
    fn = geometry.face_normals(v, f)
    area = geometry.face_areas(v, f)
    n = len(v)
    keys, _ = _edge_keys(f, n)
    face_of = np.tile(np.arange(len(f)), 3)
    order = np.argsort(keys, kind="stable")
    pair = np.flatnonzero(keys[order][1:] == keys[order][:-1])
    a, b = face_of[order[pair]], face_of[order[pair + 1]]
    smooth = np.einsum("ij,ij->i", fn[a], fn[b]) > np.cos(np.radians(CAP_ANGLE_DEG))
    g = sp.coo_matrix((np.ones(int(smooth.sum())), (a[smooth], b[smooth])), shape=(len(f), len(f)))
    k, lab = connected_components(g, directed=False)
    region_area = np.bincount(lab, weights=area, minlength=k)
    best = None
    for c in np.argsort(-region_area):
        if region_area[c] < CAP_MIN_AREA_MM2:
            break
        faces = np.flatnonzero(lab == c)
        ids = np.unique(f[faces])
        if avoid is not None and avoid[ids].any():
            continue
        p = v[ids] - v[ids].mean(axis=0)
        _, sv, vt = np.linalg.svd(p, full_matrices=False)
        if np.abs(p @ vt[2]).max() > CAP_FLATNESS_MM:
            continue
        extent = np.ptp(p @ vt[:2].T, axis=0)
        if extent[1] < extent[0] / 3:
            continue
        best = ids
        break
    return best


@dataclass(frozen=True, eq=False)
class Digits:
    """What :func:`find_digits` finds: the skin (``keep``, ``surface``), its ``digits`` 1-5, what the
    wrist end is (``end``: an open cut, a flat cap, a blunt end or the far side) and ``to_end (n,)`` the
    geodesic distance from it."""

    keep: np.ndarray
    surface: Surface
    digits: dict
    end: str
    to_end: np.ndarray

    def tips(self) -> dict:
        """``tip1`` ... ``tip5`` (the landmark names) -> the tips' points."""
        return {naming.tip(d): dg.tip.copy() for d, dg in self.digits.items()}

    def base_level(self, d) -> float:
        """The geodesic distance from the wrist end to digit ``d``'s base (its tip's less its length)."""
        dg = self.digits[d]
        return float(self.to_end[dg.tip_vertex] - dg.length)


def find_digits(vertices, faces) -> Digits:
    """The five digits and the wrist end of a hand mesh (module docstring, steps 1-3); a mesh without five
    digits is refused with what was found."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1:] != (3,) or f.ndim != 2 or f.shape[1:] != (3,) or not len(f):
        raise MeshError("the mesh needs (n, 3) vertices and (m, 3) triangles")
    if not np.isfinite(v).all():
        raise MeshError("the mesh has NaN or infinite vertex coordinates")
    if f.min() < 0 or f.max() >= len(v):
        raise MeshError(f"the mesh's triangles name vertices outside 0-{len(v) - 1}")
    keep, fk = skin_part(v, f)
    if len(keep) < 50:
        raise MeshError(f"the mesh is too small to be a hand ({len(keep)} vertices in its largest part, fewer "
                        f"than 50)")
    s = Surface.of(v[keep], fk)
    _, D = farthest_points(s.graph, FARTHEST_SAMPLES)
    found = persistent_maxima(D.mean(axis=0), s.graph)
    finite = [e.persistence for e in found if np.isfinite(e.persistence)]
    floor = max(MIN_PERSISTENCE_SHARE * (max(finite) if finite else 0.0), MIN_PERSISTENCE_MM)
    candidates = [e for e in found if e.persistence >= floor and e.persistence > 0]
    # an open boundary long enough is the cut: its rim makes maxima of its own, no digits
    cut = None
    loops = boundary_loops(welded_faces(s.vertices, fk))
    if loops:
        loop = loops[0]
        perimeter = _loop_length(s, loop)
        if perimeter >= MIN_CUT_PERIMETER_MM:
            cut = loop
    near_cut = geodesic(s.graph, cut, limit=CUT_CLEARANCE_MM) if cut is not None else np.full(len(keep), np.inf)
    digits, blunt = [], []
    for e in candidates:
        if np.isfinite(near_cut[e.vertex]):         # the cut's rim makes maxima of its own
            continue
        prof = _profile(s, e.vertex)
        if _is_digit(prof[1], prof[3]):
            digits.append(_digit(s, e.vertex, prof))
        else:
            blunt.append(e)
    if len(digits) < 5:
        raise MeshError(f"found {len(digits)} digit-like extremit{'y' if len(digits) == 1 else 'ies'} on the mesh's "
                        f"surface, and a hand has 5 digits: is it a hand? (a digit is a tube at least "
                        f"{DIGIT_PROBE_MM[1]:.0f} mm long and under {2 * DIGIT_MAX_RADIUS_MM:.0f} mm thick)")
    digits = digits[:5]
    cap = None
    if cut is None:
        tips = np.isfinite(geodesic(s.graph, [dg.tip_vertex for dg in digits], limit=DIGIT_PROBE_MM[1]))
        cap = flat_cap(s, avoid=tips)             # (not a digit's own end, flattened; a cut may reach a thumb)
        if cap is not None and blunt and not np.isfinite(
                geodesic(s.graph, cap, limit=CAP_REACH_MM)[blunt[0].vertex]):
            cap = None                            # a flat patch elsewhere (a low-poly palm), not the wrist's end
    if cut is not None:
        end, sources = "open cut", cut
    elif cap is not None:
        end, sources = "flat cap", cap
    elif blunt:
        end, sources = "blunt end", np.array([blunt[0].vertex])
    else:       # (no persistent extremity of its own: a hand cut short, across the palm)
        far = np.sum([geodesic(s.graph, [dg.tip_vertex]) for dg in digits], axis=0)
        end, sources = "far side", np.array([int(np.argmax(far))])
    to_end = geodesic(s.graph, sources)
    base = [to_end[dg.tip_vertex] - dg.length for dg in digits]
    thumb = digits[int(np.argmin(base))]
    fingers = [dg for dg in digits if dg is not thumb]
    pts = np.array([dg.base for dg in fingers])
    line = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]
    pos = (pts - pts.mean(axis=0)) @ line
    if (thumb.base - pts.mean(axis=0)) @ line < 0:
        pos = -pos
    ordered = [fingers[k] for k in np.argsort(-pos)]          # from the thumb's side: index to little
    return Digits(keep=keep, surface=s, digits={1: thumb, **dict(zip((2, 3, 4, 5), ordered))}, end=end,
                  to_end=to_end)


def _loop_length(surface: Surface, loop) -> float:
    """Length of the boundary edges among the vertices of ``loop``."""
    inside = np.zeros(len(surface.vertices), bool)
    inside[loop] = True
    rim = rim_edges(surface.faces)
    rim = rim[inside[rim[:, 0]] & inside[rim[:, 1]]]
    return float(np.linalg.norm(surface.vertices[rim[:, 0]] - surface.vertices[rim[:, 1]], axis=1).sum())


# --- The wrist and the side ---------------------------------------------------------------------------------
SIDE_FULL_TURN = np.radians(20.0)   # the fingers' mean curl that makes the side certain
SIDE_TIP_RINGS = 3                  # rings at the tip left out of a finger's curl (their centres wander)
# The curl is summed over chords of the axis about this long, not ring to ring: the rings' centres wander by
# a fraction of a millimetre with the skin's bumps, and over 2 mm steps that read as a curl of up to 15
# degrees on straight fingers (a right hand of survey proportions came out "left, 66% sure" and was refused
# when rigged as the right hand it is). Over 12 mm chords the straight fingers of 24 survey people read
# within 23% either way, the curled hands of the rigging family 100% (docs/rigging.md).
SIDE_CHORD_MM = 12.0


@dataclass(frozen=True, eq=False)
class Proportions:
    """A reference hand measured by :func:`find_digits`' own definitions, so that its biases cancel: the
    geodesic ``palm`` length from the wrist landmarks' level to the mean base level of the four fingers, over
    the fingers' median ``finger`` length (both mm), the four fingers' ``bases (4, 3)``, index to little, and
    the ``wrist_width`` between the wrist landmarks (mm)."""

    palm: float
    finger: float
    bases: np.ndarray
    wrist_width: float

    @property
    def palm_per_finger(self) -> float:
        return self.palm / self.finger


def proportions(ref) -> Proportions:
    """:class:`Proportions` of a reference hand (its rest skin and its wrist landmarks)."""
    found = find_digits(ref.skin_vertices, ref.skin_faces)
    where = -np.ones(len(ref.skin_vertices), np.int64)
    where[found.keep] = np.arange(len(found.keep))
    wrist = np.mean([found.to_end[where[ref.landmark_vertices[n]]] for n in ("wrist_radial", "wrist_ulnar")])
    knuckles = np.mean([found.base_level(d) for d in naming.FINGERS])
    return Proportions(palm=float(knuckles - wrist),
                       finger=float(np.median([found.digits[d].length for d in naming.FINGERS])),
                       bases=np.array([found.digits[d].base for d in naming.FINGERS]),
                       wrist_width=float(np.linalg.norm(ref.landmarks["wrist_radial"] - ref.landmarks["wrist_ulnar"])))


def palm_length(found: Digits, props: Proportions) -> float:
    """The palm's length the found digits suggest (mm along the surface): the reference's palm length per
    finger length, times the fingers' median length."""
    return props.palm_per_finger * float(np.median([found.digits[d].length for d in naming.FINGERS]))


def wrist_level(found: Digits, props: Proportions) -> float:
    """The geodesic distance from the wrist end at which the wrist lies: the reference's palm length, scaled
    by the fingers' lengths (:func:`palm_length`), before the fingers' bases (negative: beyond a cut across
    the palm)."""
    knuckles = np.mean([found.base_level(d) for d in naming.FINGERS])
    return float(knuckles - palm_length(found, props))


def wrist_at(found: Digits, level: float, props: Proportions):
    """``(centre, radial, ulnar)``: the ring of equal geodesic distance ``level`` from the wrist end, its
    centre and the extremes of its widest direction (radial: the thumb's side). A level nearer the end than
    one ring (a hand cut across the palm, its wrist missing) takes that ring's centre and direction, moved
    out along the hand (away from the knuckles) by the difference, and the reference's wrist width scaled
    by the knuckles' breadth (the cut's own width is the palm's)."""
    near = max(level, RING_STEP_MM)
    pts = level_points(found.surface.vertices, found.surface.edges, found.to_end, near)
    if len(pts) < 3:
        raise MeshError("the hand's wrist could not be found (no ring of the surface at the wrist's level): "
                        "give landmarks")
    c = pts.mean(axis=0)
    across = np.linalg.svd(pts - c, full_matrices=False)[2][0]
    w = (pts - c) @ across
    a, b = pts[int(np.argmax(w))], pts[int(np.argmin(w))]
    if near > level:
        bases = np.array([found.digits[d].base for d in naming.FINGERS])
        out = c - bases.mean(axis=0)
        c = c + (near - level) * out / np.linalg.norm(out)
        half = 0.5 * props.wrist_width * (np.linalg.norm(bases[0] - bases[-1])
                                          / np.linalg.norm(props.bases[0] - props.bases[-1]))
        a, b = c + half * across, c - half * across
    thumb = found.digits[1].base
    return (c, a, b) if (a - b) @ (thumb - c) > 0 else (c, b, a)


def side_from_shape(found: Digits, centre) -> tuple[str, float]:
    """The side the shape suggests, and how surely (0-1), for the wrist's ``centre``. Fingers flex toward
    the palm, so each finger's axis (its rings' centres, base to tip) turns about one direction: the sum of
    the turns ``t_i x t_i+1`` of its unit steps (chords of about :data:`SIDE_CHORD_MM`; each the sine of its
    turn). A right hand's flexion turns positively about its radial direction (from the little finger's base
    to the index's), a left hand's negatively. The mean turn of the four fingers, over
    :data:`SIDE_FULL_TURN`, is the confidence: a flat hand tells nothing, and a fist (a curl beyond half a
    turn) still tells, where a tip's position would not."""
    knuckles = np.mean([found.digits[d].base for d in naming.FINGERS], axis=0)
    distal = knuckles - centre
    distal /= np.linalg.norm(distal)
    radial = found.digits[2].base - found.digits[5].base      # along the knuckles: surer than the wrist's line
    radial -= (radial @ distal) * distal
    radial /= np.linalg.norm(radial)
    turns = []
    for d in naming.FINGERS:
        axis = found.digits[d].axis[::-1]                     # base to tip
        axis = axis[np.all(np.isfinite(axis), axis=1)]
        axis = axis[:len(axis) - SIDE_TIP_RINGS]                  # the tip's smallest rings wander
        # chords of about SIDE_CHORD_MM over the whole axis, its last ring included, and at least two
        chords = max(2, round((len(axis) - 1) * RING_STEP_MM / SIDE_CHORD_MM))
        picks = np.unique(np.round(np.linspace(0, len(axis) - 1, min(chords + 1, len(axis)))).astype(int))
        steps = np.diff(axis[picks], axis=0)
        steps /= np.maximum(np.linalg.norm(steps, axis=1, keepdims=True), 1e-9)
        turns.append(float(np.cross(steps[:-1], steps[1:]).sum(axis=0) @ radial) if len(steps) > 1 else 0.0)
    cue = float(np.mean(turns))
    return ("right" if cue >= 0 else "left"), float(min(abs(cue) / SIDE_FULL_TURN, 1.0))


def digit_regions(found: Digits) -> np.ndarray:
    """``(n,)`` the digit (1-5) of each skin vertex that lies on a digit (nearer its tip, along the surface,
    than the digit's length), 0 elsewhere."""
    out = np.zeros(len(found.surface.vertices), np.int64)
    best = np.full(len(out), np.inf)
    for d, dg in found.digits.items():
        dist = geodesic(found.surface.graph, [dg.tip_vertex], limit=dg.length)
        mine = dist < best
        out[mine] = d
        best[mine] = dist[mine]
    return out


def closed_skin(vertices, faces):
    """``(vertices, faces)`` with every open boundary loop closed by a fan from its centroid (each fan
    triangle wound against its rim edge's face), so that inside and outside mean something for a skin cut
    open at the wrist; split seams welded (:func:`welded_faces`); the mesh itself when it has no boundary."""
    v = np.asarray(vertices, float)
    f = welded_faces(v, faces)
    rim = rim_edges(f)
    if not len(rim):
        return v, f
    new_v, new_f = [v], [f]
    n = len(v)
    for loop in boundary_loops(f):
        mine = np.isin(rim[:, 0], loop)
        new_v.append(v[loop].mean(axis=0)[None])
        new_f.append(np.column_stack([rim[mine, 1], rim[mine, 0], np.full(int(mine.sum()), n)]))
        n += 1
    return np.vstack(new_v), np.vstack(new_f)
