"""Pictures without a plotting library: a small software rasteriser for meshes (orthographic, z-buffered,
Gouraud-shaded, supersampled), a PNG writer, a colour map and SVG line charts. Used for reports that people
look at rather than read (``anatomic-hand model-report``); renders in Blender are ``anatomic-hand render``'s.
"""
from __future__ import annotations

import base64
import struct
import zlib
from html import escape

import numpy as np

from .geometry import vertex_normals

# Views as camera rows (image right, image up, toward the viewer) in the ISB world frame (x anterior, y up,
# z right): the palm toward the viewer, fingers up.
VIEWS = {"palmar": np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]]),
         "dorsal": np.array([[0.0, 0.0, -1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]])}
# perceptually ordered colour map (viridis, sampled at 5 points)
COLOUR_MAP = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], float) / 255.0
LIGHT = np.array([0.3, 0.4, 0.87])


def colour_map(values, vmax=None) -> np.ndarray:
    """RGB in [0, 1] ``(n, 3)`` for values scaled to [0, vmax] (vmax defaults to the largest value)."""
    v = np.asarray(values, float)
    vmax = float(v.max()) if vmax is None else float(vmax)
    t = np.clip(v / max(vmax, 1e-300), 0.0, 1.0) * (len(COLOUR_MAP) - 1)
    k = np.minimum(t.astype(int), len(COLOUR_MAP) - 2)
    f = (t - k)[:, None]
    return COLOUR_MAP[k] * (1 - f) + COLOUR_MAP[k + 1] * f


def srgb_to_linear(rgb) -> np.ndarray:
    """Display (sRGB) colours to the linear values renderers take as colour attributes."""
    c = np.asarray(rgb, float)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def render_mesh(vertices, faces, colours, size, view="palmar", frame=None, background=(1.0, 1.0, 1.0),
                supersample=2) -> np.ndarray:
    """Orthographic picture ``(h, w, 3) uint8`` of a mesh with per-vertex ``colours (n, 3)`` in [0, 1].

    ``size`` is ``(w, h)`` pixels; ``frame`` a ``(centre (2,), half_extent)`` in the camera's image plane
    (mm) so that several meshes share one scale; by default the mesh fills the picture.
    """
    w, h = size
    W, H = w * supersample, h * supersample
    R = VIEWS[view] if isinstance(view, str) else np.asarray(view, float)
    p = np.asarray(vertices, float) @ R.T
    if frame is None:
        lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
        frame = (0.5 * (lo + hi), 0.5 * float(max((hi - lo)[0] * h / w, (hi - lo)[1])) * 1.05)
    centre, half = frame
    scale = 0.5 * H / half
    px = (p[:, 0] - centre[0]) * scale + 0.5 * W
    py = 0.5 * H - (p[:, 1] - centre[1]) * scale
    shade = 0.25 + 0.75 * np.abs(vertex_normals(p, np.asarray(faces)) @ (LIGHT / np.linalg.norm(LIGHT)))
    col = np.asarray(colours, float) * shade[:, None]
    image = np.empty((H * W, 3))
    image[:] = background
    depth = np.full(H * W, -np.inf)
    tri = np.asarray(faces, np.int64)
    x0 = np.floor(px[tri].min(axis=1)).astype(int)
    y0 = np.floor(py[tri].min(axis=1)).astype(int)
    x1 = np.ceil(px[tri].max(axis=1)).astype(int)
    y1 = np.ceil(py[tri].max(axis=1)).astype(int)
    extent = np.maximum(x1 - x0, y1 - y0) + 1
    bucket = np.ceil(np.log2(np.maximum(extent, 1))).astype(int)
    for b in np.unique(bucket):
        sel = np.flatnonzero(bucket == b)
        n = 2 ** int(b)
        oy, ox = np.mgrid[0:n, 0:n]
        cx = x0[sel, None] + ox.ravel()[None]          # (T, n*n) candidate pixels
        cy = y0[sel, None] + oy.ravel()[None]
        a, bb, c = tri[sel, 0], tri[sel, 1], tri[sel, 2]
        sx, sy = cx + 0.5, cy + 0.5
        d = (py[bb] - py[c]) * (px[a] - px[c]) + (px[c] - px[bb]) * (py[a] - py[c])
        d = np.where(np.abs(d) < 1e-12, np.nan, d)[:, None]
        l0 = ((py[bb] - py[c])[:, None] * (sx - px[c][:, None]) + (px[c] - px[bb])[:, None] * (sy - py[c][:, None])) / d
        l1 = ((py[c] - py[a])[:, None] * (sx - px[c][:, None]) + (px[a] - px[c])[:, None] * (sy - py[c][:, None])) / d
        l2 = 1 - l0 - l1
        inside = (l0 >= 0) & (l1 >= 0) & (l2 >= 0) & (cx >= 0) & (cx < W) & (cy >= 0) & (cy < H)
        t, k = np.nonzero(inside)
        if not len(t):
            continue
        L = np.stack([l0[t, k], l1[t, k], l2[t, k]], axis=1)
        verts = tri[sel[t]]
        z = np.einsum("ni,ni->n", L, p[verts, 2])
        pix = cy[t, k] * W + cx[t, k]
        order = np.lexsort((-z, pix))                  # per pixel, the nearest (largest z) first
        pix, z, L, verts = pix[order], z[order], L[order], verts[order]
        first = np.ones(len(pix), bool)
        first[1:] = pix[1:] != pix[:-1]
        pix, z, L, verts = pix[first], z[first], L[first], verts[first]
        nearer = z > depth[pix]
        pix, L, verts = pix[nearer], L[nearer], verts[nearer]
        depth[pix] = z[nearer]
        image[pix] = np.einsum("ni,nij->nj", L, col[verts])
    image = image.reshape(H, W, 3).reshape(h, supersample, w, supersample, 3).mean(axis=(1, 3))
    return (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)


