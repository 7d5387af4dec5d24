"""The skin of the reference hand as an implicit surface: soft-tissue primitives around the skeleton,
blended with smooth minima so the result reads as one organic surface (webs between the fingers, pads,
thenar and hypothenar eminences, knuckles, nail plates, the ulnar head, olecranon and cubital fossa).

All sizes are in millimetres and are modelling choices (source "design"), placed on the rest skeleton of
:mod:`.layout`; tests check the result against the published proportions in :mod:`.tables`.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from .. import naming
from ..geometry import sd_ellipsoid, sd_tapered_capsule, smax, smin
from . import layout
from .skeleton import frame_from

# digit -> skin radius at the MCP, PIP, DIP joint and of the fingertip sphere
FINGER_RADII = {2: (9.9, 8.9, 7.7, 6.6), 3: (10.1, 9.1, 7.9, 6.8), 4: (9.5, 8.6, 7.5, 6.5), 5: (8.7, 7.8, 6.8, 5.9)}
THUMB_RADII = (12.0, 10.4, 9.4, 8.3)   # CMC, MCP, IP, tip sphere
DORSO_VOLAR_FLATTENING = 0.88          # finger cross-sections are wider than deep

# forearm profile: y (mm, wrist = 0, elbow = 255), half-thickness (x), half-width (z), centre x, centre z
ARM_PROFILE = np.array([
    # y     ax    az    cx    cz
    [-22.0, 17.5, 28.0, 1.5, 0.0],
    [-4.0, 18.5, 28.5, 1.0, 0.0],
    [14.0, 19.5, 29.5, 0.0, -0.5],
    [60.0, 22.5, 32.0, -1.0, -1.0],
    [120.0, 29.5, 38.0, -1.0, -1.0],
    [175.0, 35.0, 41.0, 0.0, 0.0],
    [230.0, 35.0, 41.0, -1.0, 0.0],
    [262.0, 34.5, 41.0, -3.0, 0.0],
    [300.0, 38.0, 40.0, -2.0, 0.0],
    [330.0, 39.0, 40.0, -2.0, 0.0],
])
ARM_TOP = 326.0


def _flattened(p, origin, x_axis, factor):
    """Points with their component along ``x_axis`` (through ``origin``) stretched by 1/factor."""
    off = (p - origin) @ x_axis
    return p + ((1.0 / factor) - 1.0) * off[:, None] * x_axis


class SkinShape:
    """Callable signed distance (mm, negative inside) of the reference skin, right hand."""

    def __init__(self):
        self.arm = PchipInterpolator(ARM_PROFILE[:, 0], ARM_PROFILE[:, 1:], axis=0, extrapolate=True)
        self.digits = {d: layout.digit_joints(d) for d in naming.DIGITS}

    # -- parts ------------------------------------------------------------------------------------------
    def forearm(self, p):
        prof = self.arm(np.clip(p[:, 1], ARM_PROFILE[0, 0], ARM_PROFILE[-1, 0]))
        ax, az, cx, cz = prof.T
        q = np.column_stack([p[:, 0] - cx, p[:, 2] - cz])
        semi = np.column_stack([ax, az])
        k0 = np.linalg.norm(q / semi, axis=1)
        k1 = np.linalg.norm(q / semi ** 2, axis=1)
        d = k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)
        d = smax(d, p[:, 1] - ARM_TOP, 8.0)              # rounded end of the upper-arm stub
        d = smax(d, ARM_PROFILE[0, 0] + 4.0 - p[:, 1], 6.0)
        eye = np.eye(3)
        d = smin(d, sd_ellipsoid(p, (-33.0, 266.0, -7.0), eye, (7.0, 10.0, 11.0)), 6.0)   # olecranon
        d = smin(d, sd_ellipsoid(p, (-6.0, 13.0, -26.0), eye, (6.0, 7.0, 5.0)), 4.0)      # ulnar head
        d = smin(d, sd_ellipsoid(p, (0.0, 9.0, 27.0), eye, (7.0, 8.0, 4.0)), 5.0)          # radial styloid
        pit = sd_ellipsoid(p, (35.5, 262.0, 4.0), eye, (5.0, 14.0, 17.0))                  # cubital fossa
        return smax(d, -pit, 5.0)

    def palm(self, p):
        eye = np.eye(3)
        parts = []
        for d in (2, 3, 4, 5):
            cmc, mcp = self.digits[d][0], self.digits[d][1]
            shift = np.array([2.5, 0.0, 0.0])
            parts.append(sd_tapered_capsule(p, cmc + shift, mcp + shift, 10.0, 10.5))
            parts.append(sd_ellipsoid(p, mcp + np.array([-6.5, 1.0, 0.0]), eye, (4.5, 6.5, 6.0)))  # knuckle
        # palm core, thinner dorsally so the metacarpals show through
        core = sd_ellipsoid(p, (4.5, -52.0, 2.0), eye, (11.0, 40.0, 34.0))
        parts.append(core)
        parts.append(sd_ellipsoid(p, (10.5, -79.0, 1.5), eye, (6.5, 9.0, 31.0)))    # distal palmar pad
        parts.append(sd_ellipsoid(p, (9.5, -48.0, -25.0), eye, (9.0, 28.0, 10.5)))  # hypothenar eminence
        parts.append(sd_ellipsoid(p, (1.5, -8.0, 0.5), eye, (17.0, 20.0, 28.0)))     # carpus
        m1 = self.digits[1]
        f = frame_from(m1[0] - m1[1], layout.THUMB_VOLAR)
        thenar_c = m1[0] + 0.45 * (m1[1] - m1[0]) + 5.0 * f[0] - 3.0 * f[2]
        parts.append(sd_ellipsoid(p, thenar_c, f, (11.0, 23.0, 13.0)))             # thenar eminence
        d = parts[0]
        for part in parts[1:]:
            d = smin(d, part, 9.0)
        return d

    def digit(self, p, d):
        """One digit from its MCP (thumb: CMC) outward: phalanx capsules, pads, knuckles, creases, nail."""
        joints = self.digits[d]
        if d == 1:
            radii = THUMB_RADII
            seg = [(joints[0], joints[1]), (joints[1], joints[2]), (joints[2], joints[3])]
            hint = layout.THUMB_VOLAR
        else:
            radii = FINGER_RADII[d]
            seg = [(joints[1], joints[2]), (joints[2], joints[3]), (joints[3], joints[4])]
            hint = np.array([1.0, 0.0, 0.0])
        tip_dir = layout.unit(seg[-1][1] - seg[-1][0])
        seg[-1] = (seg[-1][0], seg[-1][1] - radii[3] * tip_dir)
        dist = None
        for k, (a, b) in enumerate(seg):
            frame = frame_from(a - b, hint)
            x = frame[0]
            q = _flattened(p, a, x, DORSO_VOLAR_FLATTENING)
            r0, r1 = radii[k], radii[k + 1]
            cap = sd_tapered_capsule(q, a, b, r0, r1) * DORSO_VOLAR_FLATTENING
            length = np.linalg.norm(b - a)
            rm = 0.5 * (r0 + r1)
            last = k == len(seg) - 1
            frac = 0.55 if last else 0.5
            pad_c = a + frac * (b - a) + x * (0.3 * rm)
            pad = sd_ellipsoid(p, pad_c, frame, (0.62 * rm, (0.42 if last else 0.36) * length, 0.82 * rm))
            cap = smin(cap, pad, 3.0)
            if k > 0 or d == 1:
                knuckle = sd_ellipsoid(p, a - x * (0.62 * r0) - frame[1] * 0.5, frame,
                                       (0.42 * r0, 3.5, 0.55 * r0))
                cap = smin(cap, knuckle, 2.5)
            if last:
                # nail plate: a thin shell over the distal dorsum with a crisp edge
                c = a + 0.6 * (seg[-1][1] + radii[3] * tip_dir - a) - x * (0.82 * rm - 0.2)
                nail = sd_ellipsoid(p, c, frame, (0.9, 0.33 * (length + radii[3]), 0.6 * rm))
                cap = smin(cap, nail - 0.0, 0.7)
            dist = cap if dist is None else smin(dist, cap, 2.0)
            if k > 0:
                crease = sd_ellipsoid(p, a + x * (0.93 * r0 * DORSO_VOLAR_FLATTENING), frame,
                                      (1.3, 1.6, 0.8 * r0))
                dist = smax(dist, -crease, 1.2)
        return dist

    # -- whole skin -------------------------------------------------------------------------------------
    CULL_MARGIN = 26.0  # beyond every blend width, so culled parts never move the surface (tested)

    def _part_boxes(self):
        boxes = []
        for d in naming.DIGITS:
            j = np.array(self.digits[d][(0 if d == 1 else 1):])
            r = (THUMB_RADII if d == 1 else FINGER_RADII[d])[0] + 2.0
            boxes.append((("digit", d), j.min(0) - r, j.max(0) + r))
        mc = np.array([self.digits[d][k] for d in (1, 2, 3, 4, 5) for k in (0, 1)])
        boxes.append((("palm", 0), np.minimum(mc.min(0) - 14.0, [-20, -35, -32]),
                      np.maximum(mc.max(0) + 14.0, [24, 14, 32])))
        lo = np.array([-ARM_PROFILE[:, 1].max() - 10, ARM_PROFILE[0, 0], -ARM_PROFILE[:, 2].max() - 10])
        hi = np.array([ARM_PROFILE[:, 1].max() + 10, ARM_TOP + 2.0, ARM_PROFILE[:, 2].max() + 10])
        boxes.append((("forearm", 0), lo, hi))
        return boxes

    def _evaluate(self, key, p):
        kind, d = key
        if kind == "digit":
            return self.digit(p, d)
        return self.palm(p) if kind == "palm" else self.forearm(p)

    def parts(self, p):
        """Distance of each part at ``p``: evaluated inside the part's box grown by CULL_MARGIN, else a
        lower bound (the distance to that grown box plus the margin), which no blend can reach."""
        if not hasattr(self, "_boxes"):
            self._boxes = self._part_boxes()
        out = {}
        for key, lo, hi in self._boxes:
            lo_m, hi_m = lo - self.CULL_MARGIN, hi + self.CULL_MARGIN
            outside = np.linalg.norm(np.maximum(np.maximum(lo_m - p, p - hi_m), 0.0), axis=1)
            inside = outside == 0.0
            val = outside + self.CULL_MARGIN
            if inside.any():
                val[inside] = self._evaluate(key, p[inside])
            out[key] = val
        return out

    def __call__(self, p):
        p = np.asarray(p, float)
        part = self.parts(p)
        fingers = part[("digit", 2)]
        for d in (3, 4, 5):
            fingers = smin(fingers, part[("digit", d)], 1.5)
        hand = smin(part[("palm", 0)], fingers, 8.0)
        hand = smin(hand, part[("digit", 1)], 11.0)
        return smin(part[("forearm", 0)], hand, 12.0)

    bounds = (np.array([-50.0, -200.0, -55.0]), np.array([70.0, 340.0, 85.0]))
