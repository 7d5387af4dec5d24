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

The source points are where a person clicks them in a photograph of the back of the reference hand lying
flat (:mod:`.photo`, docs/photo.md): the clicked definitions of the photo are those of the sources.

Beyond the paper:

- a photograph of the other hand is recognised (its points fit the mirror image better) and the mirrored
  reference is warped;
- contradicting clicks are screened (:func:`screen_points`): a tip nearer the wrist than its DIP joint, or a
  point far beyond where all the others put it (a click on the wrong finger, a swapped pair) is refused by
  name; a point that merely disagrees more than usual (a hand of other proportions) is relaxed, not refused:
  its interpolation is smoothed and the report says so;
- an ``outline`` of the hand in the photo (drawn by the user, or found in the image by
  :func:`.photo.outline_from_image`) adds silhouette constraints: the reference's outline in the plane, cut
  at the outline's feature points (the tips, the webs, the wrist sides; those not clicked are found on the
  photo's outline by their definitions), is matched piece by piece by arc length to the photo's, so the
  widths of the digits, the thumb's base and the thenar eminence follow the photograph;
- ``smoothing`` relaxes the exact interpolation for noisy clicks.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from . import geometry, kinematics, naming, schema
from .anatomy.reference import Reference
from .anatomy.tables import FEATURE_POINTS
from .errors import AnatomicHandError

MIN_POINTS = 16
MAX_RULER_MM = 2000.0      # no photo of a hand shows a longer stretch of ruler
MIN_RULER_PIXELS = 50      # ruler clicks nearer than this give the scale to worse than a few percent
# the photographed hand against the reference, by the diameters of the two point sets: 0.55 .. 1.5 of the
# reference's 188 mm wrist-to-fingertip is about 100 .. 280 mm, a small child's hand to the largest adult's
PLAUSIBLE_SIZE_RATIO = (0.55, 1.5)
# A click's miss: how far it lies from where a thin-plate warp of the other points puts it, divided by the
# leverage of that prediction (sqrt(1 + sum of squared interpolation weights): an extrapolated point such as a
# wrist side whose neighbours are absent is predicted less surely). Over 160 random subsets of 16-26 clicks of
# a foreign hand (the MakeHuman hand, two draws of 2 px click noise, both planes) the largest was 19 mm (tip1,
# the thumb being the least predictable digit), of three hands of our family 7 mm; a wrist side clicked 25 mm
# down the arm scores 22 mm, 40 mm down more than 30 (docs/photo.md). Clicks on the wrong digit, in the wrong
# gap or swapped are named before this by :func:`on_other_digits`.
REFUSE_MM = 30.0           # beyond this a click is named as misplaced and the warp refused
RELAX_MM = 20.0            # beyond this (and within REFUSE_MM) a click is relaxed and reported
RELAX_SMOOTHING = 200.0    # the RBF smoothing of a relaxed click (mm; 0 is exact interpolation)
MAX_SMOOTHING = 1000.0     # beyond this the warp follows no click (five times a relaxed click's)
OFF_DIGIT_MM = 10.0        # a digit's click this far from its digit's line (about a finger's half width) is off it
OUTLINE_SPACING_MM = 5.0   # silhouette constraints: one every this many mm along the reference's outline
OUTLINE_SMOOTHING = 2.0    # their RBF smoothing: matched by arc length, they slide a little along the outline
OUTLINE_CLEARANCE_MM = 2.0  # none nearer a clicked point than this
MIN_OUTLINE_VERTICES = 20
OUTLINE_OFF_MM = 4.0       # the clicked outline points lie farther from a given outline than this: not this hand's
# a click this far outside the outline found in a photo (a fingertip clicked past the finger's end by more than
# a third of a fingertip's length) is not on the hand the photo shows
CLICK_OUTSIDE_MM = 8.0
# an outline found in a photo keeps a vertex every this many mm of its length: the warp's silhouettes are
# rasters of photo.PIXEL_MM, so a finer outline (a photo of more pixels per mm) only costs time
OUTLINE_STEP_MM = 0.25
# the feature points that lie on a hand's outline, in order around it from the ulnar side of the wrist over
# the fingertips to the radial side (a right hand's outline counter-clockwise seen from the back)
OUTLINE_POINTS = ("wrist_ulnar", "tip5", "web45", "tip4", "web34", "tip3", "web23", "tip2", "web12", "tip1",
                  "wrist_radial")