def png_bytes(rgb) -> bytes:
    """PNG file contents of an ``(h, w, 3) uint8`` image."""
    rgb = np.ascontiguousarray(rgb, np.uint8)
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))


def line_charts_svg(panels, width=960, height=300) -> str:
    """SVG with one line chart per panel: ``{"title", "xlabel", "ylabel", "series": [(label, xs, ys)]}``."""
    n = len(panels)
    pw = width / n
    colours = ("#2a6f97", "#c8553d", "#588157")
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="sans-serif" '
           f'font-size="12"><rect width="100%" height="100%" fill="white"/>']
    for i, panel in enumerate(panels):
        left, top, pwid, phei = i * pw + 60, 30, pw - 85, height - 80
        xs_all = np.concatenate([np.asarray(s[1], float) for s in panel["series"]])
        ys_all = np.concatenate([np.asarray(s[2], float) for s in panel["series"]])
        x_lo, x_hi = float(xs_all.min()), float(xs_all.max())
        y_lo = min(0.0, float(ys_all.min()))
        y_hi = float(ys_all.max()) * 1.05 or 1.0
        x_hi = x_hi if x_hi > x_lo else x_lo + 1

        def X(x):
            return left + (x - x_lo) / (x_hi - x_lo) * pwid

        def Y(y):
            return top + phei - (y - y_lo) / (y_hi - y_lo) * phei

        out.append(f'<text x="{left + pwid / 2:.1f}" y="18" text-anchor="middle" font-weight="bold">'
                   f'{escape(panel["title"])}</text>')
        out.append(f'<rect x="{left}" y="{top}" width="{pwid:.1f}" height="{phei}" fill="none" stroke="#888"/>')
        for t in np.linspace(y_lo, y_hi, 5):
            out.append(f'<line x1="{left - 4}" x2="{left}" y1="{Y(t):.1f}" y2="{Y(t):.1f}" stroke="#888"/>'
                       f'<text x="{left - 6}" y="{Y(t) + 4:.1f}" text-anchor="end">{t:.3g}</text>')
        for t in np.linspace(x_lo, x_hi, 6):
            out.append(f'<line x1="{X(t):.1f}" x2="{X(t):.1f}" y1="{top + phei}" y2="{top + phei + 4}" stroke="#888"/>'
                       f'<text x="{X(t):.1f}" y="{top + phei + 16}" text-anchor="middle">{t:.3g}</text>')
        out.append(f'<text x="{left + pwid / 2:.1f}" y="{height - 22}" text-anchor="middle">'
                   f'{escape(panel["xlabel"])}</text>')
        out.append(f'<text transform="translate({left - 45},{top + phei / 2:.1f}) rotate(-90)" '
                   f'text-anchor="middle">{escape(panel["ylabel"])}</text>')
        for j, (label, xs, ys) in enumerate(panel["series"]):
            pts = " ".join(f"{X(x):.1f},{Y(y):.1f}" for x, y in zip(xs, ys))
            c = colours[j % len(colours)]
            out.append(f'<polyline points="{pts}" fill="none" stroke="{c}" stroke-width="2"/>')
            out.append(f'<text x="{left + pwid - 4}" y="{top + 14 + 14 * j}" text-anchor="end" fill="{c}">'
                       f'{escape(label)}</text>')
    out.append("</svg>")
    return "\n".join(out)


