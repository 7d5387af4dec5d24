"""Correspondences between a posed model and a scan (paper 1 eq. 7): for each model vertex the closest scan
point whose normal is within a threshold angle of the model normal; points on a hole's border, far points
and points without a compatible neighbour are dropped."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .. import geometry


@dataclass(eq=False)
class ScanIndex:
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    border: np.ndarray      # (n,) bool: vertex on a hole's or a cut's border
    tree: cKDTree
    query: geometry.MeshQuery

    @classmethod
    def build(cls, vertices, faces):
        v = np.asarray(vertices, float)
        f = np.asarray(faces, np.int64)
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, counts = np.unique(e, axis=0, return_counts=True)
        border = np.zeros(len(v), bool)
        border[uniq[counts == 1].ravel()] = True
        return cls(v, f, geometry.vertex_normals(v, f), border, cKDTree(v), geometry.MeshQuery(v, f))


def match(index: ScanIndex, points, normals, max_angle_deg=72.0, max_dist=20.0, k=12):
    """For each point: the nearest normal-compatible scan vertex. Returns (model ids, targets, target
    normals) of the accepted matches."""
    d, j = index.tree.query(points, k=k, distance_upper_bound=max_dist)
    valid = np.isfinite(d)
    jj = np.where(valid, j, 0)
    cos = np.einsum("nkc,nc->nk", index.normals[jj], normals)
    ok = valid & (cos >= np.cos(np.radians(max_angle_deg)))
    has = ok.any(axis=1)
    first = np.argmax(ok, axis=1)
    rows = np.flatnonzero(has)
    tgt = jj[rows, first[rows]]
    keep = ~index.border[tgt]
    rows, tgt = rows[keep], tgt[keep]
    return rows, index.vertices[tgt], index.normals[tgt]


def surface_match(index: ScanIndex, points, normals, max_angle_deg=60.0, max_dist=10.0):
    """Exact closest points on the scan surface (for the elastic stage), filtered like :func:`match`."""
    cp, d, fid, bary = index.query.closest(points)
    fn = geometry.face_normals(index.vertices, index.faces)[fid]
    ok = (d <= max_dist) & (np.einsum("ij,ij->i", fn, normals) >= np.cos(np.radians(max_angle_deg)))
    ok &= ~index.border[index.faces[fid]].any(axis=1)
    rows = np.flatnonzero(ok)
    return rows, cp[rows], fn[rows]