VIEWS = ("dorsal", "palmar")
# joint order from the wrist outward, per digit: each must lie farther from the wrist than the one before
CHAINS = {d: naming.digit_chain(d) for d in naming.DIGITS}
DIGIT_OF = {k: d for d, chain in CHAINS.items() for k in chain}


@dataclass(frozen=True)
class PhotoPoints:
    """Validated input: ``points`` name -> (x, y) pixels, ``mm_per_pixel``, ``image_size`` (w, h), and the
    hand's ``outline`` ((k, 2) pixels, a closed polygon) or None."""

    points: dict
    mm_per_pixel: float
    image_size: tuple
    outline: np.ndarray | None = None


def parse_points(data, file="feature-point file") -> PhotoPoints:
    """Validate a feature-point file (``{"image_size", "ruler": {"p0", "p1", "distance_mm"}, "points"}``, and
    optionally ``"outline": [[x, y], ...]``, the hand's outline in pixels)."""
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
    outline = None
    if data.get("outline") is not None:
        outline = _parse_outline(data["outline"], where["outline"], (w, h), dist / pix)
    return PhotoPoints(points=points, mm_per_pixel=dist / pix, image_size=(w, h), outline=outline)


def _parse_outline(value, where, image_size, mm_per_pixel):
    w, h = image_size
    schema.listing(value, where, MIN_OUTLINE_VERTICES)
    poly = np.array([schema.vector(p, where[i], 2) for i, p in enumerate(value)])
    outside = np.flatnonzero((poly[:, 0] < 0) | (poly[:, 0] > w) | (poly[:, 1] < 0) | (poly[:, 1] > h))
    if len(outside):
        where[int(outside[0])].fail(f"{poly[outside[0]].tolist()} lies outside the {w:.0f} x {h:.0f} image")
    from .photo import signed_area

    area = abs(signed_area(poly)) * mm_per_pixel ** 2
    if area < 2000.0:
        where.fail(f"encloses {area:.0f} mm^2 by the ruler's scale, too little for a hand (at least 2000): "
                   f"give the hand's whole outline as one closed polygon of pixels")
    return poly


