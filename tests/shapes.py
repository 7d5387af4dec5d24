"""Meshes and mesh measures only the tests need: rings for loose-part tests, edge lengths."""
from __future__ import annotations

import numpy as np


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


def edge_lengths(verts, faces):
    """Length of every edge of a triangle mesh, each edge once."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e = np.unique(np.sort(e, axis=1), axis=0)
    return np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1)
