"""The finger controls of a rig as Blender driver expressions, so that an animator can key them.

A rig has twelve controls, each a plain number: a curl per digit (0 ... 1), a spread of the hand and one per
digit added to it (-1 ... 1, their sum clamped so), and a pinch (0 ... 1). What they do is :mod:`.controls`'
poses, on the rig's own skeleton:

- the curls and the spread pose the digits as :func:`.controls.finger_angles` does, except that all curls
  at 0 leave the rig at its rest (for a rig fitted to an artist's mesh with bent fingers, the mesh as it was
  modelled): a digit's angles are ``F(c, s) - (1 - c) F(0, 0)``, so curl 1 is still the anatomical full curl;
- the pinch blends every digit from there to the Pinch pose (:func:`.controls.pose_angles`), 1 = the pinch.

Every Euler channel of a digit bone (``rig.euler_from_angles``: one anatomical angle per channel, with a sign)
depends on its digit's curl ``c`` and spread, the hand's ``s`` plus the digit's own ``t`` (clamped to [-1, 1]),
so it is written as a polynomial in ``c`` with separate terms for the spread's two sides (the spread and the
close tables differ), fitted by least squares to the controls' own angles before the range clamp over a grid
(the presets' control values weighted so that they come out exact), clamped to the joint's range, and checked
there (``error_deg``). The pinch blend is linear. The expressions use only arithmetic, ``min`` and ``max``,
which Blender evaluates itself (a *simple expression*): the rig keeps working with the add-on disabled and
Python scripts blocked. Blender keeps 255 characters of an expression; a channel whose degree-4 polynomial
does not fit in them gets a lower degree.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, replace

import numpy as np

from . import cache, controls, io, naming, rig
from .anatomy import tables
from .skeleton import Skeleton

CURL_PROPS = {d: f"curl_{naming.DIGIT_NAMES[d]}" for d in naming.DIGITS}
SPREAD_PROP = "spread"
DIGIT_SPREAD_PROPS = {d: f"spread_{naming.DIGIT_NAMES[d]}" for d in naming.DIGITS}    # added to the spread
PINCH_PROP = "pinch"
CONTROL_RANGES = {**{p: (0.0, 1.0) for p in CURL_PROPS.values()}, SPREAD_PROP: (-1.0, 1.0),
                  **{p: (-1.0, 1.0) for p in DIGIT_SPREAD_PROPS.values()}, PINCH_PROP: (0.0, 1.0)}

# The presets as control values (the rest of the controls at 0).
PRESET_CONTROLS = {
    "rest": {},
    "fist": {CURL_PROPS[d]: 1.0 for d in naming.DIGITS},
    "point": {CURL_PROPS[d]: 1.0 for d in naming.DIGITS if d != 2},
    "pinch": {PINCH_PROP: 1.0},
    "spread": {SPREAD_PROP: 1.0},
}

DEGREE = 4                  # of the polynomial in the curl (4: within 0.4 deg of the controls on every channel)
DIGITS_KEPT = 5             # significant digits of a coefficient in the expression (1e-5 rad at most)
EXPRESSION_MAX = 255        # characters: Blender keeps no more of a driver's expression
PRESET_WEIGHT = 1e4         # the fit's weight at the grid's corners and middles (rest, fist, spread): held exactly
CURL_SAMPLES = 21           # the fitting grid: curls ...
SPREAD_SAMPLES = 11         # ... by spreads
CONSTANT_BELOW = 1e-7       # radians: a channel the controls move less gets no driver; a smaller coefficient is 0
CACHE_NAME = "control-drivers"   # :func:`fitted`'s entries in the disk cache (+ a key of skeleton and tuning)


def preset_controls(name: str) -> dict:
    """Every control's value for a preset (``controls.POSES``)."""
    if name not in PRESET_CONTROLS:
        raise ValueError(f"unknown pose {name!r}; choose one of {', '.join(PRESET_CONTROLS)}")
    return {p: PRESET_CONTROLS[name].get(p, 0.0) for p in CONTROL_RANGES}


