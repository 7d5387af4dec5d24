"""Correspondences between a posed model and a scan (paper 1 eq. 7): for each model vertex the closest scan
point whose normal is within a threshold angle of the model normal; points on a hole's border, far points
and points without a compatible neighbour are dropped.

:func:`reverse_match` gives the other direction (each scan point to its closest compatible model vertex),
which the articulated fit adds to eq. 7: a one-sided energy is content with a finger that lies straight
on the scan of its bent self's proximal part, or on a neighbour, and leaves the rest of the scanned finger
unexplained; the scan-to-model term makes every scanned point pull on the part of the model nearest to it.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from .. import geometry
from ..hand_features import rim_edges


@dataclass(eq=False)
class ScanIndex:
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    border: np.ndarray      # (n,) bool: vertex on a hole's or a cut's border
    tree: cKDTree
    query: geometry.MeshQuery
    sample: np.ndarray      # scan vertex ids used for scan-to-model matches (a fixed, even subset)

    @cached_property
    def sample_points(self) -> np.ndarray:
        """``(s, 3)`` the sampled scan points (:attr:`sample`)."""
        return self.vertices[self.sample]

    @cached_property
    def sample_normals(self) -> np.ndarray:
        """``(s, 3)`` the scan's normals at its sampled points."""
        return self.normals[self.sample]

    @cached_property
    def sample_tree(self) -> cKDTree:
        """A k-d tree of the sampled scan points (:attr:`sample`): the coarse searches score on it."""
        return cKDTree(self.sample_points)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """``(m, 3)`` the scan's unit face normals."""
        return geometry.face_normals(self.vertices, self.faces)

    @classmethod
    def build(cls, vertices, faces):
        v = np.asarray(vertices, float)
        f = np.asarray(faces, np.int64)
        border = np.zeros(len(v), bool)
        border[rim_edges(f).ravel()] = True
        normals = geometry.vertex_normals(v, f)
        # a fixed pseudo-random subset of about the reference skin's density (deterministic for a scan)
        n_sample = min(len(v), SCAN_SAMPLE)
        sample = np.sort(np.random.default_rng(0).permutation(len(v))[:n_sample])
        sample = sample[~border[sample]]
        return cls(v, f, normals, border, cKDTree(v), geometry.MeshQuery(v, f), sample)


SCAN_SAMPLE = 15000


def nearest_compatible(tree: cKDTree, points, point_normals, normals, cos_min, max_dist, k):
    """For each point, the index of its nearest neighbour in ``tree`` (of the points whose normals are
    ``normals``) among the ``k`` nearest within ``max_dist`` whose normal is within the angle of
    ``cos_min`` of the point's own; -1 for none. The nearest neighbour alone is asked first, and only the
    points whose nearest is incompatible ask for ``k``: most are settled by the first, and the answer is the
    same as asking every point for ``k``."""
    d, j = tree.query(points, k=1, distance_upper_bound=max_dist)
    out = np.full(len(points), -1, dtype=np.intp)
    found = np.isfinite(d)
    ok = found.copy()
    ok[found] = np.einsum("nc,nc->n", normals[j[found]], point_normals[found]) >= cos_min
    out[ok] = j[ok]
    again = np.flatnonzero(found & ~ok)
    if len(again) and k > 1:
        d, j = tree.query(points[again], k=k, distance_upper_bound=max_dist)
        valid = np.isfinite(d)
        jj = np.where(valid, j, 0)
        good = valid & (np.einsum("nkc,nc->nk", normals[jj], point_normals[again]) >= cos_min)
        has = good.any(axis=1)
        out[again[has]] = jj[has, np.argmax(good[has], axis=1)]
    return out


def match(index: ScanIndex, points, normals, max_angle_deg=72.0, max_dist=20.0, k=12):
    """For each point: the nearest normal-compatible scan vertex among its ``k`` nearest. Returns (model ids,
    targets, target normals) of the accepted matches (not on a hole's border)."""
    tgt = nearest_compatible(index.tree, points, normals, index.normals, np.cos(np.radians(max_angle_deg)),
                             max_dist, k)
    rows = np.flatnonzero(tgt >= 0)
    tgt = tgt[rows]
    keep = ~index.border[tgt]
    rows, tgt = rows[keep], tgt[keep]
    return rows, index.vertices[tgt], index.normals[tgt]


def surface_match(index: ScanIndex, points, normals, max_angle_deg=60.0, max_dist=10.0):
    """Closest points on the scan surface (for the elastic stage), filtered like :func:`match`: the closest
    on the faces of the nearest centroids (``MeshQuery.closest(widen=False)``; the stage refreshes its
    matches every step, and a match a tenth of a millimetre short of the closest only shifts it a little)."""
    cp, d, fid, bary = index.query.closest(points, max_dist=max_dist, widen=False)
    fn = index.face_normals[fid]
    ok = (d <= max_dist) & (np.einsum("ij,ij->i", fn, normals) >= np.cos(np.radians(max_angle_deg)))
    ok &= ~index.border[index.faces[fid]].any(axis=1)
    rows = np.flatnonzero(ok)
    return rows, cp[rows], fn[rows]


def reverse_match(index: ScanIndex, model_points, model_normals, rows_of, max_angle_deg=72.0, max_dist=20.0, k=8):
    """Scan-to-model correspondences: each sampled scan point's nearest normal-compatible vertex of the whole
    posed model ``(n, 3)``; kept when that vertex is one of the level's (``rows_of[vertex] >= 0``, the row in
    the level's subset). Returns (rows, scan points, scan normals), like :func:`match`."""
    pts, nrm = index.sample_points, index.sample_normals
    # only scan points within max_dist of the level's boxes can be matched to one of its vertices
    box = _Boxes(model_points[rows_of >= 0])
    inside = box.near(pts, max_dist)
    pts, nrm = pts[inside], nrm[inside]
    # and only model vertices within max_dist of those points can be their nearest (exact, and a far smaller
    # tree than the whole model's for a finger's level)
    near = np.flatnonzero(box.near(model_points, 2 * max_dist))
    local = nearest_compatible(cKDTree(model_points[near]), pts, nrm, model_normals[near],
                               np.cos(np.radians(max_angle_deg)), max_dist, k)
    vert = np.where(local >= 0, near[np.maximum(local, 0)], 0)
    keep = (local >= 0) & (rows_of[vert] >= 0)
    return rows_of[vert[keep]], pts[keep], nrm[keep]


class _Boxes:
    """Two boxes around points: along the axes and along the points' principal axes (a finger that lies
    diagonally fills a small part of its axis-aligned box)."""

    def __init__(self, points):
        self.lo, self.hi = points.min(axis=0), points.max(axis=0)
        self.centre = points.mean(axis=0)
        self.axes = np.linalg.svd(points - self.centre, full_matrices=False)[2]
        own = (points - self.centre) @ self.axes.T
        self.own_lo, self.own_hi = own.min(axis=0), own.max(axis=0)

    def near(self, points, reach) -> np.ndarray:
        """``(n,) bool``: points within ``reach`` of both boxes (every point within ``reach`` of the points is)."""
        inside = np.all((points >= self.lo - reach) & (points <= self.hi + reach), axis=1)
        own = (points[inside] - self.centre) @ self.axes.T
        inside[inside] = np.all((own >= self.own_lo - reach) & (own <= self.own_hi + reach), axis=1)
        return inside
