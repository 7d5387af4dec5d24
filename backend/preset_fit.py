"""Presets fitted to a hand's own skin: a rig of an artist's mesh (``rigging.rig_mesh``) and a personal hand
from a photo or from measurements (:func:`for_reference`, written as the folder's presets.json).

:mod:`.controls` designs the Fist, Point and Pinch on the reference's proportions. Another hand's fingers,
palm and thumb have others: on the MakeHuman hand the Fist's index sinks 4.2 mm into the palm and the Pinch
leaves its pads 4.1 mm apart. Here the presets' :class:`.control_drivers.Tuning` is searched on the rig's own
skinned mesh, measured by :mod:`.contact` (the same measures and limits as the issue's acceptance):

1. the fingers' reach: each finger whose skin goes deeper than ``AIM_DEPTH_MM`` into the palm or a
   neighbour in the Fist curls a little less (``REACH_STEP`` at a time, down to ``REACH_MIN``), and each whose
   tip stays farther than ``AIM_TIP_MM`` from the palm, deep in nothing, a little more (up to ``REACH_MAX``:
   short fingers on a long palm), all together, since neighbours touch, and the step that misses the Fist's
   limits least is kept;
2. the thumb: on the fingers so curled, its lift (palmar abduction at full curl, toward or away from the
   palm), its reach across the palm (CMC flexion) and its curl, by coordinate descent over a few values each,
   keeping what misses the limits least, then the aims, then changes least; steps 1 and 2 twice, since the
   thumb's CMC moves the thenar skin the index rests on;
3. the Pinch: the index's and the thumb's flexion scaled, and the thumb's palmar abduction changed, from the
   best of a coarse grid over the three together, then by the same descent; the pads as close as the skin
   allows.

A hand whose presets already meet the limits (the built-in ones, tested in ``tests/test_presets.py``) keeps
the default tuning.

A shape model's hands differ among themselves, so a model carries its presets fitted at its mean and at
+-3 SD of its first modes, which the Blender sliders follow (:class:`ModelPresets`, :func:`for_model`).
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, replace

import numpy as np

from . import contact, kinematics, naming, skinning
from .control_drivers import PRESET_CONTROLS, SPREAD_PROP, Tuning, control_angles

# the limits (tests/test_presets.py) and what the search aims at, a little inside them (mm)
MAX_DEPTH_MM, TIP_TO_PALM_MM, THUMB_OVER_MM, PAD_GAP_MM = 1.0, 5.0, 5.0, 3.0
AIM_DEPTH_MM, AIM_TIP_MM, AIM_THUMB_MM, AIM_PAD_MM = 0.5, 4.5, 4.5, 2.5
REACH_STEP, REACH_MIN, REACH_MAX = 0.02, 0.8, 1.04      # past 1.03 the finger's PIP is at its range's end
THUMB_REACH = (1.0, 0.95, 0.9, 0.85)
THUMB_LIFT_DEG = (0.0, 3.0, -3.0, -6.0, 6.0, -9.0, 9.0, -12.0, 12.0)
THUMB_ACROSS_DEG = (0.0, 4.0, 8.0)
ROUNDS = 2                 # fingers, then thumb, twice: the thumb's CMC moves the thenar the fingers rest on
SWEEPS = 3                 # coordinate-descent sweeps over the searched values
PINCH_INDEX = (0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15, 1.2)
PINCH_THUMB = (0.9, 1.0, 1.1, 1.2, 1.3, 1.4)
PINCH_LIFT_DEG = (0.0, 4.0, -4.0, 8.0, -8.0, 12.0, -12.0, 16.0)
# The Pinch's three values act together (a thumb lifted toward the index's pad goes into it unless the index
# bends less), so one at a time the descent stalls (a survey-proportioned hand: pads 3.95 mm apart, every single
# change worse, while index 0.9 with the thumb lifted 8 degrees leaves them 2.35 mm apart): it starts from the
# best of this coarse grid over all three (the lift up to 16 degrees: the photographed MakeHuman hand, whose thumb
# rests 15 degrees back, has its pads 1.8 mm apart at index 0.9 and lift 16, 8.6 at best with lifts to 12)
PINCH_GRID = {"pinch_index": (0.9, 1.0, 1.1, 1.2), "pinch_thumb": (0.9, 1.0, 1.1, 1.2),
              "pinch_lift_deg": (-8.0, -4.0, 0.0, 4.0, 8.0, 12.0, 16.0)}
# the presets the report measures (control values), as the acceptance names them
MEASURED = {**{name: PRESET_CONTROLS[name] for name in ("fist", "point", "pinch", "spread")},
            "spread -1": {SPREAD_PROP: -1.0}}


class Hand:
    """A rig's skin, posed by its own weights and measured (:mod:`.contact`)."""

    def __init__(self, skel, rest, faces, weights):
        self.skel, self.rest = skel, np.asarray(rest, float)
        self.parts = contact.parts(skel, self.rest, faces, weights)
        self.binding = skinning.bind(skel, self.rest, weights)

    def posed(self, values: dict, tuning: Tuning) -> np.ndarray:
        """The skin posed by the controls' ``values`` with the presets' ``tuning``."""
        angles = control_angles(self.skel, values, tuning)
        state = kinematics.forward(self.skel, kinematics.Pose(angles=angles, scales=np.ones((self.skel.n_bones, 2))))
        return skinning.pose_vertices(state, self.binding, self.rest)

    def measure(self, values: dict, tuning: Tuning) -> contact.Contact:
        return contact.measure(self.parts, self.posed(values, tuning))