def labelled_image_svg(png, size, labels, colour_bar=None) -> str:
    """SVG embedding a PNG (``size (w, h)``) with text ``labels [(x, y, text)]`` and an optional colour bar
    ``(x, y, length, label, vmax)`` drawn from :data:`COLOUR_MAP`."""
    w, h = size
    data = base64.b64encode(png).decode("ascii")
    out = [f'<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{w}" '
           f'height="{h + 100}" font-family="sans-serif" font-size="13">'
           '<rect width="100%" height="100%" fill="white"/>',
           f'<image x="0" y="30" width="{w}" height="{h}" xlink:href="data:image/png;base64,{data}"/>']
    for x, y, text in labels:
        out.append(f'<text x="{x:.1f}" y="{y:.1f}" text-anchor="middle">{escape(text)}</text>')
    if colour_bar is not None:
        x, y, length, label, vmax = colour_bar
        rgb = [",".join(str(int(c)) for c in 255 * row) for row in COLOUR_MAP]
        stops = "".join(f'<stop offset="{k / (len(rgb) - 1):.2f}" stop-color="rgb({c})"/>' for k, c in enumerate(rgb))
        out.append(f'<defs><linearGradient id="cm">{stops}</linearGradient></defs>'
                   f'<rect x="{x}" y="{y}" width="{length}" height="12" fill="url(#cm)"/>'
                   f'<text x="{x}" y="{y + 28}">0</text><text x="{x + length}" y="{y + 28}" text-anchor="end">'
                   f'{vmax:.3g}</text>'
                   f'<text x="{x + length / 2}" y="{y + 28}" text-anchor="middle">{escape(label)}</text>')
    out.append("</svg>")
    return "\n".join(out)


def contact_sheet(images, columns=None, gap=8, background=255) -> np.ndarray:
    """One picture of several ``(h, w, 3|4) uint8`` pictures in a grid (alpha composited on white)."""
    from .rig import sheet_layout

    imgs = []
    for im in images:
        im = np.asarray(im)
        if im.shape[2] == 4:
            a = im[:, :, 3:4].astype(float) / 255.0
            im = (im[:, :, :3] * a + background * (1 - a)).astype(np.uint8)
        imgs.append(im)
    h = max(i.shape[0] for i in imgs)
    w = max(i.shape[1] for i in imgs)
    cols, rows = sheet_layout(len(imgs), columns)
    sheet = np.full((rows * h + (rows + 1) * gap, cols * w + (cols + 1) * gap, 3), background, np.uint8)
    for k, im in enumerate(imgs):
        r, c = divmod(k, cols)
        y, x = gap + r * (h + gap), gap + c * (w + gap)
        sheet[y:y + im.shape[0], x:x + im.shape[1]] = im
    return sheet
