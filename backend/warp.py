"""A personal hand from a photograph (paper 2 sec. 5): feature points clicked in a photo, a ruler for the
scale, and a biharmonic radial-basis warp of the whole reference hand.

Steps (sec. 5.2):
1. Calibration: millimetres per pixel from the two ruler clicks; pixel ``(x, y)`` (y down) becomes the
   in-plane point ``(x, -y) * scale``.
2. The targets are moved into the fitting plane of the source feature points (their least-squares plane;
   in-plane axes chosen so the photo's view, dorsal by default, looks at the plane from the right side),
   centred on the sources' centroid and turned so that the diameter of the source set (its farthest pair of
   points) and the same pair in the targets point the same way.
3. Each target gets the height of its source point above the plane, times the ratio of the two sets'
   largest diameters, so the hand keeps a thickness in proportion to its size.
4. ``f`` is the biharmonic RBF interpolant in 3D (kernel ``r``) with an affine term (scipy's
   ``RBFInterpolator``, ``kernel="linear"``, ``degree=1``): it maps every source point onto its target and
   reproduces any affine change exactly. It moves the skin (both resolutions), the bones, the joint centres
   and tails (bone frames turned with their shafts), the landmarks and the feature points; the embedding of
   the skin is recomputed, masses scale with the local volume change, the muscle grids keep their vertices
   and are refitted when the hand is animated.

Beyond the paper: a photograph of the other hand is recognised (its points fit the mirror image better)
and the mirrored reference is warped; contradicting points (a tip nearer the wrist than its DIP joint, a
point far from where all the others put it) are reported by name; ``smoothing`` relaxes the exact
interpolation for noisy clicks.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import geometry, naming, schema
from .anatomy.reference import Reference
from .anatomy.tables import FEATURE_POINTS
from .errors import AnatomicHandError

MIN_POINTS = 16
MAX_RULER_MM = 2000.0      # no photo of a hand shows a longer stretch of ruler
MIN_RULER_PIXELS = 50      # ruler clicks nearer than this give the scale to worse than a few percent
# the photographed hand against the reference, by the diameters of the two point sets: 0.55 .. 1.5 of the
# reference's 188 mm wrist-to-fingertip is about 100 .. 280 mm, a small child's hand to the largest adult's
PLAUSIBLE_SIZE_RATIO = (0.55, 1.5)
OUTLIER_MM = 15.0          # a point this far from where the others put it is reported
VIEWS = ("dorsal", "palmar")
# joint order from the wrist outward, per digit: each must lie farther from the wrist than the one before
CHAINS = {d: naming.digit_chain(d) for d in naming.DIGITS}


@dataclass(frozen=True)
class PhotoPoints:
    """Validated input: ``points`` name -> (x, y) pixels, ``mm_per_pixel``, ``image_size`` (w, h)."""

    points: dict
    mm_per_pixel: float
    image_size: tuple


def parse_points(data, file="feature-point file") -> PhotoPoints:
    """Validate a feature-point file (``{"image_size", "ruler": {"p0", "p1", "distance_mm"}, "points"}``)."""
    where = schema.Where(file)
    if not isinstance(data, dict):
        where.fail('a feature-point file is {"image_size": [w, h], "ruler": {...}, "points": {...}}')
    schema.mapping(data, where, ["image_size", "ruler", "points"])
    w, h = schema.vector(data["image_size"], where["image_size"], 2)
    if not (w >= 1 and h >= 1):
        where["image_size"].fail("expected a width and height of at least 1 pixel")
    ruler = schema.mapping(data["ruler"], where["ruler"], ["p0", "p1", "distance_mm"])
    p0, p1 = schema.vector(ruler["p0"], where["ruler"]["p0"], 2), schema.vector(ruler["p1"], where["ruler"]["p1"], 2)
    dist = schema.number(ruler["distance_mm"], where["ruler"]["distance_mm"])
    if not (0 < dist <= MAX_RULER_MM):
        where["ruler"]["distance_mm"].fail(f"expected a positive distance_mm of at most {MAX_RULER_MM:g} mm, got "
                                           f"{dist:g}")
    pix = float(np.linalg.norm(p1 - p0))
    if not pix > 0:
        where["ruler"].fail("needs two different clicks p0, p1")
    if pix < MIN_RULER_PIXELS:
        where["ruler"].fail(f"its clicks are {pix:.1f} px apart; click its two marks at least {MIN_RULER_PIXELS} px "
                            f"apart (the farther, the more precise the scale)")
    raw = schema.mapping(data["points"], where["points"])
    unknown = sorted(set(raw) - set(FEATURE_POINTS))
    if unknown:
        where["points"].fail(f"unknown feature points {unknown}; the names are {', '.join(FEATURE_POINTS)}")
    points = {}
    for name in FEATURE_POINTS:
        if name not in raw:
            continue
        p = schema.vector(raw[name], where["points"][name], 2)
        if not (0 <= p[0] <= w and 0 <= p[1] <= h):
            where["points"][name].fail(f"{p.tolist()} lies outside the {w:.0f} x {h:.0f} image")
        points[name] = p
    if len(points) < MIN_POINTS:
        where["points"].fail(f"{len(points)} feature points given; at least {MIN_POINTS} of the 26 are needed")
    return PhotoPoints(points=points, mm_per_pixel=dist / pix, image_size=(w, h))


PLANES = ("fit", "palm")


def fitting_plane(points, view="dorsal", volar=None, plane="fit"):
    """Centroid, in-plane axes ``e1, e2`` and normal ``n`` (toward the camera) of a point set's least-squares
    plane (``plane="fit"``, paper 2) or of the plane across the palm's normal (``"palm"``, for photographs of a
    hand lying flat, whose camera looks along the palm's normal); ``volar`` (3,) says which side is the palm,
    so that ``e1 x e2 = n`` points at the viewer."""
    c = points.mean(axis=0)
    _, _, Vt = np.linalg.svd(points - c)
    e1, n = Vt[0], Vt[2]
    if plane == "palm":
        n = np.asarray(volar, float) / np.linalg.norm(volar)
        e1 = e1 - n * (e1 @ n)
        e1 /= np.linalg.norm(e1)
    if volar is not None:
        toward_viewer = -np.asarray(volar, float) if view == "dorsal" else np.asarray(volar, float)
        if n @ toward_viewer < 0:
            n = -n
    e2 = np.cross(n, e1)
    return c, e1, e2, n


def _farthest_pair(points):
    d = np.linalg.norm(points[:, None] - points[None], axis=2)
    i, j = np.unravel_index(np.argmax(d), d.shape)
    return int(i), int(j), float(d[i, j])


def _rotate_onto(a, b):
    """Angle turning 2D vector a onto b."""
    return np.arctan2(a[0] * b[1] - a[1] * b[0], a @ b)


def place_targets(sources, photo2d, view="dorsal", volar=None, plane="fit"):
    """3D targets for the sources (steps 2-3 of the module docstring); returns ``(targets, fit)`` where ``fit``
    holds the in-plane residual of a rotation-only and of a mirrored placement (which says the side)."""
    c, e1, e2, n = fitting_plane(sources, view, volar, plane)
    s2 = np.column_stack([(sources - c) @ e1, (sources - c) @ e2])
    heights = (sources - c) @ n
    i, j, _ = _farthest_pair(sources)
    out = {}
    for mirrored in (False, True):
        t = photo2d * ([-1.0, 1.0] if mirrored else [1.0, 1.0])
        t = t - t.mean(axis=0)
        ang = _rotate_onto(t[j] - t[i], s2[j] - s2[i])
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        t = t @ R.T + s2.mean(axis=0)
        out[mirrored] = (t, float(np.linalg.norm(t - s2, axis=1).mean()))
    t2, _ = out[False]
    _, _, d_tgt = _farthest_pair(photo2d)
    _, _, d_src_plane = _farthest_pair(s2)     # both diameters measured in the plane the photo shows
    ratio = d_tgt / d_src_plane
    targets = c + np.outer(t2[:, 0], e1) + np.outer(t2[:, 1], e2) + np.outer(heights * ratio, n)
    return targets, {"residual_mm": out[False][1], "mirrored_residual_mm": out[True][1], "diameter_ratio": ratio}


def check_consistency(names, photo2d):
    """Names of points that contradict the others (module docstring); photo2d in mm."""
    pos = dict(zip(names, photo2d))
    problems = []
    if "wrist_radial" in pos and "wrist_ulnar" in pos:
        wrist = 0.5 * (pos["wrist_radial"] + pos["wrist_ulnar"])
        for chain in CHAINS.values():
            present = [p for p in chain if p in pos]
            for a, b in zip(present, present[1:]):
                if np.linalg.norm(pos[b] - wrist) <= np.linalg.norm(pos[a] - wrist):
                    problems.append(f"{b} is nearer the wrist than {a}")
    return problems


def leave_one_out_outliers(sources2d, photo2d, names, threshold=OUTLIER_MM):
    """Points that lie far from where a thin-plate warp of all the other points puts them (in-plane, mm)."""
    from scipy.interpolate import RBFInterpolator

    bad = []
    n = len(names)
    for k in range(n):
        keep = np.arange(n) != k
        f = RBFInterpolator(sources2d[keep], photo2d[keep], kernel="thin_plate_spline", degree=1, smoothing=1.0)
        miss = float(np.linalg.norm(f(sources2d[k:k + 1])[0] - photo2d[k]))
        if miss > threshold:
            bad.append((names[k], miss))
    return bad


@dataclass(frozen=True, eq=False)
class WarpResult:
    reference: Reference
    targets: dict            # name -> (3,) target feature points (mm)
    report: dict


def rbf_warp(sources, targets, smoothing=0.0):
    """The warp function ``f (m, 3) -> (m, 3)``: biharmonic RBF (kernel r) with an affine term."""
    from scipy.interpolate import RBFInterpolator

    return RBFInterpolator(np.asarray(sources, float), np.asarray(targets, float), kernel="linear", degree=1,
                           smoothing=float(smoothing))


def _jacobian_det(f, points, h=0.5):
    """det of the warp's Jacobian at points (central differences), the local volume ratio."""
    J = np.stack([(f(points + h * e) - f(points - h * e)) / (2 * h) for e in np.eye(3)], axis=2)
    return np.linalg.det(J)


