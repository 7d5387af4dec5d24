"""Mesh edits used by tests, benchmarks and the demo (no numerics the backend depends on elsewhere)."""
from __future__ import annotations

import numpy as np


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


def torus(centre, axis, major, minor, n_major=24, n_minor=10):
    """A closed torus (a ring) around ``axis`` through ``centre``."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    u = np.cross(axis, [1.0, 0, 0])
    if np.linalg.norm(u) < 0.1:
        u = np.cross(axis, [0, 1.0, 0])
    u /= np.linalg.norm(u)
    w = np.cross(axis, u)
    i, j = np.meshgrid(np.arange(n_major), np.arange(n_minor), indexing="ij")
    phi, theta = 2 * np.pi * i / n_major, 2 * np.pi * j / n_minor
    radial = np.cos(phi)[..., None] * u + np.sin(phi)[..., None] * w
    pts = (np.asarray(centre, float) + (major + minor * np.cos(theta))[..., None] * radial
           + (minor * np.sin(theta))[..., None] * axis)
    idx = (i * n_minor + j)
    i1 = ((i + 1) % n_major) * n_minor + j
    j1 = i * n_minor + (j + 1) % n_minor
    ij1 = ((i + 1) % n_major) * n_minor + (j + 1) % n_minor
    faces = np.concatenate([np.stack([idx, i1, ij1], -1).reshape(-1, 3), np.stack([idx, ij1, j1], -1).reshape(-1, 3)])
    return pts.reshape(-1, 3), faces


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
