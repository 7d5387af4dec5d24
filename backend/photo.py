"""What a person clicks in a photograph of the back of a flat hand, and how near a warped hand comes to the hand
a photograph shows (docs/photo.md).

A photograph sees a hand as its outline and the top of its back: the 26 feature points of paper 2 sec. 5.1
are therefore defined here on a hand's *silhouette* in an orthographic view from the back of the hand
(:func:`dorsal_view`), with the hand's joint centres only to say which part of the outline belongs to which
digit and at what level a knuckle lies. The same definitions place the reference's source points
(:func:`~.anatomy.reference.place_feature_points`) and the clicks of a synthetic photograph of any rigged hand
(:func:`synthetic_clicks`), so that a warp is judged against a hand it did not make on fair terms.

``tip<d>``
    where the digit's distal phalanx axis, drawn on the photo, leaves the outline (the end of the fingertip);
``ip1``, ``pip<d>``, ``dip<d>``, ``mcp<d>``
    the knuckle: at the level of the joint centre, in the middle of the digit's outline across it where the
    digit stands free of its neighbours (a person clicks the middle of the finger at its crease or bump),
    over the joint centre where it does not (the knuckles of the palm);
``web<a><b>``
    the bottom of the visible gap between two digits: of the background between their axes, the point
    nearest the wrist along the bisector of the two digits' directions;
``wrist_radial``, ``wrist_ulnar``
    the outline on either side, on the line across the wrist joint centre perpendicular to the hand's
    long axis (wrist centre to the middle finger's knuckle);
``ulna_head``
    the bump of the ulna's head on the back of the wrist: :data:`ULNA_HEAD_LEVEL` of the wrist's width above
    the wrist line toward the elbow, :data:`ULNA_HEAD_INSET` of the wrist's width in from the ulnar outline.

A clicked point on the reference becomes a source point where the camera's ray through it first meets the
skin (the surface the photograph shows; for an outline point, just inside the outline).

Coordinates: a view maps a 3D point ``p`` to the plane point ``(p . right, p . up)`` in mm and to its height
``p . normal`` toward the camera; a :class:`Silhouette` is a raster of that plane, row 0 at the top.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import naming
from .errors import AnatomicHandError

PIXEL_MM = 0.25                 # the silhouettes' raster: a 0.25 mm pixel, the photo's in the issue's test bed
FREE_HALF_WIDTH_MM = 16.0       # a digit wider than twice this across a joint is no longer free (the palm)
# ulna_head, as fractions of the wrist's width in the photo; the two figures put the reference's rule point
# on its anatomical ulna head (layout.ULNA_HEAD, 12 mm proximal and 19 mm ulnar of the wrist centre)
ULNA_HEAD_LEVEL = 0.21
ULNA_HEAD_INSET = 0.17
WEBS = ((1, 2), (2, 3), (3, 4), (4, 5))
WEB_DIGITS = {naming.web(a): (a, b) for a, b in WEBS}

# The bone names of the MakeHuman default skeleton (the shared CC0 test hand, and any rig of that
# convention): per digit, its bones from the metacarpal to the distal phalanx; finger1 is the thumb, whose
# finger1-1 is its metacarpal.
MAKEHUMAN_WRIST = "wrist"
MAKEHUMAN_CHAINS = {1: ("finger1-1", "finger1-2", "finger1-3"),
                    **{d: (f"metacarpal{d - 1}", f"finger{d}-1", f"finger{d}-2", f"finger{d}-3") for d in (2, 3, 4, 5)}}


# 16-point subsets a user might click, the photo evaluation's designed ones: ten points left out each time
SUBSETS_16 = {
    "no fingertips": ("tip1", "tip2", "tip3", "tip4", "tip5", "web12", "web23", "web34", "web45", "ulna_head"),
    "no knuckle row": ("mcp1", "mcp2", "mcp3", "mcp4", "mcp5", "web12", "web23", "web34", "web45", "ulna_head"),
    "thumb and DIPs": ("tip1", "ip1", "mcp1", "web12", "dip2", "dip3", "dip4", "dip5", "ulna_head", "web45"),
    "no wrist": ("wrist_radial", "wrist_ulnar", "ulna_head", "dip2", "dip3", "dip4", "dip5", "pip2", "pip5", "ip1"),
}


class PhotoGeometryError(AnatomicHandError):
    """A hand whose outline, in the photo's view, does not show what a definition needs (a closed gap...)."""


# ---------------------------------------------------------------------------------------------------------
# The hand's joints and the view
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class HandJoints:
    """Joint centres of a hand (mm, 3D or 2D): ``wrist`` and per digit ``digits[d] (k, dim)`` from its MCP
    outward, ending at the end of its distal phalanx (thumb: MCP, IP, end; fingers: MCP, PIP, DIP, end)."""

    wrist: np.ndarray
    digits: dict
    side: str = "right"

    def mapped(self, fn) -> "HandJoints":
        """Every point through ``fn (k, dim) -> (k, dim')``."""
        return HandJoints(wrist=fn(self.wrist[None])[0], digits={d: fn(p) for d, p in self.digits.items()},
                          side=self.side)

    def mcp(self, d):
        return self.digits[d][0]


def hand_joints(heads, tails, chains, wrist, side="right") -> HandJoints:
    """:class:`HandJoints` of any skeleton: ``heads``/``tails (B, 3)``, ``chains`` digit -> bone indices from
    the metacarpal to the distal phalanx, ``wrist`` the index of the bone whose head is the wrist's centre."""
    heads, tails = np.asarray(heads, float), np.asarray(tails, float)
    digits = {d: np.vstack([heads[list(c[1:])], tails[c[-1]][None]]) for d, c in chains.items()}
    return HandJoints(wrist=heads[wrist].copy(), digits=digits, side=side)