def _turn_frames(frames, old_dir, new_dir):
    """Each frame turned by the smallest rotation taking its bone's old shaft direction to the new one."""
    from .rotations import axis_angle

    out = frames.copy()
    for b in range(len(frames)):
        a = old_dir[b] / np.linalg.norm(old_dir[b])
        c = new_dir[b] / np.linalg.norm(new_dir[b])
        axis = np.cross(a, c)
        s = np.linalg.norm(axis)
        if s < 1e-12:
            continue
        R = axis_angle(axis / s, np.arctan2(s, a @ c))
        out[b] = frames[b] @ R.T          # rows are the bone's axes in the world: turn each by R
    return out


def apply_warp(ref: Reference, f) -> Reference:
    """Every part of the reference moved by the warp ``f`` (steps 4 of the module docstring)."""
    skel = ref.skeleton
    heads, tails = f(skel.heads), f(skel.tails)
    frames = _turn_frames(skel.frames, skel.tails - skel.heads, tails - heads)
    new_skel = replace(skel, heads=heads, tails=tails, frames=frames)
    skin = f(ref.skin_vertices)
    low = f(ref.low_vertices)
    fid, coords = geometry.embed(skin, low, ref.low_faces)
    bones = {k: (f(v), fc) for k, (v, fc) in ref.bones.items()}
    centres = 0.5 * (skel.heads + skel.tails)
    masses = ref.masses_kg * np.abs(_jacobian_det(f, centres))
    return Reference(side=ref.side, skeleton=new_skel, skin_vertices=skin, skin_faces=ref.skin_faces,
                     low_vertices=low, low_faces=ref.low_faces, embedding_faces=fid, embedding_coords=coords,
                     bones=bones, weights=ref.weights, landmarks={k: f(v[None])[0] for k, v in ref.landmarks.items()},
                     landmark_vertices=dict(ref.landmark_vertices),
                     feature_points={k: f(v[None])[0] for k, v in ref.feature_points.items()}, masses_kg=masses)


