"""Geometric muscles (paper 2 sec. 4.2, after Kahler et al. 2001): muscles made from grids painted on the
skin, fitted between skin and bones, attached to bones, bulging the skin when they contract.

A muscle grid is rows x columns of mechanical-skin vertex ids, rows running from origin to insertion. Fitting
(at rest): under each grid vertex the muscle lies at its own ``skin_distance`` below the skin with its own
thickness, never deeper than the bone under it allows (a ray along the inward normal to the bone meshes),
so deeper muscles (a larger skin distance) form lower layers. Each grid vertex's piece of muscle is attached
to the listed bone that carries that skin vertex most. Contraction ``c`` thickens the belly from the minimum
to the maximum thickness with a profile that is largest mid-belly (``sin(pi u)`` along the rows, ``sin(pi v)``
across), and pushes the skin above it outward by the gain in thickness; skin vertices near the grid follow
with a Gaussian fall-off. Layers add up: a deep muscle's bulge lifts the muscles above it too.

The nine muscles of paper 2 fig. 2 are defined on the reference by anatomical origin and insertion points
(:data:`REFERENCE_MUSCLES`, a modelling choice after standard anatomy atlases).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .. import geometry, naming
from ..errors import AnatomicHandError

# name -> (side, origin, insertion, width mm, thickness (min, max) mm, skin distance mm, bones)
# points: ("bone", fraction along head->tail) or ("between", bone a, bone b, fraction); side: palmar,
# dorsal or ulnar (border of the hand)
REFERENCE_MUSCLES = {
    "adductor_pollicis": ("palmar", ("metacarpal3", 0.45), ("proximal1", 0.05), 24.0, (1.5, 5.0), 4.0,
                          ("metacarpal3", "metacarpal1", "proximal1")),
    "opponens_pollicis": ("palmar", ("metacarpal1", 0.95), ("metacarpal1", 0.25), 14.0, (3.0, 8.0), 1.5,
                          ("metacarpal3", "metacarpal1")),
    "dorsal_interosseus_1": ("dorsal", ("between", "metacarpal1", "metacarpal2", 0.6), ("proximal2", 0.0), 12.0,
                             (2.0, 6.0), 1.0, ("metacarpal1", "metacarpal2", "proximal2")),
    "palmar_interosseus_1": ("palmar", ("between", "metacarpal2", "metacarpal3", 0.7), ("proximal2", 0.05), 8.0,
                             (1.0, 3.5), 5.0, ("metacarpal2", "proximal2")),
    "palmar_interosseus_2": ("palmar", ("between", "metacarpal3", "metacarpal4", 0.7), ("proximal4", 0.05), 8.0,
                             (1.0, 3.5), 5.0, ("metacarpal4", "proximal4")),
    "palmar_interosseus_3": ("palmar", ("between", "metacarpal4", "metacarpal5", 0.7), ("proximal5", 0.05), 8.0,
                             (1.0, 3.5), 5.0, ("metacarpal5", "proximal5")),
    "opponens_digiti_minimi": ("palmar", ("metacarpal5", 0.95), ("metacarpal5", 0.3), 12.0, (2.0, 6.0), 3.0,
                               ("metacarpal3", "metacarpal5")),
    "flexor_digiti_minimi_brevis": ("palmar", ("metacarpal5", 1.0), ("proximal5", 0.05), 9.0, (1.5, 4.5), 2.0,
                                    ("metacarpal3", "metacarpal5", "proximal5")),
    "abductor_digiti_minimi": ("ulnar", ("metacarpal5", 1.05), ("proximal5", 0.1), 11.0, (2.0, 6.0), 0.8,
                               ("metacarpal3", "metacarpal5", "proximal5")),
}
GRID_SHAPE = (6, 3)            # rows (origin -> insertion) x columns of the reference muscles' grids
FALLOFF_MM = 3.0               # Gaussian fall-off of a bulge around its grid vertices
BONE_CLEARANCE_MM = 0.5


@dataclass(frozen=True)
class MuscleGrid:
    """A painted muscle: ``grid`` rows x columns of mechanical-skin vertex ids; thickness in mm."""

    id: str
    grid: tuple
    thickness_mm: tuple
    skin_distance_mm: float
    bones: tuple

    def to_dict(self) -> dict:
        return {"grid": [list(r) for r in self.grid], "thickness_mm": list(self.thickness_mm),
                "skin_distance_mm": self.skin_distance_mm, "bones": list(self.bones)}


def grid_from_dict(mid, d, n_vertices, bone_names) -> MuscleGrid:
    """Validate one muscle of a muscle-grid JSON (``{"grid": [[ids]], "thickness_mm": [min, max],
    "skin_distance_mm": d, "bones": [names]}``)."""
    try:
        grid = np.asarray(d["grid"], np.int64)
        t = tuple(float(x) for x in d["thickness_mm"])
        dist = float(d.get("skin_distance_mm", 1.0))
        bones = tuple(d["bones"])
    except (KeyError, TypeError, ValueError):
        raise AnatomicHandError(f"muscle {mid}: needs 'grid' (rows of vertex ids), 'thickness_mm' [min, max] "
                                f"and 'bones'") from None
    if grid.ndim != 2 or grid.shape[0] < 2 or grid.shape[1] < 1:
        raise AnatomicHandError(f"muscle {mid}: the grid must be at least 2 rows of equal length")
    if grid.min() < 0 or grid.max() >= n_vertices:
        raise AnatomicHandError(f"muscle {mid}: vertex ids must lie in 0..{n_vertices - 1} (mechanical skin)")
    if len(t) != 2 or not 0 < t[0] <= t[1] < 100:
        raise AnatomicHandError(f"muscle {mid}: thickness_mm must be [min, max] with 0 < min <= max < 100")
    if not 0 <= dist < 100:
        raise AnatomicHandError(f"muscle {mid}: skin_distance_mm must be a number in [0, 100), got {dist!r}")
    unknown = [b for b in bones if b not in bone_names]
    if not bones or unknown:
        raise AnatomicHandError(f"muscle {mid}: unknown bones {unknown or '(none given)'}")
    return MuscleGrid(mid, tuple(map(tuple, grid.tolist())), t, dist, bones)


def _point(skel, spec):
    ix = skel.bone
    if spec[0] == "between":
        _, a, b, f = spec
        return 0.5 * (_point(skel, (a, f)) + _point(skel, (b, f)))
    bone, f = spec
    b = ix(bone)
    return skel.heads[b] + f * (skel.tails[b] - skel.heads[b])


def _side_direction(skel, side):
    mc3, mc2, mc5 = (skel.bone(naming.metacarpal(d)) for d in (3, 2, 5))
    volar = skel.frames[mc3][0]
    if side == "palmar":
        return volar
    if side == "dorsal":
        return -volar
    ulnar = skel.heads[mc5] - skel.heads[mc2]
    ulnar -= volar * (ulnar @ volar)
    return ulnar / np.linalg.norm(ulnar)


def reference_grids(skel, low_vertices, low_faces) -> tuple:
    """The nine muscles of paper 2 fig. 2 as grids on a mechanical skin in the rest pose."""
    normals = geometry.vertex_normals(low_vertices, low_faces)
    rows, cols = GRID_SHAPE
    out = []
    for mid, (side, o, i, width, thick, dist, bones) in REFERENCE_MUSCLES.items():
        s = _side_direction(skel, side)
        facing = np.flatnonzero(normals @ s > 0.35)
        tree = cKDTree(low_vertices[facing])
        start, end = _point(skel, o), _point(skel, i)
        along = end - start
        across = np.cross(s, along)
        across /= np.linalg.norm(across)
        grid = []
        for u in np.linspace(0.0, 1.0, rows):
            row = []
            for v in np.linspace(-0.5, 0.5, cols):
                p = start + u * along + v * width * across + 40.0 * s   # from outside, on the muscle's side
                _, k = tree.query(p)
                row.append(int(facing[k]))
            grid.append(tuple(row))
        out.append(MuscleGrid(mid, tuple(grid), thick, dist, bones))
    return tuple(out)


@dataclass(frozen=True, eq=False)
class FittedMuscles:
    """Muscles fitted to a skin: per muscle its ``ids``; the sparse ``influence (M, n)`` of each muscle's
    bulge on every mechanical-skin vertex (profile x fall-off, in [0, 1]); ``gain_mm (M,)`` the bulge height
    at full contraction; per grid vertex ``attach_bone`` and ``depth_mm`` (the fitted muscle centre below the
    skin), for drawing the muscles."""

    ids: tuple
    influence: sp.csr_matrix
    gain_mm: np.ndarray
    grids: tuple
    attach_bone: tuple
    depth_mm: tuple

    def push(self, contraction) -> np.ndarray:
        """Outward skin displacement ``(n,)`` mm for contractions ``(M,)`` in the order of ``ids``."""
        c = np.clip(np.asarray(contraction, float), 0.0, 1.0)
        return self.influence.T @ (c * self.gain_mm)


BOX_MARGIN = 1e-6      # a bone's bounding box is grown by this share of its size: rounding in the slab test
                       # can then only let a ray try a bone it misses, never skip one it hits


def _nearest_bone_hits(origins, directions, bone_meshes: dict) -> np.ndarray:
    """Distance ``(r,)`` along each ray to the nearest bone triangle it crosses (inf where none):
    ``geometry.ray_hits`` over every bone mesh, each tried only with the rays that cross its bounding box
    (slab test), which leaves most bones out of most rays."""
    o, d = np.asarray(origins, float), np.asarray(directions, float)
    out = np.full(len(o), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        for v, f in bone_meshes.values():
            lo, hi = v.min(axis=0), v.max(axis=0)
            grow = BOX_MARGIN * (hi - lo).max()
            t1, t2 = (lo - grow - o) / d, (hi + grow - o) / d
            enter = np.fmax.reduce(np.fmin(t1, t2), axis=1)      # NaN (a ray along a slab's face) is passed over
            leave = np.fmin.reduce(np.fmax(t1, t2), axis=1)
            crosses = ~(leave < np.maximum(enter, 0.0))
            if crosses.any():
                hits = geometry.ray_hits(o[crosses], d[crosses], v, f).min(axis=1)
                out[crosses] = np.minimum(out[crosses], hits)
    return out


def fit_muscles(grids, skel, low_vertices, low_faces, low_weights, bone_meshes: dict) -> FittedMuscles:
    """Fit muscle grids between skin and bones (module docstring); ``bone_meshes`` base name -> (v, f)."""
    n = len(low_vertices)
    normals = geometry.vertex_normals(low_vertices, low_faces)
    W = sp.csr_matrix(low_weights)
    rows, cols, vals, gains, attach, depths = [], [], [], [], [], []
    for k, g in enumerate(grids):
        ids = np.asarray(g.grid, np.int64)
        R, C = ids.shape
        u = np.sin(np.pi * (np.arange(R) + 0.5) / R)[:, None]
        v = np.sin(np.pi * (np.arange(C) + 0.5) / C)[None, :]
        profile = (u * v).ravel()
        flat = ids.ravel()
        # room under each grid vertex down to the bone (ray along the inward normal)
        nearest = _nearest_bone_hits(low_vertices[flat], -normals[flat], bone_meshes)
        room = np.where(np.isfinite(nearest), nearest, 50.0)
        t_min, t_max = g.thickness_mm
        top = np.minimum(g.skin_distance_mm, np.maximum(room - t_min - BONE_CLEARANCE_MM, 0.0))
        thick_max = np.clip(room - top - BONE_CLEARANCE_MM, t_min, t_max)
        depths.append(tuple(top + 0.5 * t_min))
        bone_cols = [skel.bone(b) for b in g.bones]
        attach.append(tuple(g.bones[int(np.argmax(W[i, bone_cols].toarray()))] for i in flat))
        # influence: every skin vertex near the grid, by its nearest grid vertex's profile and a Gaussian
        centres = low_vertices[flat]
        near = cKDTree(centres).query(low_vertices, distance_upper_bound=3 * FALLOFF_MM)
        d, j = near
        sel = np.isfinite(d) & (normals @ normals[flat].mean(axis=0) > 0)
        w = profile[j[sel]] * np.exp(-0.5 * (d[sel] / FALLOFF_MM) ** 2)
        gain = float(np.average(thick_max - t_min, weights=profile))
        rows += [k] * int(sel.sum())
        cols += np.flatnonzero(sel).tolist()
        vals += w.tolist()
        gains.append(gain)
    influence = sp.csr_matrix((vals, (rows, cols)), shape=(len(grids), n))
    influence.data = np.minimum(influence.data, 1.0)
    return FittedMuscles(ids=tuple(g.id for g in grids), influence=influence, gain_mm=np.array(gains),
                         grids=tuple(grids), attach_bone=tuple(attach), depth_mm=tuple(depths))


# the mean of the selected skin's unit normals must be at least this long for it to have a side (a band around
# the forearm: about 0.1; a patch over a muscle belly: 0.8 or more); design
MIN_SIDE_AGREEMENT = 0.3


def grid_from_selection(mid, low_vertices, low_faces, selected_points, low_weights, skel, rows=6, cols=3,
                        thickness_mm=(2.0, 6.0), skin_distance_mm=1.0) -> MuscleGrid:
    """A muscle grid from skin points an artist selected (any order): rows along the selection's longest
    direction, columns across it, each cell's centre snapped to the nearest mechanical-skin vertex on the
    selection's side; the muscle is attached to the bones that carry those vertices most."""
    p = np.asarray(selected_points, float)
    if len(p) < 3:
        raise AnatomicHandError("select at least three skin vertices to paint a muscle")
    c = p.mean(axis=0)
    _, _, Vt = np.linalg.svd(p - c, full_matrices=False)
    u, v = (p - c) @ Vt[0], (p - c) @ Vt[1]
    normals = geometry.vertex_normals(low_vertices, low_faces)
    tree = cKDTree(low_vertices)
    _, near = tree.query(p)
    side = normals[near].mean(axis=0)
    agreement = float(np.linalg.norm(side))
    facing = np.flatnonzero(normals @ (side / max(agreement, 1e-12)) > 0.2)
    if agreement < MIN_SIDE_AGREEMENT or not len(facing):
        raise AnatomicHandError(f"the {len(p)} selected vertices face every way (their normals agree by "
                                f"{agreement:.2f}; a patch on one side agrees by more than {MIN_SIDE_AGREEMENT}): a "
                                f"muscle lies under one side of the skin, so select a patch on that side, not a band "
                                f"around a limb or the whole skin")
    side_tree = cKDTree(low_vertices[facing])
    grid = []
    for a in np.linspace(u.min(), u.max(), rows):
        row = []
        for b in np.linspace(v.min(), v.max(), cols):
            _, k = side_tree.query(c + a * Vt[0] + b * Vt[1])
            row.append(int(facing[k]))
        grid.append(tuple(row))
    ids = np.unique(np.asarray(grid).ravel())
    W = sp.csr_matrix(low_weights)[ids]
    load = np.asarray(W.sum(axis=0)).ravel()
    bones = tuple(skel.base_names[b] for b in np.argsort(-load)[:3] if load[b] > 0.05 * load.max())
    return MuscleGrid(mid, tuple(grid), tuple(float(t) for t in thickness_mm), float(skin_distance_mm), bones)