def skeleton_chains(skel) -> tuple[dict, int]:
    """``(chains, wrist)`` of the reference family's skeleton (:class:`~.skeleton.Skeleton`)."""
    chains = {d: tuple(skel.bone(b) for b in (naming.metacarpal(d),) + naming.phalanges(d)) for d in naming.DIGITS}
    return chains, skel.bone(naming.WRIST)


def skeleton_joints(skel, heads=None, tails=None) -> HandJoints:
    """The joints of a reference-family skeleton, or of ``heads``/``tails`` in its bone order (a posed,
    scaled or warped copy)."""
    chains, wrist = skeleton_chains(skel)
    return hand_joints(skel.heads if heads is None else heads, skel.tails if tails is None else tails, chains,
                       wrist, skel.side)


@dataclass(frozen=True, eq=False)
class View:
    """An orthographic camera: ``normal (3,)`` toward the camera, ``up (3,)`` image-up (unit, orthogonal)."""

    normal: np.ndarray
    up: np.ndarray

    @property
    def right(self) -> np.ndarray:
        return np.cross(self.up, self.normal)

    def plane(self, points) -> np.ndarray:
        """``(k, 2)`` plane coordinates (right, up) of ``points (k, 3)``."""
        p = np.asarray(points, float)
        return np.column_stack([p @ self.right, p @ self.up])

    def height(self, points) -> np.ndarray:
        return np.asarray(points, float) @ self.normal

    def point(self, uv, height=0.0) -> np.ndarray:
        """3D points of plane coordinates ``uv (k, 2)`` at ``height``."""
        uv = np.atleast_2d(np.asarray(uv, float))
        return np.outer(uv[:, 0], self.right) + np.outer(uv[:, 1], self.up) + np.outer(
            np.broadcast_to(height, len(uv)), self.normal)


def palm_normal(joints: HandJoints) -> np.ndarray:
    """Unit normal of the palm (the plane of the wrist centre and the knuckles of the four fingers) pointing
    out of the back of the hand."""
    pts = np.vstack([joints.wrist[None]] + [joints.mcp(d)[None] for d in naming.FINGERS])
    _, _, Vt = np.linalg.svd(pts - pts.mean(axis=0))
    n = Vt[2]
    up = joints.mcp(3) - joints.wrist
    # seen from the back with the fingers up, a right hand has its thumb on the left, a left hand on the right
    thumb_right = (joints.mcp(1) - joints.wrist) @ np.cross(up, n) > 0
    if thumb_right == (joints.side == "right"):
        n = -n
    return n


def dorsal_view(joints: HandJoints) -> View:
    """The photograph of the back of a hand lying flat: the camera looks along the palm's normal, image-up is
    from the wrist toward the middle finger's knuckle."""
    n = palm_normal(joints)
    up = joints.mcp(3) - joints.wrist
    up = up - n * (up @ n)
    return View(normal=n, up=up / np.linalg.norm(up))


# ---------------------------------------------------------------------------------------------------------
# Silhouettes
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class Silhouette:
    """A binary raster of a plane: ``mask (H, W)``; pixel ``(r, c)`` covers the square whose top-left corner is
    ``origin + (c, -r) * px`` (plane mm)."""

    mask: np.ndarray
    origin: np.ndarray
    px: float

    def continuous(self, uv):
        """Fractional ``(row, col)`` of plane points (pixel centres at integers)."""
        uv = np.atleast_2d(np.asarray(uv, float))
        return (self.origin[1] - uv[:, 1]) / self.px - 0.5, (uv[:, 0] - self.origin[0]) / self.px - 0.5

    def centres(self, rows, cols) -> np.ndarray:
        return np.column_stack([self.origin[0] + (np.asarray(cols) + 0.5) * self.px,
                                self.origin[1] - (np.asarray(rows) + 0.5) * self.px])

    def contains(self, uv) -> np.ndarray:
        """Whether each plane point lies on the silhouette (its pixel is set; outside the raster: no)."""
        r, c = self.continuous(uv)
        r, c = np.rint(r).astype(int), np.rint(c).astype(int)
        ok = (r >= 0) & (c >= 0) & (r < self.mask.shape[0]) & (c < self.mask.shape[1])
        out = np.zeros(len(r), bool)
        out[ok] = self.mask[r[ok], c[ok]]
        return out

    def outline_mask(self) -> np.ndarray:
        """``(H, W)`` the outline: set pixels with an unset 4-neighbour."""
        m = np.pad(self.mask, 1)
        return m[1:-1, 1:-1] & ~(m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:])

    def outline(self) -> np.ndarray:
        """``(k, 2)`` plane points of the outline."""
        r, c = np.nonzero(self.outline_mask())
        return self.centres(r, c)

    def exit(self, start, direction, max_mm=400.0) -> np.ndarray | None:
        """Where the ray from ``start`` (on the silhouette) along ``direction`` first leaves it: the last point
        on it, to a quarter pixel; None if ``start`` is off the silhouette."""
        d = np.asarray(direction, float) / np.linalg.norm(direction)
        s = np.asarray(start, float)
        t = np.arange(0.0, max_mm, self.px / 4)
        on = self.contains(s + np.outer(t, d))
        if not on[0]:
            return None
        k = np.argmin(on) if not on.all() else len(t)
        return s + t[k - 1] * d

    def nearest_on(self, uv) -> np.ndarray:
        """The centre of the set pixel nearest a plane point (the point itself if its pixel is set)."""
        uv = np.asarray(uv, float)
        if self.contains(uv)[0]:
            return uv
        r, c = np.nonzero(self.mask)
        pts = self.centres(r, c)
        return pts[np.argmin(np.linalg.norm(pts - uv, axis=1))]

    def contour(self) -> np.ndarray:
        """``(k, 2)`` plane points of the outer boundary of the largest 8-connected component, in order around
        it, counter-clockwise (Moore-neighbour tracing over the pixel centres)."""
        from scipy import ndimage

        lab, count = ndimage.label(self.mask, structure=np.ones((3, 3)))
        if count == 0:
            raise PhotoGeometryError("the silhouette is empty")
        sizes = np.bincount(lab.ravel())[1:]
        comp = np.pad(lab == 1 + int(np.argmax(sizes)), 1)
        rows, cols = np.nonzero(comp)
        start = (int(rows[0]), int(cols[0]))           # the first pixel in raster order: its west is free
        ring = ((0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1))   # clockwise on screen
        c, b = start, (start[0], start[1] - 1)
        first_b = b
        out = [c]
        for _ in range(8 * comp.size):
            i0 = ring.index((b[0] - c[0], b[1] - c[1]))
            for k in range(1, 9):
                r_, c_ = ring[(i0 + k) % 8]
                p = (c[0] + r_, c[1] + c_)
                if comp[p]:
                    pr, pc = ring[(i0 + k - 1) % 8]
                    b, c = (c[0] + pr, c[1] + pc), p
                    break
            else:
                break                                  # a single pixel
            if c == start and b == first_b:
                break
            out.append(c)
        rc = np.array(out) - 1
        pts = self.centres(rc[:, 0], rc[:, 1])
        if signed_area(pts) < 0:
            pts = pts[::-1]
        return pts

    def exterior(self) -> np.ndarray:
        """``(H, W)`` the background connected to the raster's border (not holes inside the hand)."""
        from scipy import ndimage

        lab, _ = ndimage.label(~self.mask)
        border = np.unique(np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]]))
        return np.isin(lab, border[border > 0])