def volar_direction(ref: Reference):
    return ref.skeleton.frames[ref.skeleton.bone(naming.HAND_ROOT)][0]


def from_photo(photo: PhotoPoints, side="auto", view="dorsal", smoothing=0.0, check=True, plane="fit",
               ref: Reference | None = None) -> WarpResult:
    """Warp the reference hand (or ``ref``, of either side) to a photograph's feature points (module docstring)."""
    from .anatomy.reference import reference

    if view not in VIEWS:
        raise AnatomicHandError(f"view must be one of {', '.join(VIEWS)}")
    if plane not in PLANES:
        raise AnatomicHandError(f"plane must be one of {', '.join(PLANES)}")
    if smoothing < 0:
        raise AnatomicHandError("smoothing must be 0 or more")
    if side not in ("auto", "right", "left"):
        raise AnatomicHandError("side must be auto, right or left")
    names = list(photo.points)
    pix = np.array([photo.points[k] for k in names])
    photo2d = np.column_stack([pix[:, 0], -pix[:, 1]]) * photo.mm_per_pixel
    if ref is None:
        ref = reference("right" if side == "auto" else side)
    sources = np.array([ref.feature_points[k] for k in names])
    targets, fit = place_targets(sources, photo2d, view, volar_direction(ref), plane)
    _check_size(ref, fit["diameter_ratio"], photo.mm_per_pixel)
    detected = ref.side
    if fit["mirrored_residual_mm"] < 0.5 * fit["residual_mm"]:
        other = "left" if ref.side == "right" else "right"
        if side != "auto":
            raise AnatomicHandError(f"the points are of a {other} hand seen from the {view} side (or a {ref.side} "
                                    f"hand from the other side): pass --side {other} or --side auto, or fix --view")
        detected = other
        ref = ref.mirrored()
        sources = np.array([ref.feature_points[k] for k in names])
        targets, fit = place_targets(sources, photo2d, view, volar_direction(ref), plane)
    problems = check_consistency(names, photo2d) if check else []
    if check:
        c, e1, e2, _ = fitting_plane(sources, view, volar_direction(ref), plane)
        s2 = np.column_stack([(sources - c) @ e1, (sources - c) @ e2])
        t2 = np.column_stack([(targets - c) @ e1, (targets - c) @ e2])
        problems += [f"{name} lies {miss:.0f} mm from where the other points put it"
                     for name, miss in leave_one_out_outliers(s2, t2, names)]
    if problems:
        raise AnatomicHandError("the feature points contradict each other: " + "; ".join(problems)
                                + " (move or leave out those points)")
    f = rbf_warp(sources, targets, smoothing)
    warped = apply_warp(ref, f)
    report = {"side": detected, "view": view, "plane": plane, "points_used": names, "mm_per_pixel": photo.mm_per_pixel,
              "diameter_ratio": fit["diameter_ratio"], "in_plane_fit_mm": fit["residual_mm"],
              "smoothing": smoothing,
              "control_point_error_mm": float(np.linalg.norm(f(sources) - targets, axis=1).max()),
              "hand_length_mm": float(np.linalg.norm(warped.feature_points["tip3"] - 0.5 * (
                  warped.feature_points["wrist_radial"] + warped.feature_points["wrist_ulnar"])))}
    return WarpResult(reference=warped, targets=dict(zip(names, targets)), report=report)


