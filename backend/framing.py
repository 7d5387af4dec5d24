"""Framing of renders (``anatomic-hand render``): the camera that frames a hand, the grid of a contact sheet
and the tiling of pictures into it, the layout of Blender's image pixels, and the colour ramp that shows
per-vertex variance. The add-on only writes these numbers into Blender (cameras, images, a Color Ramp node).
"""
from __future__ import annotations

import numpy as np

# camera axes (columns: right, up, toward the camera) in Blender's frame: the palm faces -Y at rest and the
# fingers point -Z, so the palmar view looks from -Y with image-up along -Z (fingers up)
CAMERA_AXES = {"palmar": np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]).T,
               "dorsal": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]).T}

# matplotlib's viridis (sRGB) at 17 evenly spaced positions, the stops of the Color Ramp that colours
# per-vertex variance in renders (Blender has no matplotlib). A ramp interpolates its stops in linear light;
# with 17 stops it stays within 6/255 of viridis. tests/test_render.py checks the table against matplotlib.
VIRIDIS_STOPS = np.array([
    (0.2670, 0.0049, 0.3294), (0.2823, 0.0950, 0.4173), (0.2788, 0.1755, 0.4834), (0.2590, 0.2515, 0.5247),
    (0.2297, 0.3224, 0.5457), (0.1994, 0.3876, 0.5546), (0.1727, 0.4488, 0.5579), (0.1490, 0.5081, 0.5573),
    (0.1276, 0.5669, 0.5506), (0.1206, 0.6258, 0.5335), (0.1579, 0.6838, 0.5017), (0.2461, 0.7389, 0.4520),
    (0.3692, 0.7889, 0.3829), (0.5160, 0.8312, 0.2943), (0.6785, 0.8637, 0.1895), (0.8456, 0.8873, 0.0997),
    (0.9932, 0.9062, 0.1439)])


def camera_for(points_m, view="palmar", aspect=0.75, margin=1.08, wrist_m=None, elbow_m=None, forearm_m=0.06):
    """An orthographic camera that frames points (Blender metres): ``(4x4 camera matrix, ortho scale)``.

    With ``wrist_m`` and ``elbow_m`` only the hand and ``forearm_m`` of the forearm are framed (points farther
    up the arm are left out of the framing, not of the picture).
    """
    p = np.asarray(points_m, float)
    if wrist_m is not None and elbow_m is not None:
        axis = np.asarray(elbow_m, float) - np.asarray(wrist_m, float)
        axis /= np.linalg.norm(axis)
        p = p[(p - wrist_m) @ axis < forearm_m]
    R = CAMERA_AXES[view]
    local = p @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    centre = R @ (0.5 * (lo + hi))
    width, height = hi[0] - lo[0], hi[1] - lo[1]
    scale = margin * max(width, height / aspect) if aspect <= 1 else margin * max(width * aspect, height)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = centre + R[:, 2] * (hi[2] - lo[2] + 1.0)
    return M, float(scale)


def label_placement(ortho_scale: float, aspect: float, size=0.035) -> tuple:
    """Where a picture's label goes, in the camera's coordinates (metres): ``(text size, x, y)`` of a text
    ``size`` of the frame's larger extent, in the lower left corner with a margin of 0.6 of its size."""
    half_w, half_h = (0.5 * ortho_scale, 0.5 * ortho_scale / aspect) if aspect >= 1 else (
        0.5 * ortho_scale * aspect, 0.5 * ortho_scale)
    text = size * ortho_scale
    return float(text), float(-half_w + 0.6 * text), float(-half_h + 0.6 * text)


def turntable(points_m, count: int) -> tuple:
    """A turntable of ``count`` pictures about the vertical through the points' centre: ``(centre (3,),
    angles (count,), every turned point (count n, 3))`` (the last is what the camera frames)."""
    p = np.asarray(points_m, float)
    centre = p.mean(axis=0)
    angles = turntable_angles(count)
    return centre, angles, turned(p, centre, angles)


def turntable_angles(count: int) -> np.ndarray:
    """``count`` angles (radians) of one turn, evenly spaced, the first at 0."""
    return np.arange(int(count)) * (2.0 * np.pi / int(count))