def rasterise(points2d, faces, origin, px, shape) -> np.ndarray:
    """``(H, W)`` bool: the pixels whose centre lies in one of the triangles ``faces`` of ``points2d (n, 2)``
    (plane mm; the raster's frame as in :class:`Silhouette`)."""
    tri = np.asarray(points2d, float)[np.asarray(faces)]
    col = (tri[..., 0] - origin[0]) / px - 0.5
    row = (origin[1] - tri[..., 1]) / px - 0.5
    H, W = shape
    c0 = np.clip(np.ceil(col.min(axis=1)), 0, W).astype(int)
    c1 = np.clip(np.floor(col.max(axis=1)), -1, W - 1).astype(int)
    r0 = np.clip(np.ceil(row.min(axis=1)), 0, H).astype(int)
    r1 = np.clip(np.floor(row.max(axis=1)), -1, H - 1).astype(int)
    area = (col[:, 1] - col[:, 0]) * (row[:, 2] - row[:, 0]) - (col[:, 2] - col[:, 0]) * (row[:, 1] - row[:, 0])
    keep = np.flatnonzero((c1 >= c0) & (r1 >= r0) & (np.abs(area) > 1e-12))
    mask = np.zeros(shape, bool)
    hh_all, ww_all = r1 - r0 + 1, c1 - c0 + 1
    keep = keep[np.lexsort((ww_all[keep], hh_all[keep]))]
    start = 0
    while start < len(keep):
        # a chunk of triangles of similar box size (sorted by height, then width), each tested over the
        # chunk's tallest height times its widest width, about two million tests at a time
        grown = (np.arange(1, len(keep) - start + 1) * np.maximum.accumulate(hh_all[keep[start:]])
                 * np.maximum.accumulate(ww_all[keep[start:]]))
        n = max(1, int(np.searchsorted(grown, 2_000_000, side="right")))
        idx = keep[start:start + n]
        start += len(idx)
        hh, ww = hh_all[idx].max(), ww_all[idx].max()
        rr = r0[idx, None, None] + np.arange(hh)[None, :, None]
        cc = c0[idx, None, None] + np.arange(ww)[None, None, :]
        inside = (rr <= r1[idx, None, None]) & (cc <= c1[idx, None, None])
        sgn = np.sign(area[idx])[:, None, None]
        for a, b in ((0, 1), (1, 2), (2, 0)):
            ea = (col[idx, b] - col[idx, a])[:, None, None] * (rr - row[idx, a][:, None, None]) \
                - (row[idx, b] - row[idx, a])[:, None, None] * (cc - col[idx, a][:, None, None])
            inside &= ea * sgn >= -1e-9
        mask[np.broadcast_to(rr, inside.shape)[inside], np.broadcast_to(cc, inside.shape)[inside]] = True
    return mask


def silhouette(points2d, faces, px=PIXEL_MM, margin_mm=8.0, frame=None) -> Silhouette:
    """The silhouette of a mesh whose vertices are already in plane coordinates ``points2d (n, 2)``; ``frame``
    (another silhouette) makes it on that one's raster, else on a raster around the mesh."""
    pts = np.asarray(points2d, float)
    if frame is not None:
        origin, px, shape = frame.origin, frame.px, frame.mask.shape
    else:
        lo, hi = pts.min(axis=0) - margin_mm, pts.max(axis=0) + margin_mm
        origin = np.array([lo[0], hi[1]])
        shape = (int(np.ceil((hi[1] - lo[1]) / px)), int(np.ceil((hi[0] - lo[0]) / px)))
    return Silhouette(mask=rasterise(pts, faces, origin, px, shape), origin=np.asarray(origin, float), px=px)