def _check_size(ref: Reference, ratio: float, mm_per_pixel: float):
    """Refuse a hand whose size on the photo, by the ruler's scale, no person has (a mis-clicked ruler)."""
    fp = ref.feature_points
    length = ratio * float(np.linalg.norm(fp["tip3"] - 0.5 * (fp["wrist_radial"] + fp["wrist_ulnar"])))
    lo, hi = PLAUSIBLE_SIZE_RATIO
    if not lo <= ratio <= hi:
        raise AnatomicHandError(f"by the ruler ({mm_per_pixel:.4g} mm per pixel) the hand would be about "
                                f"{length:.0f} mm from wrist to middle fingertip, which no hand is; check the "
                                f"ruler's two clicks and its distance_mm")


def inverted_faces(before, after, faces) -> int:
    """Triangles whose normal turned by more than 90 degrees."""
    n0 = geometry.face_normals(before, faces)
    n1 = geometry.face_normals(after, faces)
    return int((np.einsum("ij,ij->i", n0, n1) <= 0).sum())


def photo_axes(ref: Reference, feature_points=None):
    """The camera axis of a dorsal photograph (the fitting plane's normal, toward the viewer) and image-up
    (wrist to middle fingertip) for a set of feature points (default: the reference's)."""
    fp = ref.feature_points if feature_points is None else feature_points
    _, _, _, n = fitting_plane(np.array(list(fp.values())), "dorsal", volar_direction(ref))
    return n, fp["tip3"] - 0.5 * (fp["wrist_radial"] + fp["wrist_ulnar"])