def figures(c: contact.Contact) -> dict:
    """One preset's contact figures (mm), as the rig report gives them."""
    return {"deepest_mm": round(c.deepest, 2), "tips_to_palm_mm": [round(x, 2) for x in c.tip_palm.values()],
            "thumb_over_mm": [round(x, 2) for x in c.thumb_to.values()], "pad_gap_mm": round(c.pad_gap, 2)}


def meets(name: str, c: contact.Contact) -> bool:
    """Whether a preset's contact meets the acceptance limits."""
    ok = c.deepest <= MAX_DEPTH_MM
    if name == "fist":
        ok &= max(c.tip_palm.values()) <= TIP_TO_PALM_MM and max(c.thumb_to.values()) <= THUMB_OVER_MM
    if name == "pinch":
        ok &= c.pad_gap <= PAD_GAP_MM
    return bool(ok)


def short_of_limits(report: dict) -> list[str]:
    """The presets of a :func:`fit_tuning` report that do not meet the limits."""
    return [name for name, r in report["presets"].items() if not r["meets_limits"]]


DIGIT_NAMES = {1: "thumb", 2: "index", 3: "middle finger", 4: "ring finger", 5: "little finger"}


def misses(name: str, r: dict) -> str:
    """What a preset's report figures (:func:`figures`) miss, in words ("the thumb 6.2 mm from the middle
    finger's middle phalanx (limit 5)"); "" when it meets the limits."""
    out = _misses(name, r, lambda x, limit: x > limit)
    # a preset short by less than the figures' rounding: the figures at their limits are what it misses
    return "; ".join(out or _misses(name, r, lambda x, limit: x >= limit))


def sentences(report: dict) -> list[str]:
    """What each preset of a :func:`fit_tuning` report short of its limits misses, one sentence a preset ("in
    the Fist preset the thumb 6.2 mm from ..."); empty when every preset meets them."""
    return [f"in the {name.capitalize()} preset {misses(name, report['presets'][name])}"
            for name in short_of_limits(report)]


def _misses(name: str, r: dict, over) -> list:
    out = []
    if over(r["deepest_mm"], MAX_DEPTH_MM):
        out.append(f"a digit goes {r['deepest_mm']:.1f} mm into another or the palm (limit {MAX_DEPTH_MM:g})")
    if name == "fist":
        far = [f"the {DIGIT_NAMES[d]}'s tip {x:.1f} mm" for d, x in zip((2, 3, 4, 5), r["tips_to_palm_mm"])
               if over(x, TIP_TO_PALM_MM)]
        if far:
            out.append(", ".join(far) + f" from the palm (limit {TIP_TO_PALM_MM:g})")
        far = [(who, x) for who, x in zip(("index's", "middle finger's"), r["thumb_over_mm"]) if over(x, THUMB_OVER_MM)]
        if len(far) == 2:
            out.append(f"the thumb {far[0][1]:.1f} and {far[1][1]:.1f} mm from the index's and middle finger's "
                       f"middle phalanges (limit {THUMB_OVER_MM:g})")
        elif far:
            out.append(f"the thumb {far[0][1]:.1f} mm from the {far[0][0]} middle phalanx (limit {THUMB_OVER_MM:g})")
    if name == "pinch" and over(r["pad_gap_mm"], PAD_GAP_MM):
        out.append(f"the thumb's and index's pads {r['pad_gap_mm']:.1f} mm apart (limit {PAD_GAP_MM:g})")
    return out