def frame_around(*groups, px=PIXEL_MM, margin_mm=8.0) -> Silhouette:
    """An empty raster that holds every group of plane points."""
    pts = np.vstack([np.asarray(g, float) for g in groups])
    lo, hi = pts.min(axis=0) - margin_mm, pts.max(axis=0) + margin_mm
    shape = (int(np.ceil((hi[1] - lo[1]) / px)), int(np.ceil((hi[0] - lo[0]) / px)))
    return Silhouette(mask=np.zeros(shape, bool), origin=np.array([lo[0], hi[1]]), px=px)


# ---------------------------------------------------------------------------------------------------------
# Outlines: a polygon as a silhouette, arc length, the hand found in a photograph's pixels
# ---------------------------------------------------------------------------------------------------------
def signed_area(poly) -> float:
    """The signed area of a closed polygon ``(k, 2)``: positive when it runs counter-clockwise."""
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def fill_polygon(polygon, frame: Silhouette) -> Silhouette:
    """The silhouette of a closed polygon ``(k, 2)`` (plane mm; even-odd rule) on ``frame``'s raster."""
    poly = np.asarray(polygon, float)
    H, W = frame.mask.shape
    a, b = poly, np.roll(poly, -1, axis=0)
    ys = frame.origin[1] - (np.arange(H) + 0.5) * frame.px
    mask = np.zeros((H, W), bool)
    lo, hi = np.minimum(a[:, 1], b[:, 1]), np.maximum(a[:, 1], b[:, 1])
    for r, y in enumerate(ys):
        e = np.flatnonzero((lo <= y) & (y < hi))
        if len(e) < 2:
            continue
        x = a[e, 0] + (y - a[e, 1]) * (b[e, 0] - a[e, 0]) / (b[e, 1] - a[e, 1])
        x = np.sort(x)
        for x0, x1 in zip(x[0::2], x[1::2]):
            c0 = int(np.ceil((x0 - frame.origin[0]) / frame.px - 0.5))
            c1 = int(np.floor((x1 - frame.origin[0]) / frame.px - 0.5))
            mask[r, max(c0, 0):min(c1, W - 1) + 1] = True
    return Silhouette(mask=mask, origin=frame.origin, px=frame.px)


def arc_lengths(poly, closed=True) -> np.ndarray:
    """Cumulative length at each vertex of a polyline (closed: the last entry is the whole perimeter)."""
    p = np.vstack([poly, poly[:1]]) if closed else poly
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])


def outline_from_image(image, min_fraction=0.02) -> np.ndarray:
    """The outline of the hand in a photograph: ``image (H, W)`` or ``(H, W, 3)`` pixels, the hand on a plain
    background that fills the image's border. The pixels that differ from the border's colour more than
    Otsu's threshold, their largest component with its holes filled, traced: ``(k, 2)`` pixel ``(x, y)``
    (y down), the polygon a feature-point file's ``"outline"`` holds."""
    from scipy import ndimage

    img = np.asarray(image, float)
    if img.ndim == 2:
        img = img[..., None]
    if img.ndim != 3 or min(img.shape[:2]) < 8:
        raise AnatomicHandError("an image is an (H, W) or (H, W, channels) array of at least 8 x 8 pixels")
    border = np.concatenate([img[0], img[-1], img[:, 0], img[:, -1]])
    diff = np.abs(img - np.median(border, axis=0)).max(axis=2)
    if np.ptp(diff) <= 1e-9:
        raise AnatomicHandError("no hand found in the image: it is one plain colour")
    hist, edges = np.histogram(diff, bins=256)
    centres = 0.5 * (edges[:-1] + edges[1:])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * centres) / np.maximum(w0, 1)
    m1 = (np.sum(hist * centres) - np.cumsum(hist * centres)) / np.maximum(w1, 1)
    threshold = centres[np.argmax(w0 * w1 * (m0 - m1) ** 2)]
    fg = diff > threshold
    if not fg.any() or fg.all() or diff[fg].mean() - diff[~fg].mean() < 4.0 * diff[~fg].std():
        raise AnatomicHandError("no hand found in the image: nothing in it stands out from the colour of its border "
                                "(photograph the hand on a plain background that it does not touch all round)")
    lab, count = ndimage.label(fg)
    sizes = np.bincount(lab.ravel())[1:]
    hand = ndimage.binary_fill_holes(lab == 1 + int(np.argmax(sizes)))
    if hand.mean() < min_fraction:
        raise AnatomicHandError(f"no hand found in the image: the largest object covers "
                                f"{100 * hand.mean():.1f}% of it")
    # pixel (x, y) as a plane point (x, -y): a raster whose pixel (r, c) has its centre at (c + 0.5, -(r + 0.5))
    sil = Silhouette(mask=hand, origin=np.array([0.0, 0.0]), px=1.0)
    pts = sil.contour()
    return np.column_stack([pts[:, 0], -pts[:, 1]])


# ---------------------------------------------------------------------------------------------------------
# The clicked definitions (module docstring)
# ---------------------------------------------------------------------------------------------------------
def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _perp(v):
    return np.array([-v[1], v[0]])


def _tip(sil, chain):
    start, end = chain[-2], chain[-1]
    hit = sil.exit(start, end - start)
    if hit is None:
        hit = sil.exit(sil.nearest_on(start), end - start)
    return hit