def synthetic_photo(feature_points: dict, view_normal, up, mm_per_pixel=0.25, image_size=(1600, 2000),
                    names=None) -> dict:
    """An orthographic "photograph" of 3D feature points (the test bed): the feature-point file a user would
    click, looking along ``-view_normal`` with ``up`` toward the top of the image, and a 200 mm ruler."""
    n = np.asarray(view_normal, float) / np.linalg.norm(view_normal)
    up = np.asarray(up, float) - n * (np.asarray(up, float) @ n)
    up /= np.linalg.norm(up)
    right = np.cross(up, n)
    names = names or list(feature_points)
    P = np.array([feature_points[k] for k in names])
    u, v = P @ right, P @ up
    w, h = image_size
    x = (u - u.mean()) / mm_per_pixel + w / 2
    y = h / 2 - (v - v.mean()) / mm_per_pixel
    ruler = {"p0": [50.0, h - 50.0], "p1": [50.0 + 200.0 / mm_per_pixel, h - 50.0], "distance_mm": 200.0}
    return {"image_size": [w, h], "ruler": ruler,
            "points": {k: [float(a), float(b)] for k, a, b in zip(names, x, y)}}



# ---------------------------------------------------------------------------------------------------------
# The photograph as an image in a 3D scene (the add-on's "Personalise from Photo")
# ---------------------------------------------------------------------------------------------------------
def plane_hit(origin, direction, plane_matrix):
    """Where a ray meets the local XY plane of a 4x4 object matrix: local ``(x, y)``, or None if parallel or
    behind the ray's origin."""
    M = np.asarray(plane_matrix, float)
    o, d = np.asarray(origin, float), np.asarray(direction, float)
    n = M[:3, 2]
    denom = d @ n
    if abs(denom) < 1e-12:
        return None
    t = ((M[:3, 3] - o) @ n) / denom
    if t < 0:
        return None
    local = np.linalg.solve(M[:3, :3], o + t * d - M[:3, 3])
    return float(local[0]), float(local[1])


def pixels_from_local(local_xy, image_size, display_size):
    """Pixel ``(x, y)`` (y down) of a point on an image shown ``display_size`` wide (its larger side) and centred
    on its object's origin in the object's XY plane (Blender's image empties)."""
    w, h = image_size
    m = max(w, h)
    x, y = local_xy
    return ((x / (display_size * w / m) + 0.5) * w, (0.5 - y / (display_size * h / m)) * h)


def local_from_pixels(pixel_xy, image_size, display_size):
    """Inverse of :func:`pixels_from_local`."""
    w, h = image_size
    m = max(w, h)
    px, py = pixel_xy
    return ((px / w - 0.5) * display_size * w / m, (0.5 - py / h) * display_size * h / m)