def _finger_depth(c: contact.Contact, d: int) -> float:
    """How deep finger ``d``'s skin and the palm's or another finger's lie in each other (the thumb left out)."""
    others = [p for p in range(contact.N_PARTS) if p not in (d, 1)]
    return float(max(c.pair_depth[d, others].max(), c.pair_depth[others, d].max()))


def _fingers(hand: Hand, tuning: Tuning) -> Tuning:
    """Step 1: each finger's reach in the Fist, the thumb as ``tuning`` has it. A finger's reach is stepped
    down while it lies deeper than the aim in the palm or a neighbour, and up while its tip stays farther than
    the aim from the palm, until no finger moves or the reaches come back to a step already measured; the step
    that misses the Fist's limits least (then its aims) is kept, not the last: curled fingers also converge and
    press into each other's sides, which curling less cures only slowly (on the photographed MakeHuman hand the
    fingertips reached the palm at 0.9 with their sides 1.5 mm in each other, and the steps ran on to 0.82, the tips
    6-15 mm off the palm)."""
    reach = list(tuning.reach)
    best, best_score, seen = None, None, set()
    while tuple(reach) not in seen:
        seen.add(tuple(reach))
        t = replace(tuning, reach=tuple(reach))
        c = hand.measure(MEASURED["fist"], t)
        score = (_fingers_shortfall(c, LIMITS), _fingers_shortfall(c, AIMS))
        if best_score is None or score < best_score:
            best, best_score = t, score
        for d in naming.FINGERS:
            if _finger_depth(c, d) > AIM_DEPTH_MM:
                reach[d - 1] = round(max(REACH_MIN, reach[d - 1] - REACH_STEP), 4)
            elif c.tip_palm[d] > AIM_TIP_MM:
                reach[d - 1] = round(min(REACH_MAX, reach[d - 1] + REACH_STEP), 4)
    return best


LIMITS = (MAX_DEPTH_MM, TIP_TO_PALM_MM, THUMB_OVER_MM, PAD_GAP_MM)
AIMS = (AIM_DEPTH_MM, AIM_TIP_MM, AIM_THUMB_MM, AIM_PAD_MM)


def _fingers_shortfall(c: contact.Contact, bounds) -> float:
    """How far the Fist's fingers miss ``bounds`` (LIMITS or AIMS; mm): their depth in the palm and each other
    (four times, as :func:`_shortfall` counts it) and their tips' distance to the palm; the thumb, tuned after
    them, is left out."""
    depth, tip = bounds[0], bounds[1]
    deepest = max(_finger_depth(c, d) for d in naming.FINGERS)
    return round(max(0.0, deepest - depth) * 4.0 + max(0.0, max(c.tip_palm.values()) - tip), 2)


def _shortfall(c: contact.Contact, name: str, bounds) -> float:
    """How far a preset's contact misses ``bounds`` (LIMITS or AIMS; mm, 0 when it meets them); depth counts
    four times, since a digit inside another shows at once."""
    depth, tip, thumb, pad = bounds
    miss = max(0.0, c.deepest - depth) * 4.0
    if name == "fist":
        miss += max(0.0, max(c.tip_palm.values()) - tip) + max(0.0, max(c.thumb_to.values()) - thumb)
    if name == "pinch":
        miss += max(0.0, c.pad_gap - pad)
    return miss


def _with(t: Tuning, field: str, value: float) -> Tuning:
    """``t`` with one searched value changed (``thumb_reach`` is the thumb's entry of ``reach``)."""
    if field == "thumb_reach":
        return replace(t, reach=(value,) + t.reach[1:])
    return replace(t, **{field: value})


def _change(t: Tuning) -> float:
    """How far a tuning is from the presets as designed (for ties: the least change wins)."""
    return (1 - t.reach[0]) + (abs(t.thumb_lift_deg) + abs(t.thumb_across_deg) + abs(t.pinch_lift_deg)) / 40 + \
        abs(t.pinch_index - 1) + abs(t.pinch_thumb - 1)