def _digit_bones(d: int) -> list[str]:
    """The bones a digit's controls move: its metacarpal (not the third, whose DOFs are the wrist's, which no
    control moves) and its phalanges."""
    return ([naming.metacarpal(d)] if d != 3 else []) + list(naming.phalanges(d))


def _digit_dofs(skel: Skeleton) -> dict[int, np.ndarray]:
    """``{digit: its DOF indices}``: the DOFs of :func:`_digit_bones`."""
    return {d: np.concatenate([skel.dofs_of(skel.bone(b)) for b in _digit_bones(d)]).astype(int)
            for d in naming.DIGITS}


@dataclass(frozen=True)
class Tuning:
    """How a rig's presets are fitted to its own skin (:mod:`.preset_fit`; the defaults leave them as
    :mod:`.controls` makes them, which the built-in hands need): ``reach`` per digit 1-5, the share of the full
    curl that curl 1 reaches; ``thumb_lift_deg`` turns the thumb's CMC toward the palm at full curl (less
    palmar abduction; negative: more, away from the palm, over the fingers); ``pinch_index`` and
    ``pinch_thumb`` scale the Pinch's flexion of the index and of the thumb; ``thumb_across_deg`` the thumb's
    extra CMC flexion (opposition, across the palm) at full curl; ``pinch_lift_deg`` turns the thumb's CMC
    toward the palm in the Pinch (signed as ``thumb_lift_deg``), with its conjunct roll. A reach above 1 curls a
    finger past the designed full curl, to the ends of its MCP's and PIP's ranges (:data:`.controls.CURL_MAX`):
    short fingers on a long palm reach the palm so."""

    reach: tuple = (1.0, 1.0, 1.0, 1.0, 1.0)
    thumb_lift_deg: float = 0.0
    pinch_index: float = 1.0
    pinch_thumb: float = 1.0
    thumb_across_deg: float = 0.0
    pinch_lift_deg: float = 0.0

    def record(self) -> dict:
        return {"reach": [round(float(x), 4) for x in self.reach],
                "thumb_lift_deg": round(float(self.thumb_lift_deg), 3),
                "pinch_index": round(float(self.pinch_index), 4), "pinch_thumb": round(float(self.pinch_thumb), 4),
                "thumb_across_deg": round(float(self.thumb_across_deg), 3),
                "pinch_lift_deg": round(float(self.pinch_lift_deg), 3)}

    @classmethod
    def from_record(cls, doc) -> "Tuning":
        """Inverse of :meth:`record` (an empty record: the presets as designed); a record that is not a tuning
        (missing fields, words, a reach not of the five digits, not finite) raises ``ValueError``."""
        if not doc:
            return cls()
        try:
            t = cls(tuple(float(x) for x in doc["reach"]), float(doc["thumb_lift_deg"]), float(doc["pinch_index"]),
                    float(doc["pinch_thumb"]), float(doc.get("thumb_across_deg", 0.0)),
                    float(doc.get("pinch_lift_deg", 0.0)))
        except (KeyError, TypeError, ValueError, AttributeError) as e:
            raise ValueError(f"not a presets' tuning ({e!r})") from None
        if len(t.reach) != 5 or not np.isfinite([*t.reach, t.thumb_lift_deg, t.pinch_index, t.pinch_thumb,
                                                 t.thumb_across_deg, t.pinch_lift_deg]).all():
            raise ValueError("not a presets' tuning (a reach for each of the five digits, finite numbers)")
        return t