def _knuckle(sil, chain, k):
    """The knuckle of joint ``k`` of a digit's 2D chain (module docstring)."""
    p = chain[k]
    axis = _unit(chain[k + 1] - chain[max(k - 1, 0)]) if k > 0 else _unit(chain[1] - chain[0])
    if not sil.contains(p)[0]:
        return p
    q = _perp(axis)
    a, b = sil.exit(p, q, FREE_HALF_WIDTH_MM + 1), sil.exit(p, -q, FREE_HALF_WIDTH_MM + 1)
    if np.linalg.norm(a - p) > FREE_HALF_WIDTH_MM or np.linalg.norm(b - p) > FREE_HALF_WIDTH_MM:
        return p
    return 0.5 * (a + b)


def _web(sil, outside, joints2d: HandJoints, a, b):
    """The bottom of the visible gap between digits a and b (module docstring)."""
    ca, cb = joints2d.digits[a], joints2d.digits[b]
    da, db = _unit(ca[1] - ca[0]), _unit(cb[1] - cb[0])
    bis = _unit(da + db)
    r, c = np.nonzero(outside)
    pts = sil.centres(r, c)
    side_a = (pts - ca[0]) @ _perp(da)
    side_b = (pts - cb[0]) @ _perp(db)
    toward_b = np.sign((cb[0] - ca[0]) @ _perp(da))
    toward_a = np.sign((ca[0] - cb[0]) @ _perp(db))
    mid = 0.5 * (ca[0] + cb[0])
    reach = np.linalg.norm(ca[0] - cb[0])
    level = (pts - mid) @ bis
    # a gap that ends beyond the first free joint of either digit is closed in this view
    ends = min((ca[1] - mid) @ bis, (cb[1] - mid) @ bis)
    sel = (side_a * toward_b > 0) & (side_b * toward_a > 0) & (level > -reach)
    if not sel.any() or level[sel].min() > ends:
        raise PhotoGeometryError(f"{naming.web(a)}: the {naming.DIGIT_NAMES[a]} and the {naming.DIGIT_NAMES[b]} "
                                 f"touch in the photo's view (no gap between them to click)")
    k = np.flatnonzero(sel)[np.argmin(level[sel])]
    # from the deepest background pixel half a pixel toward the hand: the outline at the gap's bottom
    return pts[k] - 0.5 * sil.px * bis


def wrist_sides(sil, joints2d: HandJoints):
    """``(radial, ulnar, up, toward ulnar)``: the outline's two sides on the line across the wrist centre
    (module docstring) and the directions of the hand and of the ulnar side; a side is None off the outline."""
    w = joints2d.wrist
    up = _unit(joints2d.mcp(3) - w)
    across = _perp(up)
    radial_sign = np.sign((joints2d.mcp(1) - w) @ across)
    start = w if sil.contains(w)[0] else sil.nearest_on(w)
    radial, ulnar = sil.exit(start, radial_sign * across), sil.exit(start, -radial_sign * across)
    return radial, ulnar, up, -radial_sign * across


def clicked_points(sil: Silhouette, joints2d: HandJoints) -> dict:
    """The 26 feature points (plane mm) of a hand's silhouette ``sil`` and its joints in the same plane."""
    out = {}
    for d, chain in joints2d.digits.items():
        out[naming.tip(d)] = _tip(sil, chain)
        names = [naming.mcp(d), naming.THUMB_IP] if d == 1 else [naming.mcp(d), naming.pip(d), naming.dip(d)]
        for k, name in enumerate(names):
            out[name] = _knuckle(sil, chain, k)
    outside = sil.exterior()
    for a, b in WEBS:
        out[naming.web(a)] = _web(sil, outside, joints2d, a, b)
    radial, ulnar, up, to_ulnar = wrist_sides(sil, joints2d)
    out["wrist_radial"], out["wrist_ulnar"] = radial, ulnar
    width = np.linalg.norm(radial - ulnar)
    level = 0.5 * (radial + ulnar) - ULNA_HEAD_LEVEL * width * up
    edge = sil.exit(level if sil.contains(level)[0] else sil.nearest_on(level), to_ulnar)
    out["ulna_head"] = edge - ULNA_HEAD_INSET * width * to_ulnar
    missing = [k for k, v in out.items() if v is None]
    if missing:
        raise PhotoGeometryError(f"{', '.join(missing)}: the hand's outline does not show them in the photo's view")
    from .anatomy.tables import FEATURE_POINTS

    return {k: np.asarray(out[k], float) for k in FEATURE_POINTS}


def on_skin(points2d: dict, vertices, faces, view: View) -> dict:
    """Where the camera's ray through each clicked plane point first meets the skin (3D); for a point on the
    outline whose ray grazes past the skin, the nearest ray within 2 mm that meets it."""
    from . import geometry

    vertices, faces = np.asarray(vertices, float), np.asarray(faces)
    top = float(view.height(vertices).max()) + 10.0
    tri = view.plane(vertices)[faces]
    lo, hi = tri.min(axis=1) - 1e-6, tri.max(axis=1) + 1e-6
    ring = [np.zeros(2)] + [r * np.array([np.cos(a), np.sin(a)]) for r in (0.1, 0.25, 0.5, 1.0, 2.0)
                            for a in np.linspace(0, 2 * np.pi, 12, endpoint=False)]
    out = {}
    for name, p in points2d.items():
        hit = None
        for off in ring:
            q = np.asarray(p, float) + off
            near = np.flatnonzero(np.all((lo <= q) & (q <= hi), axis=1))     # triangles whose box holds q
            if len(near):
                hit = geometry.first_hit(view.point(q[None], top)[0], -view.normal, vertices, faces[near])
            if hit is not None:
                break
        if hit is None:
            raise PhotoGeometryError(f"{name}: no skin under the point in the photo's view")
        out[name] = hit
    return out