def _score(hand: Hand, name: str, t: Tuning) -> tuple:
    """How a tuning ranks for preset ``name``: its miss of the limits, then of the aims, then its change."""
    c = hand.measure(MEASURED[name], t)
    return round(_shortfall(c, name, LIMITS), 2), round(_shortfall(c, name, AIMS), 2), round(_change(t), 4)


def _grid(hand: Hand, name: str, start: Tuning, options: dict) -> Tuning:
    """The best-scoring (:func:`_score`) of ``start`` and every combination of ``options``' values, tried in
    order of least change: the first that meets the limits and the aims ends the search."""
    fields = list(options)
    tried = []
    for values in itertools.product(*(options[f] for f in fields)):
        t = start
        for field, value in zip(fields, values):
            t = _with(t, field, value)
        tried.append(t)
    best, best_score = start, _score(hand, name, start)
    for t in sorted(tried, key=_change):
        if best_score[:2] == (0.0, 0.0):
            break
        s = _score(hand, name, t)
        if s < best_score:
            best, best_score = t, s
    return best


def _descend(hand: Hand, name: str, start: Tuning, options: dict) -> Tuning:
    """Coordinate descent from ``start``: each searched value in turn over its ``options``, keeping whatever
    makes the ``name`` preset miss the limits least, then the aims, then changes least; SWEEPS times at most."""
    best, best_score = start, _score(hand, name, start)
    for _ in range(SWEEPS):
        moved = False
        for field, values in options.items():
            for value in values:
                t = _with(best, field, value)
                s = _score(hand, name, t)
                if s < best_score:
                    best, best_score, moved = t, s, True
        if not moved or best_score[0] == 0.0 and best_score[1] == 0.0:
            break
    return best


def for_reference(ref) -> tuple[Tuning, dict]:
    """:func:`fit_tuning` of a hand in the reference's topology (a personal hand from a photo or from
    measurements: its proportions, and the bend the photo held its digits in, are not the built-in hand's)."""
    return fit_tuning(ref.skeleton, ref.skin_vertices, ref.skin_faces, ref.weights)


def fit_tuning(skel, rest, faces, weights) -> tuple[Tuning, dict]:
    """The presets' tuning for a rig (``skel``, its rest skin and weights) and a report: each preset's contact
    figures before and after, and whether it meets the limits."""
    hand = Hand(skel, rest, faces, weights)
    default = Tuning()
    before = {name: hand.measure(values, default) for name, values in MEASURED.items()}
    tuning = default
    if not all(meets(n, c) for n, c in before.items()):
        thumb = {"thumb_lift_deg": THUMB_LIFT_DEG, "thumb_across_deg": THUMB_ACROSS_DEG, "thumb_reach": THUMB_REACH}
        for _ in range(ROUNDS):
            tuning = _descend(hand, "fist", _fingers(hand, tuning), thumb)
            if meets("fist", hand.measure(MEASURED["fist"], tuning)):
                break
        if not meets("pinch", hand.measure(MEASURED["pinch"], tuning)):
            tuning = _grid(hand, "pinch", tuning, PINCH_GRID)
        tuning = _descend(hand, "pinch", tuning, {"pinch_index": PINCH_INDEX, "pinch_thumb": PINCH_THUMB,
                                                  "pinch_lift_deg": PINCH_LIFT_DEG})
    after = {name: hand.measure(values, tuning) for name, values in MEASURED.items()}
    report = {"tuning": tuning.record(),
              "presets": {name: {**figures(after[name]), "meets_limits": meets(name, after[name]),
                                 "before": figures(before[name])} for name in MEASURED}}
    return tuning, report


# ----------------------------------------------------------------------------------------------- shape models
# A shape model's hands differ in proportion (the palm against the fingers, the thumb's reach), so presets
# designed on one hand miss on its others. The tuning is fitted at the mean and at +-PRESET_SD standard
# deviations of each of the first PRESET_MODES modes, and between them it follows each mode's coefficient
# linearly, its two sides apart (:class:`ModelPresets`).
PRESET_MODES = 3
PRESET_SD = 3.0