def control_angles(skel: Skeleton, values: dict, tuning: Tuning = Tuning(), _ends=None, clip=True) -> np.ndarray:
    """The rig's joint angles ``(D,)`` for control values (``CONTROL_RANGES`` names; missing ones 0): what the
    drivers of :func:`fit` reproduce. The wrist, forearm and elbow stay at 0. ``clip``: inside the joints'
    ranges (the drivers fit the angles before it and clamp them the same way)."""
    v = {p: float(np.clip(values.get(p, 0.0), *CONTROL_RANGES[p])) for p in CONTROL_RANGES}
    curls = {d: v[CURL_PROPS[d]] for d in naming.DIGITS}
    straight, pinch = _ends or _end_poses(skel, tuning)
    spreads = {d: float(np.clip(v[SPREAD_PROP] + v[DIGIT_SPREAD_PROPS[d]], -1.0, 1.0)) for d in naming.DIGITS}
    posed = {}                         # a digit's angles depend on its own curl and spread only: one pose a spread
    for s in set(spreads.values()):
        posed[s] = controls.finger_angles(skel, {d: c * tuning.reach[d - 1] for d, c in curls.items()}, s)
        if tuning.thumb_lift_deg:
            _lift_thumb(skel, posed[s], np.radians(tuning.thumb_lift_deg) * curls[1])
        posed[s][skel.dof(naming.metacarpal(1), "flexion")] += np.radians(tuning.thumb_across_deg) * curls[1]
    out = np.zeros(skel.n_dofs)
    for d, dofs in _digit_dofs(skel).items():
        own = posed[spreads[d]][dofs] - (1.0 - curls[d]) * straight[dofs]
        out[dofs] = (1.0 - v[PINCH_PROP]) * own + v[PINCH_PROP] * pinch[dofs]
    return np.clip(out, skel.dof_min, skel.dof_max) if clip else out


def _lift_thumb(skel: Skeleton, angles, radians: float):
    """Turn the thumb's CMC toward the palm by ``radians`` (less palmar abduction; negative: more, away from the
    palm), with its conjunct roll (``controls.with_conjunct_roll``), in place."""
    cmc = naming.metacarpal(1)
    angles[skel.dof(cmc, "ulnar_deviation")] += radians
    angles[skel.dof(cmc, "axial_rotation")] -= tables.THUMB_CONJUNCT_ROLL * radians


PINCH_INDEX_DOFS = ((naming.proximal(2), "flexion"), (naming.middle(2), "flexion"), (naming.distal(2), "flexion"))
PINCH_THUMB_DOFS = ((naming.metacarpal(1), "flexion"), (naming.proximal(1), "flexion"), (naming.distal(1), "flexion"))


def _end_poses(skel: Skeleton, tuning: Tuning = Tuning()) -> tuple[np.ndarray, np.ndarray]:
    """The controls' fixed poses ``(D,)``: every digit straight (curls 0, no spread) and the Pinch (tuned)."""
    pinch = controls.pose_angles(skel, "pinch")
    for dofs, scale in ((PINCH_INDEX_DOFS, tuning.pinch_index), (PINCH_THUMB_DOFS, tuning.pinch_thumb)):
        for bone, label in dofs:
            pinch[skel.dof(bone, label)] *= scale
    if tuning.pinch_lift_deg:
        _lift_thumb(skel, pinch, np.radians(tuning.pinch_lift_deg))
    pinch = np.clip(pinch, skel.dof_min, skel.dof_max)
    return controls.finger_angles(skel, {d: 0.0 for d in naming.DIGITS}, 0.0), pinch


