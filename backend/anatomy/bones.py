"""Closed bone meshes of the reference: long bones as waisted superellipsoids from base to head, carpals as
ellipsoids. Each mesh is a deformed subdivided icosahedron, so it is closed, manifold and free of
self-intersections by construction (the map from the sphere is injective).

Sizes are modelling choices (source "design"); joint centres sit at the centres of the articular heads.
"""
from __future__ import annotations

import numpy as np

from .. import naming
from . import layout
from ..skeleton import Skeleton


def icosphere(subdivisions: int = 3):
    """Unit icosphere ``(vertices, faces)``."""
    t = (1.0 + 5 ** 0.5) / 2.0
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
                  [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9],
                  [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], np.int64)
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    for _ in range(subdivisions):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        inv = inv.ravel()
        mids = v[uniq].mean(axis=1)
        mids /= np.linalg.norm(mids, axis=1, keepdims=True)
        m = len(v) + inv.reshape(3, -1).T  # midpoints of edges (01, 12, 20) per face
        v = np.concatenate([v, mids])
        a, b, c = f.T
        ab, bc, ca = m.T
        f = np.concatenate([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1), np.stack([c, ca, bc], 1),
                            np.stack([ab, bc, ca], 1)])
    return v, f


def long_bone(base, head, x_axis, r_base, r_shaft, r_head, flat=0.85, rings=28, sectors=16):
    """A long bone along base -> head: a closed latitude-longitude tube whose meridian is a superellipse
    (blunt, rounded ends) with a waisted shaft flaring into the articular base and head.

    ``x_axis`` is the bone's volar direction; the cross-section is ``flat`` times thinner along it.
    """
    base = np.asarray(base, float)
    axis = np.asarray(head, float) - base
    length = np.linalg.norm(axis)
    y = axis / length
    x = np.asarray(x_axis, float) - np.dot(x_axis, y) * y
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    phi = np.linspace(0.0, np.pi, rings + 1)[1:-1]          # meridian angle, poles excluded
    c, s = np.cos(phi), np.sin(phi)
    p = 6.0                                                 # superellipse exponent: blunt ends
    axial = 0.5 * length * (1.0 - np.sign(c) * np.abs(c) ** (2.0 / p))
    end_radius = np.where(c > 0, r_base, r_head)
    radius = (r_shaft + (end_radius - r_shaft) * np.abs(c) ** 2) * np.abs(s) ** (2.0 / p)
    theta = 2.0 * np.pi * np.arange(sectors) / sectors
    ring_pts = (base + axial[:, None, None] * y
                + (radius[:, None] * np.cos(theta))[:, :, None] * flat * x
                + (radius[:, None] * np.sin(theta))[:, :, None] * z)
    verts = np.concatenate([base[None], ring_pts.reshape(-1, 3), (base + axis)[None]])
    faces = []
    n_r = len(phi)
    ring = lambda i: 1 + i * sectors + np.arange(sectors)  # noqa: E731 - vertex ids of ring i
    nxt = np.roll(np.arange(sectors), -1)
    first, last = ring(0), ring(n_r - 1)
    faces.append(np.stack([np.zeros(sectors, np.int64), first[nxt], first], 1))
    for i in range(n_r - 1):
        a, b = ring(i), ring(i + 1)
        faces.append(np.stack([a, a[nxt], b[nxt]], 1))
        faces.append(np.stack([a, b[nxt], b], 1))
    top = len(verts) - 1
    faces.append(np.stack([np.full(sectors, top), last, last[nxt]], 1))
    return verts, np.concatenate(faces)[:, ::-1].astype(np.int64)   # outward facing


def ellipsoid_mesh(centre, axes, semi, subdivisions=2):
    u, f = icosphere(subdivisions)
    return np.asarray(centre, float) + (u * np.asarray(semi, float)) @ np.asarray(axes, float), f


# digit -> (base, shaft, head) radii of each bone of the digit, metacarpal first
_DIGIT_BONE_RADII = {
    1: ((6.5, 4.2, 5.6), (5.0, 3.4, 4.3), (4.2, 2.8, 3.4)),
    2: ((6.0, 3.8, 5.4), (5.0, 3.3, 4.2), (4.0, 2.8, 3.4), (3.4, 2.3, 3.1)),
    3: ((6.2, 3.9, 5.6), (5.1, 3.4, 4.3), (4.1, 2.9, 3.5), (3.5, 2.4, 3.2)),
    4: ((5.5, 3.5, 5.1), (4.8, 3.2, 4.0), (3.9, 2.7, 3.3), (3.3, 2.3, 3.0)),
    5: ((5.2, 3.2, 4.7), (4.4, 3.0, 3.7), (3.6, 2.5, 3.0), (3.0, 2.1, 2.8)),
}
JOINT_GAP_MM = 1.0   # cartilage between the head of one bone and the base of the next
TUFT_MM = 4.5        # distal phalanx tuft ends this far short of the skin tip


def reference_bones(skel: Skeleton) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Base name -> (vertices, faces) for the 29 bones plus the humerus stub, right-hand rest pose."""
    out = {}
    volar = np.array([1.0, 0.0, 0.0])
    for d in naming.DIGITS:
        joints = layout.digit_joints(d)
        names = (naming.metacarpal(d),) + naming.phalanges(d)
        radii = _DIGIT_BONE_RADII[d]
        hint = layout.THUMB_VOLAR if d == 1 else volar
        for k, name in enumerate(names):
            p0, p1 = joints[k], joints[k + 1]
            y = layout.unit(p1 - p0)
            rb, rs, rh = radii[k]
            start = p0 + (radii[k - 1][2] + JOINT_GAP_MM) * y if k > 0 else p0 - 0.3 * rb * y
            end = p1 - TUFT_MM * y if k == len(names) - 1 else p1 + rh * y
            out[name] = long_bone(start, end, hint, rb, rs, rh)
    for name, (centre, semi) in layout.CARPALS.items():
        out[name] = ellipsoid_mesh(centre, skel.frames[skel.bone(naming.HAND_ROOT)], semi)
    # forearm: radius wide at the wrist, ulna wide at the elbow
    out["radius"] = long_bone(layout.RADIUS_DISTAL + np.array([0, 4.0, 0]), layout.RADIUS_HEAD + np.array([0, 6.0, 0]),
                              volar, 11.0, 6.5, 9.0, flat=0.7)
    out["ulna"] = long_bone(layout.ULNA_HEAD + np.array([0, -3.0, 0]), layout.ULNA_TOP, volar, 6.5, 6.0, 11.0, flat=0.9)
    out["humerus"] = long_bone(layout.ELBOW + np.array([-2.0, -6.0, 0]), layout.HUMERUS_TOP, volar, 14.0, 10.5, 11.0,
                               flat=0.6)
    return out