def with_photo_outline(photo: PhotoPoints, pixels, name="the photo") -> PhotoPoints:
    """The feature points with the hand's outline found in the photograph they were clicked on (``pixels
    (h, w[, c])``, rows top down, as :func:`.image.read_image` gives them; :func:`.photo.outline_from_image`),
    in the clicks' pixels (y down), as a points file's ``"outline"`` would give it. Refused: a picture of
    another size than the file's ``image_size`` (the clicks were made on another image), one where no hand
    stands out from the background, and an outline that clicks lie far outside of (the photo shows something
    else, or the clicks are another photo's)."""
    from . import image
    from . import photo as photo_module

    if photo.outline is not None:
        raise AnatomicHandError(f"the feature-point file has an outline and {name} would give another: leave the "
                                f"photo out, or the outline out of the file")
    px = np.asarray(pixels)
    h, w = px.shape[:2]
    fw, fh = photo.image_size
    if (round(fw), round(fh)) != (w, h):
        raise AnatomicHandError(f"{name} is {w} x {h} pixels, but the points were clicked on an image of "
                                f"{fw:.0f} x {fh:.0f} (the file's image_size): give the photo they were clicked on, "
                                f"at its own size")
    try:
        outline = photo_module.outline_from_image(image.outline_pixels(px))
    except AnatomicHandError as e:
        raise AnatomicHandError(f"{name}: {e}") from None
    cum = photo_module.arc_lengths(outline)
    keep = np.unique(np.searchsorted(cum, np.arange(0.0, cum[-1], OUTLINE_STEP_MM / photo.mm_per_pixel),
                                     side="right") - 1)
    outline = outline[keep]
    sil = photo_module.fill_polygon(outline * [1, -1], photo_module.frame_around(outline * [1, -1], px=1.0))
    names = list(photo.points)
    clicks = np.array([photo.points[k] for k in names]) * [1, -1]
    inside = sil.contains(clicks)
    off = np.array([np.linalg.norm(outline * [1, -1] - p, axis=1).min() for p in clicks]) * photo.mm_per_pixel
    out = np.flatnonzero(~inside & (off > CLICK_OUTSIDE_MM))
    if len(out):
        listed = ", ".join(names[i] for i in out[:6]) + (" ..." if len(out) > 6 else "")
        raise AnatomicHandError(f"{listed} lie{'s' if len(out) == 1 else ''} {off[out].min():.0f}"
                                + (f"-{off[out].max():.0f}" if len(out) > 1 else "")
                                + f" mm outside the hand found in {name} ({len(out)} of {len(names)} clicks): the "
                                  f"photo shows something else, or the points were clicked on another image")
    return replace(photo, outline=outline)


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
    holds the in-plane residual of a rotation-only and of a mirrored placement (which says the side), the
    plane ``(c, e1, e2, n)`` and ``to_plane``, the map of photo mm onto its coordinates (:func:`to_plane`)."""
    c, e1, e2, n = fitting_plane(sources, view, volar, plane)
    s2 = np.column_stack([(sources - c) @ e1, (sources - c) @ e2])
    heights = (sources - c) @ n
    i, j, _ = _farthest_pair(sources)
    out, out_transform = {}, {}
    for mirrored in (False, True):
        flip = np.array([-1.0, 1.0]) if mirrored else np.array([1.0, 1.0])
        t = photo2d * flip
        centre = t.mean(axis=0)
        t = t - centre
        ang = _rotate_onto(t[j] - t[i], s2[j] - s2[i])
        R = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
        t = t @ R.T + s2.mean(axis=0)
        out[mirrored] = (t, float(np.linalg.norm(t - s2, axis=1).mean()))
        out_transform[mirrored] = (centre, R, s2.mean(axis=0))
    t2, _ = out[False]
    _, _, d_tgt = _farthest_pair(photo2d)
    _, _, d_src_plane = _farthest_pair(s2)     # both diameters measured in the plane the photo shows
    ratio = d_tgt / d_src_plane
    targets = c + np.outer(t2[:, 0], e1) + np.outer(t2[:, 1], e2) + np.outer(heights * ratio, n)
    return targets, {"residual_mm": out[False][1], "mirrored_residual_mm": out[True][1], "diameter_ratio": ratio,
                     "to_plane": out_transform[False], "plane": (c, e1, e2, n)}


def to_plane(fit, photo_mm):
    """Photo points ``(k, 2)`` (mm, y up) in the plane coordinates of :func:`place_targets`' ``fit``."""
    centre, R, shift = fit["to_plane"]
    return (np.asarray(photo_mm, float) - centre) @ R.T + shift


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


def loo_misses(sources2d, photo2d):
    """``(miss (n,), normalised (n,), predicted (n, 2))``: where a thin-plate warp of all the other points puts
    each point (in-plane, mm), how far the point lies from there, and that distance over the prediction's
    leverage (see :data:`REFUSE_MM`)."""
    from scipy.interpolate import RBFInterpolator

    n = len(sources2d)
    miss, norm, pred = np.zeros(n), np.zeros(n), np.zeros((n, 2))
    for k in range(n):
        keep = np.arange(n) != k
        # the interpolated unit vectors are the prediction's weights on the other points
        f = RBFInterpolator(sources2d[keep], np.column_stack([photo2d[keep], np.eye(n - 1)]),
                            kernel="thin_plate_spline", degree=1, smoothing=1.0)
        r = f(sources2d[k:k + 1])[0]
        pred[k] = r[:2]
        miss[k] = np.linalg.norm(r[:2] - photo2d[k])
        norm[k] = miss[k] / np.sqrt(1.0 + np.sum(r[2:] ** 2))
    return miss, norm, pred