def feature_points(vertices, faces, joints: HandJoints, view: View | None = None) -> dict:
    """The 26 source feature points (3D, on the skin) of a hand by the clicked definitions, in its dorsal view
    unless ``view`` is given."""
    view = view or dorsal_view(joints)
    uv = view.plane(vertices)
    sil = silhouette(uv, faces)
    clicks = clicked_points(sil, joints.mapped(view.plane))
    return on_skin(clicks, vertices, faces, view)


# ---------------------------------------------------------------------------------------------------------
# A rigged hand of another family laid flat on a table, by its own skeleton and skin weights
# ---------------------------------------------------------------------------------------------------------
def _rotation_between(a, b):
    """The smallest rotation taking direction a onto direction b."""
    from .rotations import axis_angle

    a, b = _unit(a), _unit(b)
    axis = np.cross(a, b)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.eye(3)
    return axis_angle(axis / s, np.arctan2(s, a @ b))


def pose_bones(vertices, weights, heads, tails, parents, turns: dict):
    """Linear blend skinning of a rig by world rotations: bone ``b`` in ``turns`` is turned by ``turns[b]``
    (3, 3) about its head on top of its parent's turn, every other bone turns with its parent; heads follow
    their parents. ``weights (n, B)`` rows summing to 1 (a vertex with no weight stays). Returns ``(vertices,
    heads, tails)``."""
    heads, tails = np.asarray(heads, float), np.asarray(tails, float)
    B = len(heads)
    R = np.tile(np.eye(3), (B, 1, 1))
    new_heads = heads.copy()
    done = np.zeros(B, bool)
    while not done.all():
        for b in np.flatnonzero(~done):
            p = parents[b]
            if p >= 0 and not done[p]:
                continue
            Rp = R[p] if p >= 0 else np.eye(3)
            if p >= 0:
                new_heads[b] = new_heads[p] + Rp @ (heads[b] - heads[p])
            R[b] = turns[b] @ Rp if b in turns else Rp
            done[b] = True
    new_tails = new_heads + np.einsum("bij,bj->bi", R, tails - heads)
    W = np.asarray(weights.todense() if hasattr(weights, "todense") else weights, float)
    v = np.asarray(vertices, float)
    moved = np.einsum("nb,bni->ni", W, np.einsum("bij,nj->bni", R, v) + (new_heads - np.einsum(
        "bij,bj->bi", R, heads))[:, None, :])
    rest = 1.0 - W.sum(axis=1)
    return moved + rest[:, None] * v, new_heads, new_tails


def lay_flat(vertices, weights, heads, tails, parents, chains: dict, wrist: int, side="right", spread_deg=4.0,
             thumb_deg=40.0):
    """A rigged hand as it lies flat on a table, posed by its own skeleton and weights: the wrist straightened
    (the forearm's axis, the wrist bone's parent, turned into the palm's plane), each finger's phalanges in a
    straight line parallel to the palm at its own spread plus ``spread_deg`` away from the middle finger, the
    thumb's phalanges straight and parallel to the palm ``thumb_deg`` from the index. ``chains`` digit ->
    bone indices from the metacarpal outward (:func:`hand_joints`). Returns ``(vertices, heads, tails)``."""
    heads, tails = np.asarray(heads, float), np.asarray(tails, float)
    J = hand_joints(heads, tails, chains, wrist, side)
    n = palm_normal(J)
    axis = J.mcp(3) - J.wrist
    lateral = _unit(np.cross(n, axis))
    along = np.cross(lateral, n)
    fore = _unit(heads[wrist] - heads[parents[wrist]]) if parents[wrist] >= 0 else along
    # the wrist: a turn about the lateral axis that puts the forearm's axis into the palm's plane
    theta = np.arctan2(-(n @ fore), np.cross(lateral, n) @ fore)
    from .rotations import axis_angle

    Rw = axis_angle(lateral, theta)
    if abs(fore @ (Rw @ n)) > abs(fore @ n):
        Rw = Rw.T
    turns = {wrist: Rw}
    along1, lateral1 = Rw @ along, Rw @ lateral

    def in_plane(angle):
        return np.cos(angle) * along1 + np.sin(angle) * lateral1

    def angle_of(v):
        v = Rw @ v
        return np.arctan2(v @ lateral1, v @ along1)

    index_angle = angle_of(tails[chains[2][1]] - heads[chains[2][1]])
    middle_angle = angle_of(tails[chains[3][1]] - heads[chains[3][1]])
    for d, chain in chains.items():
        if d == 1:
            radial = np.sign(angle_of(J.mcp(1) - J.wrist) - index_angle)
            target = in_plane(index_angle + radial * np.radians(thumb_deg))
        else:
            a = angle_of(tails[chain[1]] - heads[chain[1]])
            away = np.sign(a - middle_angle) if d != 3 else 0.0
            target = in_plane(a + away * np.radians(spread_deg))
        # each phalanx turned onto the digit's line, its parent's turn taken into account
        carried = Rw
        for b in chain[1:]:
            old = carried @ (tails[b] - heads[b])
            turn = _rotation_between(old, target)
            turns[b] = turn
            carried = turn @ carried
    return pose_bones(vertices, weights, heads, tails, parents, turns)