def turned(points_m, centre, angles) -> np.ndarray:
    """The points turned about the vertical (Blender's z) through ``centre`` by each angle, all together: what a
    turntable's camera must frame."""
    p = np.asarray(points_m, float) - centre
    out = []
    for a in angles:
        c, s = np.cos(a), np.sin(a)
        out.append(p @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + centre)
    return np.concatenate(out)


def label(name: str) -> str:
    """The words written on a picture of a batch, from its file name: ``mode01_-3.0sd`` -> ``Shape 01, -3.0 SD``,
    ``random_003`` -> ``random hand 3``, ``frame_0012`` -> ``frame 12``; other names with their underscores as
    spaces."""
    import re

    m = re.fullmatch(r"mode(\d+)_([-+]?\d+(?:\.\d+)?)sd", name)
    if m:
        return f"Shape {int(m.group(1)):02d}, {float(m.group(2)):+.1f} SD"
    m = re.fullmatch(r"(random|frame|turn)_(\d+)", name)
    if m:
        return f"{ {'random': 'random hand', 'frame': 'frame', 'turn': 'turn'}[m.group(1)]} {int(m.group(2))}"
    return name.replace("_", " ")


def sheet_layout(count, columns=None):
    """Columns and rows of a contact sheet for ``count`` pictures."""
    cols = columns or int(np.ceil(np.sqrt(count * 1.5)))
    cols = max(1, min(cols, count))
    return cols, int(np.ceil(count / cols))


def tile(images, columns=None, gap=8, background=255) -> np.ndarray:
    """A contact sheet ``(H, W, 3) uint8``: ``(h, w, 3|4) uint8`` pictures (rows top down) in a grid of
    :func:`sheet_layout`, left to right then top down, each in a cell of the largest picture's size, alpha
    composited on ``background``."""
    imgs = []
    for im in images:
        im = np.asarray(im)
        if im.shape[2] == 4:
            a = im[:, :, 3:4].astype(float) / 255.0
            im = (im[:, :, :3] * a + background * (1 - a) + 0.5).astype(np.uint8)
        imgs.append(im)
    if not imgs:
        raise ValueError("a contact sheet needs at least one picture")
    h = max(i.shape[0] for i in imgs)
    w = max(i.shape[1] for i in imgs)
    cols, rows = sheet_layout(len(imgs), columns)
    sheet = np.full((rows * h + (rows + 1) * gap, cols * w + (cols + 1) * gap, 3), background, np.uint8)
    for k, im in enumerate(imgs):
        r, c = divmod(k, cols)
        y, x = gap + r * (h + gap), gap + c * (w + gap)
        sheet[y:y + im.shape[0], x:x + im.shape[1]] = im
    return sheet


def from_blender_pixels(pixels, width, height) -> np.ndarray:
    """A picture ``(height, width, 4) uint8`` (rows top down) from a Blender image's ``pixels``: floats in
    [0, 1], RGBA, rows bottom up."""
    px = np.asarray(pixels, np.float32).reshape(height, width, 4)[::-1]
    return (np.clip(px, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def to_blender_pixels(image) -> np.ndarray:
    """A Blender image's ``pixels`` ``(h * w * 4,) float32`` (RGBA, rows bottom up) for a picture
    ``(h, w, 3|4) uint8`` (rows top down); an RGB picture is opaque."""
    im = np.asarray(image, np.uint8)
    if im.shape[2] == 3:
        im = np.concatenate([im, np.full(im.shape[:2] + (1,), 255, np.uint8)], axis=2)
    return (im[::-1].astype(np.float32) / 255.0).ravel()


def srgb_to_linear(rgb) -> np.ndarray:
    """Display (sRGB) colours to the linear values Blender's colour sockets and ramps take."""
    c = np.asarray(rgb, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def variance_ramp() -> list:
    """The stops ``[(position, (r, g, b, 1.0))]`` (linear colours) of the Color Ramp for per-vertex variance."""
    lin = srgb_to_linear(VIRIDIS_STOPS)
    pos = np.linspace(0.0, 1.0, len(lin))
    return [(float(t), (float(r), float(g), float(b), 1.0)) for t, (r, g, b) in zip(pos, lin)]


def ramp_values(values) -> np.ndarray:
    """Values ``(n,)`` scaled to [0, 1] by their largest (the ramp's input: 1 is the largest variance)."""
    v = np.asarray(values, float)
    return np.clip(v / max(float(v.max(initial=0.0)), 1e-300), 0.0, 1.0).astype(np.float32)