def _level(name):
    """A feature point's kind: ``tip``, ``dip``, ``pip``, ``ip``, ``mcp``, ``web``..."""
    return name.rstrip("0123456789")


def _digit_lines(names, pos, skip_level=None):
    """digit -> ``(centre, direction)``: the straight line through its clicked points (those of ``skip_level``
    left out; at least two), the digit's axis on the photo."""
    out = {}
    for d, chain in CHAINS.items():
        pts = [pos[k] for k in chain if k in names and _level(k) != skip_level]
        if len(pts) >= 2:
            pts = np.array(pts)
            c = pts.mean(axis=0)
            out[d] = (c, np.linalg.svd(pts - c)[2][0])
    return out


def _distance_to_line(p, line):
    c, u = line
    q = np.asarray(p, float) - c
    return float(abs(q[0] * u[1] - q[1] * u[0]))


def _swapped(a, b):
    a, b = sorted((a, b), key=FEATURE_POINTS.index)
    return f"{a} and {b} look swapped"


def _finger(d):
    return naming.DIGIT_NAMES[d] + ("" if d == 1 else " finger")


def _off_digit(names, pos):
    """``name -> (digit it lies on or None, how far from its own, message)`` of the clicks off their digit
    (:func:`on_other_digits`) among ``names``."""
    from .photo import WEB_DIGITS

    wrong = {}
    for k in names:
        if k in DIGIT_OF:
            d = DIGIT_OF[k]
            lines = _digit_lines([n for n in names if n != k], pos, _level(k))
            if d not in lines or len(lines) < 2:
                continue
            dist = {e: _distance_to_line(pos[k], line) for e, line in lines.items()}
            e = min(dist, key=dist.get)
            if e != d and dist[e] < 0.5 * dist[d] and dist[d] > OFF_DIGIT_MM:
                wrong[k] = (e, dist[d], f"{k} lies on the {_finger(e)}, {dist[d]:.0f} mm from the line of its own")
        elif k in WEB_DIGITS:
            a, b = WEB_DIGITS[k]
            lines = _digit_lines(names, pos)
            if not {a, b} <= set(lines) or len(lines) < 3:
                continue
            dist = {e: _distance_to_line(pos[k], line) for e, line in lines.items()}
            own = max(dist[a], dist[b])
            near = sorted(dist, key=dist.get)[:2]
            if set(near) != {a, b} and min(v for e, v in dist.items() if e not in (a, b)) < 0.5 * own \
                    and own > OFF_DIGIT_MM:
                wrong[k] = (None, own, f"{k} lies between the {_finger(min(near))} and the {_finger(max(near))}, "
                                       f"not between the {_finger(a)} and the {_finger(b)}")
    return wrong


def on_other_digits(names, photo2d) -> list:
    """Messages for the clicks that lie on another digit than their own: a digit's point nearer another digit's
    line (through that digit's clicks of the other kinds) than half its distance from its own, at least
    :data:`OFF_DIGIT_MM` from its own; a web nearer a third digit's line than half its distance from its own
    two. One at a time, each then left out of the others' lines; two points of one kind each on the other's
    digit are a swapped pair. In-plane mm."""
    names = list(names)
    pos = dict(zip(names, photo2d))
    found = {}
    while True:
        wrong = _off_digit(names, pos)
        if not wrong:
            break
        # the click whose leaving out clears most of the others (a bad knuckle bends its digit's line), then
        # the farthest off
        k = min(wrong, key=lambda n: (len(_off_digit([m for m in names if m != n], pos)), -wrong[n][1]))
        found[k] = wrong[k]
        names.remove(k)
    messages, done = [], set()
    for k, (e, _, text) in found.items():
        if k in done:
            continue
        partner = next((j for j, (e2, _, _) in found.items() if j != k and j not in done and _level(j) == _level(k)
                        and e2 == DIGIT_OF.get(k) and e == DIGIT_OF.get(j)), None)
        messages.append(_swapped(k, partner) if partner else text)
        done |= {k, partner}
    return messages