@dataclass(frozen=True)
class Channel:
    """One Euler channel's driver: ``bone``'s ``rotation_euler[index]`` as a function of its digit's curl ``c``,
    the spread ``s`` and the pinch ``p``."""

    bone: str
    index: int
    digit: int               # its curl is ``c``; ``s`` the hand's spread, ``t`` the digit's own
    coeffs: np.ndarray       # (3, degree + 1): the polynomial in c alone, times s+, times s- (degree <= DEGREE)
    pinch: float             # the channel's value in the Pinch pose
    error_deg: float         # largest difference to control_angles over the fitting grid
    limits: tuple            # (lo, hi) radians: the joint's range on this channel (Euler sign applied)

    @property
    def curl_prop(self) -> str:
        return CURL_PROPS[self.digit]

    @property
    def spread_prop(self) -> str:
        return DIGIT_SPREAD_PROPS[self.digit]

    def value(self, c: float, s: float, p: float, t: float = 0.0) -> float:
        """The driver's value (radians)."""
        s = min(max(s + t, -1.0), 1.0)
        sp, sn = max(s, 0.0), max(-s, 0.0)
        poly = [np.polyval(self.coeffs[k][::-1], c) for k in range(3)]
        value = (1.0 - p) * (poly[0] + sp * poly[1] + sn * poly[2]) + p * self.pinch
        return min(max(value, self.limits[0]), self.limits[1])

    def expression(self) -> str:
        """The driver's expression in the variables ``c``, ``s``, ``t`` and ``p`` (a Blender simple expression)."""
        terms = [t for t in (_horner(self.coeffs[0]), _side_term("min(max(s+t,0),1)", self.coeffs[1]),
                             _side_term("min(max(-s-t,0),1)", self.coeffs[2])) if t]
        blend = f"(1-p)*({'+'.join(terms) or '0'})" + (f"+p*{_number(self.pinch)}" if self.pinch else "")
        return f"min(max({blend},{_number(self.limits[0])}),{_number(self.limits[1])})"    # inside the range


def _number(x: float) -> str:
    return f"{x:.{DIGITS_KEPT}g}"


def _horner(a) -> str:
    """``a[0] + a[1] c + ...`` in Horner's form, without the terms that are zero ('' when all are)."""
    a = [x if abs(x) > CONSTANT_BELOW else 0.0 for x in a]
    while a and a[-1] == 0.0:
        a.pop()
    if not a:
        return ""
    text = _number(a[-1])
    for x in a[-2::-1]:
        text = f"c*({text})" if x == 0.0 else f"{_number(x)}+c*({text})"
    return text


def _side_term(side: str, a) -> str:
    inner = _horner(a)
    return f"{side}*({inner})" if inner else ""


def _basis(c, s, degree) -> np.ndarray:
    """The least-squares basis ``(n, 3 (degree + 1))`` at curls ``c`` and spreads ``s`` (as Channel.coeffs)."""
    powers = np.vander(c, degree + 1, increasing=True)
    return np.hstack([powers, powers * np.maximum(s, 0.0)[:, None], powers * np.maximum(-s, 0.0)[:, None]])


def _fit_channel(ch: Channel, cs, ss, y) -> Channel:
    """``ch`` with the coefficients of the highest degree (up to DEGREE) whose expression Blender keeps, fitted
    to the channel's values ``y`` at curls ``cs`` and spreads ``ss`` before they are clamped into the joint's
    range (the expression clamps them as the controls do), and its error."""
    w = np.where(np.isin(cs, (0.0, 1.0)) & np.isin(ss, (-1.0, 0.0, 1.0)), PRESET_WEIGHT, 1.0)
    for degree in range(DEGREE, -1, -1):
        x, *_ = np.linalg.lstsq(_basis(cs, ss, degree) * w[:, None], y * w, rcond=None)
        fitted = replace(ch, coeffs=x.reshape(3, degree + 1))
        if len(fitted.expression()) <= EXPRESSION_MAX:
            got = np.clip(_basis(cs, ss, degree) @ x, *ch.limits)          # Channel.value at every grid point
            want = np.clip(y, *ch.limits)                      # the controls' angles, inside the range
            return replace(fitted, error_deg=float(np.degrees(np.abs(got - want).max())))
    raise ValueError(f"no driver expression of {ch.bone}[{ch.index}] fits in {EXPRESSION_MAX} characters")