def _vector(t: Tuning) -> np.ndarray:
    return np.array([*t.reach, t.thumb_lift_deg, t.pinch_index, t.pinch_thumb, t.thumb_across_deg, t.pinch_lift_deg])


# what a model's tuning between its fitted hands is rounded to (a slider dragged in Blender refits the drivers
# only when it changes), and the bounds of the values searched, which a sum over modes does not leave
FOLLOW_STEP = 0.01, 0.5             # reach and pinch scales, degrees


def _tuning(x) -> Tuning:
    def fit(v, lo, hi, step):
        return round(round(float(np.clip(v, lo, hi)) / step) * step, 4)

    step, deg = FOLLOW_STEP
    reach = (fit(x[0], min(THUMB_REACH), 1.0, step),) + tuple(fit(v, REACH_MIN, REACH_MAX, step) for v in x[1:5])
    return Tuning(reach, fit(x[5], min(THUMB_LIFT_DEG), max(THUMB_LIFT_DEG), deg),
                  fit(x[6], min(PINCH_INDEX), max(PINCH_INDEX), step),
                  fit(x[7], min(PINCH_THUMB), max(PINCH_THUMB), step),
                  fit(x[8], min(THUMB_ACROSS_DEG), max(THUMB_ACROSS_DEG), deg),
                  fit(x[9], min(PINCH_LIFT_DEG), max(PINCH_LIFT_DEG), deg))


@dataclass(frozen=True)
class ModelPresets:
    """The presets' tuning of a shape model's hands: ``mean`` at its mean hand, ``sides[k] = (plus, minus)`` at
    +``at_sd`` and -``at_sd`` standard deviations of mode ``k + 1``. :meth:`at` gives a hand's tuning."""

    mean: Tuning = Tuning()
    sides: tuple = ()
    at_sd: float = PRESET_SD

    def at(self, z) -> Tuning:
        """The tuning of the hand with coefficients ``z`` (standard deviations; missing ones 0): the mean's plus
        each fitted mode's change toward the side its coefficient lies on, in proportion (held beyond
        ``at_sd``)."""
        z = np.zeros(0) if z is None else np.asarray(z, float).ravel()
        x = _vector(self.mean)
        for k, (plus, minus) in enumerate(self.sides[:len(z)]):
            w = float(np.clip(z[k] / self.at_sd, -1.0, 1.0))
            x = x + abs(w) * (_vector(plus if w > 0 else minus) - _vector(self.mean))
        return _tuning(x)

    def record(self) -> dict:
        return {"at_sd": self.at_sd, "mean": self.mean.record(),
                "sides": [[p.record(), m.record()] for p, m in self.sides]}

    @classmethod
    def from_record(cls, doc) -> "ModelPresets":
        """Inverse of :meth:`record`; an empty record (a model built before presets followed the shape): the
        presets as designed on every hand of it."""
        if not doc:
            return cls()
        try:
            return cls(Tuning.from_record(doc["mean"]),
                       tuple((Tuning.from_record(p), Tuning.from_record(m)) for p, m in doc["sides"]),
                       float(doc["at_sd"]))
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"not a shape model's presets ({e!r})") from None


def for_model(model, ref, modes: int = PRESET_MODES, at_sd: float = PRESET_SD) -> tuple[ModelPresets, dict]:
    """The presets of a shape model's hands (``model`` of ``ref``'s topology and side; its shapes rigged as the
    Blender sliders rig them: ``ref``'s bone frames at the shape's joints, ``ref``'s weights) and a report of
    each fitted hand (:func:`fit_tuning`'s)."""
    skel = ref.skeleton

    def fit(z):
        heads, tails, _ = model.skeleton(z)
        return fit_tuning(replace(skel, heads=heads, tails=tails), model.instance(z), ref.skin_faces, ref.weights)

    mean, report = fit(None)
    reports, sides = {"mean": report}, []
    for k in range(min(int(modes), model.n_modes)):
        pair = []
        for sign in (1.0, -1.0):
            z = np.zeros(k + 1)
            z[k] = sign * at_sd
            tuning, reports[f"mode {k + 1} {sign * at_sd:+g} SD"] = fit(z)
            pair.append(tuning)
        sides.append(tuple(pair))
    return ModelPresets(mean, tuple(sides), float(at_sd)), reports