def screen_points(names, sources2d, photo2d, refuse_mm=None, relax_mm=None):
    """``(refused, relaxed)``: messages naming the clicks that the others contradict (a miss beyond
    :data:`REFUSE_MM`), and ``name -> miss (mm)`` of the clicks that only disagree more than usual (beyond
    :data:`RELAX_MM`), which the warp relaxes. Worst first, one at a time, each left out of the predictions
    of the rest, so that one bad click does not condemn its neighbours. In-plane coordinates, mm."""
    refuse_mm = REFUSE_MM if refuse_mm is None else refuse_mm
    relax_mm = RELAX_MM if relax_mm is None else relax_mm
    names = list(names)
    keep = np.ones(len(names), bool)
    flagged, relaxed = [], {}
    while keep.sum() > MIN_POINTS // 2:
        idx = np.flatnonzero(keep)
        miss, norm, _ = loo_misses(sources2d[idx], photo2d[idx])
        k = int(np.argmax(norm))
        if norm[k] <= relax_mm:
            break
        if norm[k] > refuse_mm:
            flagged.append(int(idx[k]))
        else:
            relaxed[names[idx[k]]] = round(float(miss[k]), 1)
        keep[idx[k]] = False
    if not flagged:
        return [], relaxed
    return _name_misplaced(names, sources2d, photo2d, keep, flagged), relaxed


def _name_misplaced(names, sources2d, photo2d, keep, flagged):
    """A message for each misplaced click: a swapped pair (each where the trusted clicks put the other), or how
    far it lies from where the trusted clicks put it."""
    from scipy.interpolate import RBFInterpolator

    clean = RBFInterpolator(sources2d[keep], photo2d[keep], kernel="thin_plate_spline", degree=1, smoothing=1.0)
    suspects = np.flatnonzero(~keep)             # the flagged and the relaxed
    pred = {names[i]: clean(sources2d[i:i + 1])[0] for i in suspects}
    pos = dict(zip(names, photo2d))
    messages, done = [], set()
    for i in flagged:
        a = names[i]
        if a in done:
            continue
        partner = next((names[j] for j in suspects if names[j] != a and names[j] not in done
                        and np.linalg.norm(pos[a] - pred[names[j]]) < RELAX_MM
                        and np.linalg.norm(pos[names[j]] - pred[a]) < RELAX_MM), None)
        if partner:
            messages.append(_swapped(a, partner))
            done |= {a, partner}
        else:
            messages.append(f"{a} lies {np.linalg.norm(pos[a] - pred[a]):.0f} mm from where the other points put it")
            done.add(a)
    return messages


@dataclass(frozen=True, eq=False)
class WarpResult:
    reference: Reference
    targets: dict            # name -> (3,) target feature points (mm)
    report: dict


def rbf_warp(sources, targets, smoothing=0.0):
    """The warp function ``f (m, 3) -> (m, 3)``: biharmonic RBF (kernel r) with an affine term; ``smoothing`` a
    number or one per point."""
    from scipy.interpolate import RBFInterpolator

    return RBFInterpolator(np.asarray(sources, float), np.asarray(targets, float), kernel="linear", degree=1,
                           smoothing=np.asarray(smoothing, float))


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
    # the photo's pose of the digits (a thumb held back, fingers apart) is the new rest: ranges follow it
    new_skel = kinematics.with_rest_bend(skel, replace(skel, heads=heads, tails=tails, frames=frames))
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
    """The palm's side of a reference: minus the normal of the palm's plane that :mod:`.photo` photographs (the
    plane of the wrist centre and the four fingers' knuckles), so ``plane="palm"`` is the plane the source
    points were clicked in."""
    from . import photo

    return -photo.palm_normal(photo.skeleton_joints(ref.skeleton))