def makehuman_laid_flat(folder):
    """The shared MakeHuman hand in ``folder`` (its README's files) laid flat by its own skeleton and skin
    weights (:func:`lay_flat`): ``(flat vertices, faces, joints, rig)``, ``rig`` its rest ``(vertices, heads,
    tails, parents, chains, wrist)``; None when the folder lacks the hand."""
    from .foreign import makehuman

    hand = makehuman(folder)
    if hand is None:
        return None
    v, f, heads, tails, parents, chains, wrist = (hand.vertices, hand.faces, hand.heads, hand.tails, hand.parents,
                                                  hand.chains, hand.wrist)
    flat, h, t = lay_flat(v, hand.weights, heads, tails, parents, chains, wrist)
    return flat, f, hand_joints(h, t, chains, wrist), (v, heads, tails, parents, chains, wrist)


def weights_from_groups(groups: dict, bone_names, n_vertices):
    """``(n, B)`` skin weights, rows normalised, from vertex groups ``name -> [[vertex, weight], ...]`` (the
    layout of the shared MakeHuman hand's weights file); names absent from ``bone_names`` are refused."""
    index = {n: i for i, n in enumerate(bone_names)}
    unknown = sorted(set(groups) - set(index))
    if unknown:
        raise AnatomicHandError(f"weights of unknown bones {unknown[:4]}")
    W = np.zeros((n_vertices, len(bone_names)))
    for name, pairs in groups.items():
        a = np.asarray(pairs, float).reshape(-1, 2)
        np.add.at(W[:, index[name]], a[:, 0].astype(int), a[:, 1])
    s = W.sum(axis=1, keepdims=True)
    return np.divide(W, s, out=np.zeros_like(W), where=s > 0)


# ---------------------------------------------------------------------------------------------------------
# A synthetic photograph and how near a warp comes to it
# ---------------------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class PhotoTruth:
    """What a synthetic photograph shows, in its frame (mm, pixel ``(x, y)`` at ``(x, -y) * mm_per_pixel``, the
    frame :func:`~.warp.parse_points` reads clicks in): the hand's mesh there (``points2d (n, 2)``, ``faces``)
    and its noise-free ``clicks``."""

    points2d: np.ndarray
    faces: np.ndarray
    clicks: dict


def synthetic_photo(vertices, faces, joints: HandJoints, view: View | None = None, mm_per_pixel=PIXEL_MM,
                    noise_px=2.0, rng=None, margin_mm=40.0, ruler_mm=200.0):
    """An orthographic photograph of a hand from the back (its :func:`dorsal_view` unless ``view``), clicked
    by the definitions of this module with ``noise_px`` (standard deviation, each axis) of click noise:
    ``(feature-point document, PhotoTruth)``. The document holds all 26 points and a ``ruler_mm`` ruler
    above the fingertips; the image shows the hand and ``margin_mm`` around its points (the forearm leaves it
    at the bottom)."""
    view = view or dorsal_view(joints)
    rng = np.random.default_rng(rng)
    uv = view.plane(vertices)
    sil = silhouette(uv, faces, px=mm_per_pixel)
    clicks = clicked_points(sil, joints.mapped(view.plane))
    pts = np.array(list(clicks.values()))
    lo, hi = pts.min(axis=0) - margin_mm, pts.max(axis=0) + margin_mm
    hi[0] = max(hi[0], lo[0] + ruler_mm + 2 * margin_mm)
    w, h = int(np.ceil((hi[0] - lo[0]) / mm_per_pixel)), int(np.ceil((hi[1] - lo[1]) / mm_per_pixel))
    offset = np.array([-lo[0], -hi[1]])          # plane (u, v) + offset = the photo frame (x, -y) * mm
    pixels = {k: np.array([(p[0] + offset[0]), -(p[1] + offset[1])]) / mm_per_pixel for k, p in clicks.items()}
    noisy = {k: np.clip(p + rng.normal(0.0, noise_px, 2), 0, [w, h]) for k, p in pixels.items()}
    y_ruler = 0.5 * margin_mm / mm_per_pixel          # above the fingertips, clear of the hand
    x0 = margin_mm / mm_per_pixel
    doc = {"image_size": [w, h],
           "ruler": {"p0": [x0, y_ruler], "p1": [x0 + ruler_mm / mm_per_pixel, y_ruler], "distance_mm": ruler_mm},
           "points": {k: [float(p[0]), float(p[1])] for k, p in noisy.items()}}
    truth = PhotoTruth(points2d=uv + offset, faces=np.asarray(faces), clicks={k: p + offset for k, p in clicks.items()})
    return doc, truth


def _mm_per_pixel(doc):
    return doc["ruler"]["distance_mm"] / float(np.linalg.norm(np.subtract(doc["ruler"]["p1"], doc["ruler"]["p0"])))


def photo_map(targets: dict, doc: dict):
    """``(A (2, 3), b (2,))``: the map from a warp's 3D frame to the photo's frame, recovered from its targets
    (which lie, up to their heights along the plane's normal, at the photo's points turned and moved): the
    least-squares affine map of the targets onto the photo points, which is exact for such targets."""
    names = [k for k in targets if k in doc["points"]]
    mpp = _mm_per_pixel(doc)
    P = np.array([doc["points"][k] for k in names], float) * [mpp, -mpp]
    T = np.array([targets[k] for k in names], float)
    X = np.column_stack([T, np.ones(len(T))])
    M, *_ = np.linalg.lstsq(X, P, rcond=None)
    return M[:3].T, M[3]


def outline_distance(a: Silhouette, b: Silhouette, keep) -> float:
    """Mean distance (mm) between the outlines of two silhouettes on one raster, both ways, over the outline
    points where ``keep (k, 2) -> (k,) bool`` holds."""
    from scipy import ndimage

    out = []
    for s, t in ((a, b), (b, a)):
        dist = ndimage.distance_transform_edt(~t.outline_mask()) * t.px
        r, c = np.nonzero(s.outline_mask())
        sel = keep(s.centres(r, c))
        out.append(float(dist[r[sel], c[sel]].mean()))
    return 0.5 * (out[0] + out[1])


