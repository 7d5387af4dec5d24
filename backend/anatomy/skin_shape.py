"""The skin of the reference hand as an implicit surface: soft-tissue primitives around the skeleton,
blended with smooth minima so the result reads as one organic surface (webs between the fingers, pads,
thenar and hypothenar eminences, knuckles, nail plates, the ulnar head, olecranon and cubital fossa).

All sizes are in millimetres and are modelling choices (source "design"), placed on the rest skeleton of
:mod:`.layout`; tests check the result against the published proportions in :mod:`.tables`.

Posed. ``SkinShape(TissuePose.of(skel, state))`` is the same surface with its primitives carried by the bones
of a pose (the target of the pose-space correctives, :mod:`..correctives`): a primitive carried by bone b is
evaluated at the query point mapped back through b's rest-to-posed map, so it moves rigidly with b. Which bone
carries what (:class:`TissuePose` has the maps):

- a digit's phalanx capsules, pads and nail: their phalanx (the thumb's first segment: the first metacarpal);
  its knuckles and flexion creases, which sit on a joint: half the joint's turn (the rotation halfway from the
  parent's to the child's), about the joint centre, so that they stay symmetric between the two segments;
- the palm: each metacarpal's capsule and head (the MCP knuckle) its metacarpal, the thenar eminence the first
  metacarpal, the hypothenar eminence the fifth, the palm core and distal palmar pad the third (the hand's
  root), the carpus half the wrist's turn (halfway from the radius to the third metacarpal);
- the forearm: the twist of skinning's eq. 6 (each section turned about the pronation axis by the share ``t``
  of the pronation that the skin there gets, :func:`..skinning.twist_parameter`), after the radius' map, so
  that wrist motion, pronation and the skin's own twist agree; above the elbow the upper-arm stub is a
  second copy of the profile carried by the humerus, cut at the elbow and joined by a plain minimum (a crease
  on the flexed side), without the ulna's olecranon, which stays with the forearm.

The rest evaluation (no pose) is the original one operation for operation, so the reference skin does not
change; a pose of zero angles reproduces it near the surface (tested).
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

from .. import naming
from ..errors import SkeletonError
from ..rotations import matrix_to_rotvec, rotvec_to_matrix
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


# the elbow's cut (posed only): the forearm's copy of the profile reaches this far above the elbow centre (past
# the olecranon's reach, about 282 mm, by more than the cut's blend) and the upper arm's this far below it, mm; design
ELBOW_CUT_ABOVE_MM = 36.0
ELBOW_CUT_BELOW_MM = 10.0
ELBOW_CUT_BLEND_MM = 4.0


class TissuePose:
    """The maps that carry :class:`SkinShape`'s primitives into a pose (module docstring: which bone carries
    what). Built by :meth:`of` from a skeleton and a :class:`~..kinematics.PoseState` of its rest proportions
    (rigid bone maps: every ``linear`` a rotation); every method takes posed points ``p (n, 3)`` and returns
    the rest points ``(n, 3)`` the primitive is evaluated at."""

    def __init__(self, skel, state):
        self.skel = skel
        self.rotations = np.asarray(state.linear, float)
        if np.abs(self.rotations @ np.transpose(self.rotations, (0, 2, 1)) - np.eye(3)).max() > 1e-9:
            raise SkeletonError("a tissue pose needs the rest proportions (rigid bone maps): scale the skin "
                                "after posing it")
        self.offsets = np.asarray(state.offsets, float)
        self.heads = np.asarray(state.heads, float)
        self._joints = {}
        u = skel.bone(naming.ULNA)
        r = skel.bone(naming.RADIUS)
        rel = matrix_to_rotvec(self.rotations[r].T @ self.rotations[u])   # pronation, about the ulna's axis
        self._pronation = rel
        self._pivot = skel.heads[u]

    @classmethod
    def of(cls, skel, state) -> "TissuePose":
        return cls(skel, state)

    def to_rest(self, bone: str, p):
        """Rest points of posed points ``p`` for a primitive carried rigidly by ``bone``."""
        b = self.skel.bone(bone)
        return (p - self.offsets[b]) @ self.rotations[b]

    def to_posed(self, bone: str, x):
        """Posed points of rest points ``x`` carried by ``bone``."""
        b = self.skel.bone(bone)
        return np.asarray(x, float) @ self.rotations[b].T + self.offsets[b]

    def _joint(self, bone: str, parent: str | None):
        key = (bone, parent)
        if key not in self._joints:
            b = self.skel.bone(bone)
            pb = self.skel.parents[b] if parent is None else self.skel.bone(parent)
            Rp = self.rotations[pb]
            half = Rp @ rotvec_to_matrix(0.5 * matrix_to_rotvec(Rp.T @ self.rotations[b]))
            self._joints[key] = (half, self.heads[b], self.skel.heads[b])
        return self._joints[key]

    def joint_to_rest(self, bone: str, p, parent: str | None = None):
        """Rest points for a primitive on the joint at ``bone``'s head: turned by half the joint's rotation
        (halfway from ``parent``'s, by default ``bone``'s parent in the tree, to ``bone``'s) about the joint
        centre."""
        half, head, rest_head = self._joint(bone, parent)
        return (p - head) @ half + rest_head

    def arm_to_rest(self, p):
        """Rest points of the forearm's tissue: the radius' map, then the pronation turned back by each rest
        point's twist share ``t`` (the twist of :mod:`..skinning`, eq. 6, which leaves ``t`` unchanged)."""
        from ..skinning import twist_parameter

        x = self.to_rest(naming.RADIUS, p)
        angle = float(np.linalg.norm(self._pronation))
        if angle < 1e-15:
            return x
        axis = self._pronation / angle
        phi = -twist_parameter(self.skel, x) * angle
        w = x - self._pivot
        c, s = np.cos(phi)[:, None], np.sin(phi)[:, None]
        along = (w @ axis)[:, None] * axis
        return self._pivot + c * w + s * np.cross(axis, w) + (1.0 - c) * along


class SkinShape:
    """Callable signed distance (mm, negative inside) of the reference skin, right hand; with a
    :class:`TissuePose`, of the skin posed by carrying its primitives (module docstring)."""

    def __init__(self, pose: TissuePose | None = None):
        self.arm = PchipInterpolator(ARM_PROFILE[:, 0], ARM_PROFILE[:, 1:], axis=0, extrapolate=True)
        self.digits = {d: layout.digit_joints(d) for d in naming.DIGITS}
        self.pose = pose

    # -- where a primitive is evaluated -----------------------------------------------------------------
    def _at(self, bone, p):
        """``p`` itself at rest, else the rest points of ``p`` for a primitive carried by ``bone``."""
        return p if self.pose is None else self.pose.to_rest(bone, p)

    def _at_joint(self, bone, p, parent=None):
        """As :meth:`_at` for a primitive on the joint at ``bone``'s head (:meth:`TissuePose.joint_to_rest`)."""
        return p if self.pose is None else self.pose.joint_to_rest(bone, p, parent)

    # -- parts ------------------------------------------------------------------------------------------
    def forearm(self, p, olecranon=True):
        """The forearm and upper-arm stub at rest points ``p``; ``olecranon`` False leaves out the ulna's
        olecranon (the upper arm's copy in a pose)."""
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
        if olecranon:
            d = smin(d, sd_ellipsoid(p, (-33.0, 266.0, -7.0), eye, (7.0, 10.0, 11.0)), 6.0)   # olecranon
        d = smin(d, sd_ellipsoid(p, (-6.0, 13.0, -26.0), eye, (6.0, 7.0, 5.0)), 4.0)      # ulnar head
        d = smin(d, sd_ellipsoid(p, (0.0, 9.0, 27.0), eye, (7.0, 8.0, 4.0)), 5.0)          # radial styloid
        pit = sd_ellipsoid(p, (35.5, 262.0, 4.0), eye, (5.0, 14.0, 17.0))                  # cubital fossa
        return smax(d, -pit, 5.0)

    def _elbow_y(self):
        return self.pose.skel.heads[self.pose.skel.bone(naming.HUMERUS)][1]

    def lower_arm(self, p):
        """The forearm's copy of the profile at posed points ``p`` (:meth:`TissuePose.arm_to_rest`), cut
        :data:`ELBOW_CUT_ABOVE_MM` above the elbow centre."""
        q = self.pose.arm_to_rest(p)
        return smax(self.forearm(q), q[:, 1] - (self._elbow_y() + ELBOW_CUT_ABOVE_MM), ELBOW_CUT_BLEND_MM)

    def upper_arm(self, p):
        """The upper arm's copy of the profile at posed points ``p`` (carried by the humerus, without the
        olecranon), cut :data:`ELBOW_CUT_BELOW_MM` below the elbow centre. Joined to :meth:`lower_arm` by a
        minimum: with the elbow straight both copies agree in the overlap, so near the surface the pair is
        :meth:`forearm` exactly."""
        q = self.pose.to_rest(naming.HUMERUS, p)
        return smax(self.forearm(q, olecranon=False), (self._elbow_y() - ELBOW_CUT_BELOW_MM) - q[:, 1],
                    ELBOW_CUT_BLEND_MM)

    def palm(self, p):
        eye = np.eye(3)
        parts = []
        for d in (2, 3, 4, 5):
            cmc, mcp = self.digits[d][0], self.digits[d][1]
            shift = np.array([2.5, 0.0, 0.0])
            q = self._at(naming.metacarpal(d), p)
            parts.append(sd_tapered_capsule(q, cmc + shift, mcp + shift, 10.0, 10.5))
            parts.append(sd_ellipsoid(q, mcp + np.array([-6.5, 1.0, 0.0]), eye, (4.5, 6.5, 6.0)))  # knuckle
        # palm core, thinner dorsally so the metacarpals show through
        q = self._at(naming.HAND_ROOT, p)
        core = sd_ellipsoid(q, (4.5, -52.0, 2.0), eye, (11.0, 40.0, 34.0))
        parts.append(core)
        parts.append(sd_ellipsoid(q, (10.5, -79.0, 1.5), eye, (6.5, 9.0, 31.0)))    # distal palmar pad
        q = self._at(naming.metacarpal(5), p)
        parts.append(sd_ellipsoid(q, (9.5, -48.0, -25.0), eye, (9.0, 28.0, 10.5)))  # hypothenar eminence
        q = self._at_joint(naming.HAND_ROOT, p, naming.RADIUS)
        parts.append(sd_ellipsoid(q, (1.5, -8.0, 0.5), eye, (17.0, 20.0, 28.0)))     # carpus
        m1 = self.digits[1]
        f = frame_from(m1[0] - m1[1], layout.THUMB_VOLAR)
        thenar_c = m1[0] + 0.45 * (m1[1] - m1[0]) + 5.0 * f[0] - 3.0 * f[2]
        parts.append(sd_ellipsoid(self._at(naming.metacarpal(1), p), thenar_c, f, (11.0, 23.0, 13.0)))  # thenar
        d = parts[0]
        for part in parts[1:]:
            d = smin(d, part, 9.0)
        return d

    @staticmethod
    def segment_bones(d):
        """The bones that carry digit ``d``'s three segments (the thumb's first is its metacarpal)."""
        return (naming.metacarpal(1),) + naming.phalanges(1) if d == 1 else naming.phalanges(d)

    def digit_parts(self, p, d):
        """Digit ``d`` from its MCP (thumb: CMC) outward, in pieces: ``caps`` (three arrays, segment k's
        phalanx capsule with its pad, knuckle and nail) and ``creases`` (two, the flexion creases carved at the
        joints between segments); :meth:`digit_union` blends them into the digit."""
        joints = self.digits[d]
        if d == 1:
            radii = THUMB_RADII
            seg = [(joints[0], joints[1]), (joints[1], joints[2]), (joints[2], joints[3])]
            hint = layout.THUMB_VOLAR
        else:
            radii = FINGER_RADII[d]
            seg = [(joints[1], joints[2]), (joints[2], joints[3]), (joints[3], joints[4])]
            hint = np.array([1.0, 0.0, 0.0])
        bones = self.segment_bones(d)
        tip_dir = layout.unit(seg[-1][1] - seg[-1][0])
        seg[-1] = (seg[-1][0], seg[-1][1] - radii[3] * tip_dir)
        caps, creases = [], []
        for k, (a, b) in enumerate(seg):
            frame = frame_from(a - b, hint)
            x = frame[0]
            pk = self._at(bones[k], p)
            pj = self._at_joint(bones[k], p) if (k > 0 or d == 1) else None
            q = _flattened(pk, a, x, DORSO_VOLAR_FLATTENING)
            r0, r1 = radii[k], radii[k + 1]
            cap = sd_tapered_capsule(q, a, b, r0, r1) * DORSO_VOLAR_FLATTENING
            length = np.linalg.norm(b - a)
            rm = 0.5 * (r0 + r1)
            last = k == len(seg) - 1
            frac = 0.55 if last else 0.5
            pad_c = a + frac * (b - a) + x * (0.3 * rm)
            pad = sd_ellipsoid(pk, pad_c, frame, (0.62 * rm, (0.42 if last else 0.36) * length, 0.82 * rm))
            cap = smin(cap, pad, 3.0)
            if k > 0 or d == 1:
                knuckle = sd_ellipsoid(pj, a - x * (0.62 * r0) - frame[1] * 0.5, frame,
                                       (0.42 * r0, 3.5, 0.55 * r0))
                cap = smin(cap, knuckle, 2.5)
            if last:
                # nail plate: a thin shell over the distal dorsum with a crisp edge
                c = a + 0.6 * (seg[-1][1] + radii[3] * tip_dir - a) - x * (0.82 * rm - 0.2)
                nail = sd_ellipsoid(pk, c, frame, (0.9, 0.33 * (length + radii[3]), 0.6 * rm))
                cap = smin(cap, nail - 0.0, 0.7)
            caps.append(cap)
            if k > 0:
                creases.append(sd_ellipsoid(pj, a + x * (0.93 * r0 * DORSO_VOLAR_FLATTENING), frame,
                                            (1.3, 1.6, 0.8 * r0)))
        return caps, creases

    @staticmethod
    def digit_union(caps, creases):
        """The digit of :meth:`digit_parts`' pieces: each segment blended onto the ones before it, then the
        crease at its proximal joint carved."""
        dist = caps[0]
        for k in range(1, len(caps)):
            dist = smin(dist, caps[k], 2.0)
            dist = smax(dist, -creases[k - 1], 1.2)
        return dist

    def digit(self, p, d):
        """One digit from its MCP (thumb: CMC) outward: phalanx capsules, pads, knuckles, creases, nail."""
        return self.digit_union(*self.digit_parts(p, d))

    # -- whole skin -------------------------------------------------------------------------------------
    CULL_MARGIN = 26.0  # beyond every blend width, so culled parts never move the surface (tested)
    # posed, parts come closer to one another than at rest, where the fields' underestimate of the distance
    # (a flattened capsule's by up to 12 %) can bring a part 26 mm off its box within a blend of another's
    # surface; 40 mm makes culling exact on the tests' combined pose (fist, wrist, pronation, elbow)
    CULL_MARGIN_POSED = 40.0

    def _part_boxes(self):
        return self._rest_part_boxes() if self.pose is None else self._posed_part_boxes()

    def _rest_part_boxes(self):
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

    def _posed_part_boxes(self):
        """The rest boxes carried into the pose: a digit's from its posed joints; the palm's and the forearm's
        as the box around their rest box's corners moved by every map that carries a primitive of theirs (the
        forearm's twist: any turn about the pronation axis, bounded by a cylinder around it)."""
        pose = self.pose
        rest = {key: (lo, hi) for key, lo, hi in self._rest_part_boxes()}
        boxes = []
        for d in naming.DIGITS:
            bones = self.segment_bones(d)
            j = self.digits[d][(0 if d == 1 else 1):]
            pts = np.array([pose.to_posed(b, x) for b, x in zip(bones + (bones[-1],), j)])
            r = (THUMB_RADII if d == 1 else FINGER_RADII[d])[0] + 2.0
            boxes.append((("digit", d), pts.min(0) - r, pts.max(0) + r))

        def corners(lo, hi):
            return np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                             for i in (0, 1) for j in (0, 1) for k in (0, 1)])

        c = corners(*rest[("palm", 0)])
        pts = [pose.to_posed(naming.metacarpal(d), c) for d in naming.DIGITS]
        half, head, rest_head = pose._joint(naming.HAND_ROOT, naming.RADIUS)
        pts.append((c - rest_head) @ half.T + head)
        pts = np.concatenate(pts)
        boxes.append((("palm", 0), pts.min(0), pts.max(0)))
        lo, hi = rest[("forearm", 0)]
        c = corners(lo, hi)
        axis = layout.unit(pose.skel.tails[pose.skel.bone(naming.ULNA)] - pose._pivot)
        w = c - pose._pivot
        s = w @ axis
        reach = np.linalg.norm(w - s[:, None] * axis, axis=1).max()
        ends = pose._pivot + np.outer([s.min(), s.max()], axis)
        cyl = np.concatenate([ends - reach, ends + reach])
        pts = pose.to_posed(naming.RADIUS, corners(cyl.min(0), cyl.max(0)))
        boxes.append((("forearm", 0), pts.min(0), pts.max(0)))
        pts = pose.to_posed(naming.HUMERUS, c)
        boxes.append((("upper_arm", 0), pts.min(0), pts.max(0)))
        return boxes

    def _evaluate(self, key, p) -> dict:
        """The pieces of part ``key`` at ``p``: a digit's segments ``("digit", d, k)`` and creases
        ``("crease", d, k)`` (k = 1, 2: at the proximal joint of segment k), else the part itself."""
        kind, d = key
        if kind == "digit":
            caps, creases = self.digit_parts(p, d)
            return {**{("digit", d, k): c for k, c in enumerate(caps)},
                    **{("crease", d, k + 1): c for k, c in enumerate(creases)}}
        if kind == "palm":
            return {key: self.palm(p)}
        if kind == "upper_arm":
            return {key: self.upper_arm(p)}
        return {key: self.forearm(p) if self.pose is None else self.lower_arm(p)}

    def parts(self, p):
        """Distance of each piece of each part at ``p`` (:meth:`_evaluate`): evaluated inside the part's box
        grown by CULL_MARGIN (posed: CULL_MARGIN_POSED), else a lower bound (the distance to that grown box
        plus the margin), which no blend can reach."""
        if not hasattr(self, "_boxes"):
            self._boxes = self._part_boxes()
        margin = self.CULL_MARGIN if self.pose is None else self.CULL_MARGIN_POSED
        out = {}
        for key, lo, hi in self._boxes:
            lo_m, hi_m = lo - margin, hi + margin
            outside = np.linalg.norm(np.maximum(np.maximum(lo_m - p, p - hi_m), 0.0), axis=1)
            inside = outside == 0.0
            bound = outside + margin
            if inside.any():
                for piece, val in self._evaluate(key, p[inside]).items():
                    full = bound.copy() if piece in (key, key + (0,)) else np.full_like(bound, self.ABSENT)
                    full[inside] = val
                    out[piece] = full
            else:
                for piece in self._pieces_of(key):
                    out[piece] = bound.copy() if piece in (key, key + (0,)) else np.full_like(bound, self.ABSENT)
        return out

    @staticmethod
    def _pieces_of(key):
        """The pieces of part ``key`` (:meth:`_evaluate`); where the part is culled its first piece carries the
        bound and the others are :data:`ABSENT`, so that the part's blend is the bound itself."""
        kind, d = key
        if kind == "digit":
            return [("digit", d, k) for k in range(3)] + [("crease", d, k) for k in (1, 2)]
        return [key]

    # a part left out of :meth:`combine` gets this value: beyond every blend width of every other part
    ABSENT = 1e9

    @classmethod
    def combine(cls, part: dict, without=()):
        """The skin's distance from the distances of its pieces (:meth:`parts`): each digit's segments and
        creases (:meth:`digit_union`), the fingers blended with each other, then with the palm, the thumb and
        the forearm (with a pose, the forearm's and the upper arm's copies joined by a minimum first);
        ``without`` pieces' keys to leave out (the other pieces' union, which the correctives' contact rule
        needs)."""
        if without:
            part = {**part, **{key: np.full_like(part[key], cls.ABSENT) for key in without}}
        digit = {d: cls.digit_union([part[("digit", d, k)] for k in range(3)],
                                    [part[("crease", d, k)] for k in (1, 2)]) for d in naming.DIGITS}
        fingers = digit[2]
        for d in (3, 4, 5):
            fingers = smin(fingers, digit[d], 1.5)
        hand = smin(part[("palm", 0)], fingers, 8.0)
        hand = smin(hand, digit[1], 11.0)
        arm = part[("forearm", 0)]
        if ("upper_arm", 0) in part:
            arm = np.minimum(arm, part[("upper_arm", 0)])
        return smin(arm, hand, 12.0)

    def __call__(self, p):
        return self.combine(self.parts(np.asarray(p, float)))

    bounds = (np.array([-50.0, -200.0, -55.0]), np.array([70.0, 340.0, 85.0]))