def _plane_coordinates(fit):
    """``(view, to2d)``: the view down the plane's normal and the map of 3D points to its coordinates."""
    from . import photo

    c, e1, e2, n = fit["plane"]
    v = photo.View(normal=n, up=e2)          # right = e2 x n = e1
    off = v.plane(c[None])[0]
    return v, off, (lambda p: v.plane(p) - off)


def _arc_point(contour, s, cum):
    """Points at arc lengths ``s`` along a closed contour with cumulative lengths ``cum`` (:func:`arc_lengths`)."""
    closed = np.vstack([contour, contour[:1]])
    s = np.mod(np.atleast_1d(np.asarray(s, float)), cum[-1])
    i = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(contour) - 1)
    t = (s - cum[i]) / np.maximum(cum[i + 1] - cum[i], 1e-12)
    return closed[i] + t[:, None] * (closed[i + 1] - closed[i])


def _hand_arc(contour, anchors: dict):
    """Arc lengths of the anchors along the contour from ``wrist_ulnar`` over the fingertips (the way that
    meets ``tip3`` before ``wrist_radial``) and a function of arc length from there to contour points."""
    from .photo import arc_lengths

    cum = arc_lengths(contour)
    per = cum[-1]
    at = {k: cum[np.argmin(np.linalg.norm(contour - p, axis=1))] for k, p in anchors.items()}
    s0 = at["wrist_ulnar"]
    sign = 1.0 if (at["tip3"] - s0) % per < (at["wrist_radial"] - s0) % per else -1.0
    pos = {k: ((v - s0) * sign) % per for k, v in at.items()}
    return pos, (lambda s: _arc_point(contour, s0 + sign * np.asarray(s, float), cum))


def _in_order(names, pos_a, pos_b):
    """The longest run of ``names`` (in outline order) whose arc positions increase on both outlines."""
    best = [[n] for n in names]
    for i, n in enumerate(names):
        for j in range(i):
            m = names[j]
            if pos_a[m] < pos_a[n] and pos_b[m] < pos_b[n] and len(best[j]) + 1 > len(best[i]):
                best[i] = best[j] + [n]
    return max(best, key=len)


def _photo_anchors(contour, sil, clicked, predicted, guess):
    """The outline's feature points on the photo's outline: the clicked ones as clicked; the others found there
    by their definitions (:mod:`.photo`) with the joints and the points that the warp of the clicks alone
    predicts: a wrist side on the line across the predicted wrist, a web at the bottom of the outline between
    the two fingertips along the digits' bisector, a fingertip where the outline between its neighbours lies
    farthest from the wrist (two passes, each from the other's last estimate)."""
    from . import photo

    def snap(p):
        return contour[np.argmin(np.linalg.norm(contour - p, axis=1))]

    anchors = {k: clicked[k] if k in clicked else snap(guess[k]) for k in OUTLINE_POINTS}
    radial, ulnar, _, _ = photo.wrist_sides(sil, predicted)
    for k, p in (("wrist_radial", radial), ("wrist_ulnar", ulnar)):
        if k not in clicked and p is not None:
            anchors[k] = p
    for _ in range(2):
        for i, k in enumerate(OUTLINE_POINTS[1:-1], start=1):
            if k in clicked:
                continue
            pos, at = _hand_arc(contour, anchors)
            lo, hi = pos[OUTLINE_POINTS[i - 1]], pos[OUTLINE_POINTS[i + 1]]
            if not lo < hi:
                continue
            pts = at(np.linspace(lo, hi, 400))
            if k.startswith("web"):
                da, db = (np.diff(predicted.digits[d][:2], axis=0)[0] for d in photo.WEB_DIGITS[k])
                bis = da / np.linalg.norm(da) + db / np.linalg.norm(db)
                anchors[k] = pts[np.argmin(pts @ bis)]
            else:
                anchors[k] = pts[np.argmax(np.linalg.norm(pts - predicted.wrist, axis=1))]
    return anchors