def fit(skel: Skeleton, tuning: Tuning = Tuning()) -> list[Channel]:
    """The drivers of every digit channel the controls move, fitted on ``skel`` (the rig's own skeleton) with
    its presets' ``tuning``. A channel is one DOF's angle with a sign (:func:`.rig.channels`)."""
    cs, ss = np.meshgrid(np.linspace(0.0, 1.0, CURL_SAMPLES), np.linspace(-1.0, 1.0, SPREAD_SAMPLES), indexing="ij")
    cs, ss = cs.ravel(), ss.ravel()
    ends = _end_poses(skel, tuning)
    grid = np.stack([control_angles(skel, {**{p: c for p in CURL_PROPS.values()}, SPREAD_PROP: s}, tuning, ends,
                                    clip=False) for c, s in zip(cs, ss)])          # (grid points, D)
    pinch = control_angles(skel, {PINCH_PROP: 1.0}, tuning, ends)
    out = []
    for d in naming.DIGITS:
        for base in _digit_bones(d):
            b = skel.bone(base)
            for i, k, sign in rig.channels(skel, b):
                y = sign * grid[:, i]
                if np.abs(y).max() < CONSTANT_BELOW and abs(pinch[i]) < CONSTANT_BELOW:
                    continue
                lo, hi = sorted((sign * skel.dof_min[i], sign * skel.dof_max[i]))
                out.append(_fit_channel(Channel(skel.names[b], k, d, None, float(sign * pinch[i]), 0.0,
                                                (float(lo), float(hi))), cs, ss, y))
    return out


def record(channels: list[Channel]) -> dict:
    """What a rig stores of its drivers: the driven channels ``[bone, index]`` and the fit's largest error."""
    return {"channels": [[ch.bone, ch.index] for ch in channels],
            "largest_fit_error_deg": round(max((ch.error_deg for ch in channels), default=0.0), 4)}


def cache_name(skel: Skeleton, tuning: Tuning = Tuning()) -> str:
    """The cache entry's name of :func:`fit` on ``skel`` with ``tuning``: a hash of the skeleton's every field
    (``io.skeleton_record``, which a hand armature stores and reads back exactly) and of the tuning."""
    h = hashlib.sha256(io.skeleton_record(skel).encode())
    h.update(json.dumps(tuning.record(), sort_keys=True).encode())
    return f"{CACHE_NAME}-{h.hexdigest()[:16]}"


def fitted(skel: Skeleton, tuning: Tuning = Tuning()) -> list[Channel]:
    """:func:`fit`, kept in the disk cache (:mod:`.cache`) under :func:`cache_name`: the built-in hands'
    drivers ship with the package (``builtin.ship``), so adding one fits nothing."""
    return cache.cached(cache_name(skel, tuning), lambda: fit(skel, tuning), read_channels, write_channels)


CHANNEL_ARRAYS = ("bones", "index", "digit", "degree", "coeffs", "pinch", "error_deg", "limits")


def write_channels(path, channels: list[Channel]):
    """The channels of :func:`fit` as one ``.npz`` (coefficients padded to ``DEGREE`` with their degree)."""
    coeffs = np.zeros((len(channels), 3, DEGREE + 1))
    for k, ch in enumerate(channels):
        coeffs[k, :, :ch.coeffs.shape[1]] = ch.coeffs
    io.write_npz(path, bones=np.array([ch.bone for ch in channels], dtype=str),
                 index=np.array([ch.index for ch in channels], np.int64),
                 digit=np.array([ch.digit for ch in channels], np.int64),
                 degree=np.array([ch.coeffs.shape[1] - 1 for ch in channels], np.int64), coeffs=coeffs,
                 pinch=np.array([ch.pinch for ch in channels]), error_deg=np.array([ch.error_deg for ch in channels]),
                 limits=np.array([ch.limits for ch in channels]).reshape(-1, 2))


def read_channels(path) -> list[Channel]:
    """Inverse of :func:`write_channels` (the same values to the bit)."""
    z = io.read_npz(path, "control drivers", CHANNEL_ARRAYS)
    return [Channel(str(b), int(i), int(d), z["coeffs"][k, :, :int(g) + 1].copy(), float(p), float(e),
                    (float(lo), float(hi)))
            for k, (b, i, d, g, p, e, (lo, hi)) in enumerate(zip(z["bones"], z["index"], z["digit"], z["degree"],
                                                                 z["pinch"], z["error_deg"], z["limits"]))]