def hand_side_of_wrist(clicks: dict):
    """``keep (k, 2) -> bool``: points on the fingers' side of the wrist line (through ``wrist_radial`` and
    ``wrist_ulnar``): the part of an outline that the photo's points describe."""
    r, u = clicks["wrist_radial"], clicks["wrist_ulnar"]
    mid = 0.5 * (r + u)
    n = _perp(_unit(r - u))
    if (clicks["tip3"] - mid) @ n < 0:
        n = -n
    return lambda p: (np.atleast_2d(p) - mid) @ n >= 0


def evaluate(vertices, faces, tips3d: dict, A, b, truth: PhotoTruth) -> dict:
    """How near a hand (``vertices``, 3D, and its fingertips ``tips3d`` name -> (3,), e.g. a warped hand's
    feature points) placed in the photo's frame by ``(A, b)`` (:func:`photo_map`) comes to the hand the
    photo shows: ``outline_mm`` (:func:`outline_distance` over the hand beyond the wrist line) and ``tip_mm``
    (digit -> in the photo's plane, the distance of its fingertip from the true one, the noise-free click)."""
    def to_photo(p):
        return np.asarray(p, float) @ A.T + b

    placed = to_photo(vertices)
    frame = frame_around(truth.points2d, placed)
    true_sil = silhouette(truth.points2d, truth.faces, frame=frame)
    sil = silhouette(placed, faces, frame=frame)
    tips = {d: float(np.linalg.norm(to_photo(tips3d[naming.tip(d)][None])[0] - truth.clicks[naming.tip(d)]))
            for d in naming.DIGITS}
    return {"outline_mm": outline_distance(true_sil, sil, hand_side_of_wrist(truth.clicks)), "tip_mm": tips}


SHADE_MM = 6.0      # photo_image's shading: the skin darkens over this distance in from the outline


def photo_image(doc: dict, truth: PhotoTruth, rng=None, skin=(196, 152, 128), background=(236, 234, 230),
                noise=5.0, shade=0.0) -> np.ndarray:
    """``(h, w, 3) uint8``: the synthetic photograph as pixels, the hand's silhouette in a skin colour on a
    plain background with a dark ruler bar under the ruler's clicks, and sensor noise (the test bed of
    :func:`outline_from_image`); ``shade`` darkens the skin by up to that fraction toward the outline, as a
    rounded hand lit from above looks, over :data:`SHADE_MM`."""
    from scipy import ndimage

    rng = np.random.default_rng(rng)
    w, h = doc["image_size"]
    mpp = _mm_per_pixel(doc)
    frame = Silhouette(mask=np.zeros((int(h), int(w)), bool), origin=np.array([0.0, 0.0]), px=mpp)
    img = np.empty((int(h), int(w), 3))
    img[:] = background
    hand = silhouette(truth.points2d, truth.faces, frame=frame).mask
    depth = np.clip(ndimage.distance_transform_edt(hand) * mpp / SHADE_MM, 0.0, 1.0)
    lit = 1.0 - shade * (1.0 - np.sqrt(depth))
    img[hand] = np.asarray(skin, float) * lit[hand][:, None]
    (x0, y0), (x1, _) = doc["ruler"]["p0"], doc["ruler"]["p1"]
    img[int(y0) - 8:int(y0) + 8, int(x0):int(x1) + 1] = (40, 40, 40)
    img += rng.normal(0.0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def judge(doc: dict, truth: PhotoTruth, pixels=None, **warp_options) -> dict:
    """Warp the reference to a synthetic photograph (:func:`~.warp.from_photo` with ``warp_options``; with
    ``pixels``, the photograph's picture, the outline found in it, :func:`~.warp.with_photo_outline`) and
    :func:`evaluate` the result: ``outline_mm``, ``tip_mm`` and the warp's ``report``."""
    from . import warp

    clicked = warp.parse_points(doc)
    if pixels is not None:
        clicked = warp.with_photo_outline(clicked, pixels)
    res = warp.from_photo(clicked, **warp_options)
    A, b = photo_map(res.targets, doc)
    w = res.reference
    return {**evaluate(w.skin_vertices, w.skin_faces, w.feature_points, A, b, truth), "report": res.report}


def judge_unwarped(doc: dict, truth: PhotoTruth, ref) -> dict:
    """:func:`evaluate` of the reference itself, seen in its dorsal view and placed on the photo by the
    similarity (turn, scale, shift) that best maps its feature points onto the clicks."""
    view = dorsal_view(skeleton_joints(ref.skeleton))
    names = [k for k in doc["points"] if k in ref.feature_points]
    mpp = _mm_per_pixel(doc)
    src = view.plane(np.array([ref.feature_points[k] for k in names]))
    dst = np.array([doc["points"][k] for k in names], float) * [mpp, -mpp]
    a, b = src - src.mean(axis=0), dst - dst.mean(axis=0)
    za, zb = a[:, 0] + 1j * a[:, 1], b[:, 0] + 1j * b[:, 1]
    c = np.sum(np.conj(za) * zb) / np.sum(np.abs(za) ** 2)          # scale times the turn, as one complex number
    M = np.array([[c.real, -c.imag], [c.imag, c.real]])
    A = M @ np.vstack([view.right, view.up])
    return evaluate(ref.skin_vertices, ref.skin_faces, ref.feature_points, A, dst.mean(axis=0) - M @ src.mean(axis=0),
                    truth)