def outline_controls(ref: Reference, names, targets, fit, outline_mm, f0):
    """Silhouette constraints from the photo's outline (module docstring): ``(sources (m, 3), targets (m, 3),
    info)``. ``outline_mm (k, 2)`` the outline in photo mm (y up), ``f0`` the warp of the clicks alone, which
    says where the outline's unclicked feature points are looked for."""
    from . import photo

    view, off, to2d = _plane_coordinates(fit)
    c, e1, e2, n = fit["plane"]
    poly = to_plane(fit, outline_mm)
    sil_photo = photo.fill_polygon(poly, photo.frame_around(poly))
    photo_contour = sil_photo.contour()
    ref_sil = photo.silhouette(to2d(ref.skin_vertices), ref.skin_faces)
    ref_contour = ref_sil.contour()
    t2 = dict(zip(names, to2d(targets)))
    predicted = photo.skeleton_joints(ref.skeleton, f0(ref.skeleton.heads), f0(ref.skeleton.tails)).mapped(to2d)
    guess = dict(zip(OUTLINE_POINTS, to2d(f0(np.array([ref.feature_points[k] for k in OUTLINE_POINTS])))))
    photo_anchor = _photo_anchors(photo_contour, sil_photo, t2, predicted, guess)
    clicked_on = [np.linalg.norm(photo_contour - t2[k], axis=1).min() for k in OUTLINE_POINTS if k in t2]
    if clicked_on and np.median(clicked_on) > OUTLINE_OFF_MM:
        raise AnatomicHandError(f"the outline does not pass through the clicked fingertips, webs and wrist sides "
                                f"(they lie {np.median(clicked_on):.0f} mm from it, half of them farther): give the "
                                f"outline of this hand, in the photo's pixels, or leave it out")
    ref_pos, ref_at = _hand_arc(ref_contour, {k: to2d(ref.feature_points[k][None])[0] for k in OUTLINE_POINTS})
    photo_pos, photo_at = _hand_arc(photo_contour, photo_anchor)
    kept = _in_order([k for k in OUTLINE_POINTS if k in photo_anchor], ref_pos, photo_pos)
    src2, tgt2 = [], []
    for a, b in zip(kept, kept[1:]):
        m = max(int((ref_pos[b] - ref_pos[a]) // OUTLINE_SPACING_MM), 1)
        u = np.arange(1, m) / m
        src2.append(ref_at(ref_pos[a] + u * (ref_pos[b] - ref_pos[a])))
        tgt2.append(photo_at(photo_pos[a] + u * (photo_pos[b] - photo_pos[a])))
    unclicked = [k for k in kept if k not in t2]
    src2.append(np.array([ref_at(ref_pos[k])[0] for k in unclicked]).reshape(-1, 2))
    tgt2.append(np.array([photo_anchor[k] for k in unclicked]).reshape(-1, 2))
    src2, tgt2 = np.vstack(src2), np.vstack(tgt2)
    clicked = to2d(np.array([ref.feature_points[k] for k in names]))
    far = np.linalg.norm(src2[:, None] - clicked[None], axis=2).min(axis=1) > OUTLINE_CLEARANCE_MM
    src2, tgt2 = src2[far], tgt2[far]
    on = photo.on_skin({i: p + off for i, p in enumerate(src2)}, ref.skin_vertices, ref.skin_faces, view)
    sources = np.array([on[i] for i in range(len(src2))]).reshape(-1, 3)
    heights = (sources - c) @ n * fit["diameter_ratio"]
    targets3 = c + np.outer(tgt2[:, 0], e1) + np.outer(tgt2[:, 1], e2) + np.outer(heights, n)
    info = {"outline_points": len(sources), "outline_anchors_found": unclicked,
            "outline_anchors_dropped": [k for k in photo_anchor if k not in kept]}
    return sources, targets3, info


def from_photo(photo: PhotoPoints, side="auto", view="dorsal", smoothing=0.0, check=True, plane="fit",
               ref: Reference | None = None) -> WarpResult:
    """Warp the reference hand (or ``ref``, of either side) to a photograph's feature points and, when it has
    one, its outline (module docstring)."""
    from .anatomy.reference import reference

    if view not in VIEWS:
        raise AnatomicHandError(f"view must be one of {', '.join(VIEWS)}")
    if plane not in PLANES:
        raise AnatomicHandError(f"plane must be one of {', '.join(PLANES)}")
    if not np.isfinite(smoothing) or smoothing < 0 or smoothing > MAX_SMOOTHING:
        raise AnatomicHandError(f"smoothing must be a number from 0 to {MAX_SMOOTHING:.0f} mm (0: through every "
                                f"click), not {smoothing}")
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
                                    f"hand from the other side): set the side to {other} or auto, or say the photo "
                                    f"shows the other side (command line: --side {other}, --view; in Blender: Side, "
                                    f"Photo shows)")
        detected = other
        ref = ref.mirrored()
        sources = np.array([ref.feature_points[k] for k in names])
        targets, fit = place_targets(sources, photo2d, view, volar_direction(ref), plane)
    relaxed = {}
    if check:
        _, _, to2d = _plane_coordinates(fit)
        problems = check_consistency(names, photo2d) or on_other_digits(names, photo2d)
        if not problems:
            problems, relaxed = screen_points(names, to2d(sources), to2d(targets))
        if problems:
            raise AnatomicHandError("the feature points contradict each other: " + "; ".join(problems)
                                    + " (move or leave out those points)")
    weights = np.array([smoothing + (RELAX_SMOOTHING if k in relaxed else 0.0) for k in names])
    f = rbf_warp(sources, targets, weights)
    info = {}
    if photo.outline is not None:
        outline_mm = np.column_stack([photo.outline[:, 0], -photo.outline[:, 1]]) * photo.mm_per_pixel
        extra_s, extra_t, info = outline_controls(ref, names, targets, fit, outline_mm, f)
        if len(extra_s):
            f = rbf_warp(np.vstack([sources, extra_s]), np.vstack([targets, extra_t]),
                         np.concatenate([weights, np.full(len(extra_s), smoothing + OUTLINE_SMOOTHING)]))
    warped = apply_warp(ref, f)
    report = {"side": detected, "view": view, "plane": plane, "points_used": names, "mm_per_pixel": photo.mm_per_pixel,
              "diameter_ratio": fit["diameter_ratio"], "in_plane_fit_mm": fit["residual_mm"],
              "smoothing": smoothing, "relaxed_points": relaxed,
              "control_point_error_mm": float(np.linalg.norm(f(sources) - targets, axis=1).max()),
              "hand_length_mm": float(np.linalg.norm(warped.feature_points["tip3"] - 0.5 * (
                  warped.feature_points["wrist_radial"] + warped.feature_points["wrist_ulnar"]))), **info}
    return WarpResult(reference=warped, targets=dict(zip(names, targets)), report=report)


def _check_size(ref: Reference, ratio: float, mm_per_pixel: float):
    """Refuse a hand whose size on the photo, by the ruler's scale, no person has (a mis-clicked ruler)."""
    fp = ref.feature_points
    length = ratio * float(np.linalg.norm(fp["tip3"] - 0.5 * (fp["wrist_radial"] + fp["wrist_ulnar"])))
    lo, hi = PLAUSIBLE_SIZE_RATIO
    if not lo <= ratio <= hi:
        raise AnatomicHandError(f"by the ruler ({mm_per_pixel:.4g} mm per pixel) the hand would be about "
                                f"{length:.0f} mm from wrist to middle fingertip, which no hand is; check the "
                                f"ruler's two clicks and its length (distance_mm; in Blender: Ruler Distance)")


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
