"""A hand from measurements (``anatomic-hand from-measurements``, Blender's *Hand from Measurements*): the
shape model's most likely hand given some of the ANSUR II survey's columns, in the reference layout.

The model says a hand is ``x(z) = mean + sum_k z_k sd_k phi_k`` with ``z ~ N(0, I)`` (:mod:`.shape_model`).
The columns of :data:`.measure.MEASURES` are functions ``m(z)`` of the shape, taken on the model's skin as
:func:`.measure.measure` takes them on any mesh in the reference topology. Were they linear,
``m(z) = m0 + J z``, the most likely ``z`` given exact measurements ``t`` would be the Gaussian conditional
mean ``z = J^T (J J^T)^-1 (t - m0)``: the shortest ``z`` (in standard deviations) that gives them. They are
nearly linear (lengths are projections of carried points on a normalised axis, circumferences the perimeters
of convex hulls of plane sections), so the same conditional is taken about the current estimate ``z_i``:

    z_{i+1} = J_i^T (J_i J_i^T)^-1 (t - m(z_i) + J_i z_i),

with ``J_i`` the columns' Jacobian at ``z_i`` by central differences over the modes (:data:`STEP_SD`).
These are Gauss-Newton steps on the conditions of the most likely ``z`` under the constraint ``m(z) = t``
(``z`` in the row space of the Jacobian where the constraint holds). The first step takes the Jacobian at
the mean (computed once per model), the next :data:`RELINEARISE` steps relinearise at the estimate, later
ones reuse the last Jacobian, until every given column is within :data:`STOP_MM`: one step from hand length
and breadth, two from all seven columns of survey people (the built-in model).

What the model cannot make is refused: an unknown column (with the list of known ones), a value that is not
a positive number, a value farther from the model's mean than :data:`PLAUSIBLE_SD` of the model's own
spread of that column (a typo, centimetres for millimetres), and a combination that needs a hand farther
than :data:`MAX_NORM_SD` standard deviations from the mean or that the steps cannot bring within
:data:`TARGET_MM` (hand length and palm length that contradict each other).

The hand is written like ``warp --out`` writes a personal hand (:func:`personal_reference`): the model's
skin, its skeleton (joint centres and tails from the model's regression, the reference's bone frames turned
with each bone's shaft), the bone meshes moved by each bone's affine map, the mechanical skin, landmarks and
feature points carried on the skin, the reference's weights (the same topology), masses scaled with each
bone's volume change; the wrist where the reference has it.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from . import geometry, kinematics, measure, naming, schema
from .anatomy.reference import Reference
from .errors import AnatomicHandError, InputError
from .shape_model import ShapeModel

COLUMNS = tuple(measure.MEASURES)       # the columns a hand can be asked for, in the survey's order

STEP_SD = 0.25          # central differences of the Jacobian: a quarter of a mode's SD (a few mm of a column)
RELINEARISE = 2         # Gauss-Newton steps with the Jacobian at the current estimate; the rest reuse it
MAX_STEPS = 12          # steps in all
STOP_MM = 0.05          # stop when every given column is this close
TARGET_MM = 1.0         # what issue 21 asks: the result's columns within this of those given
# A column farther from the model's mean than this many of the model's SDs of it is refused before solving.
# Against the built-in model (50 synthetic hands, whose means lie 4-9% below the survey's), the survey's 6,068
# people lie within 6.2 SD in every hand column (palm length; one person beyond 6) and 8.1 in the flexed
# forearm circumference (1.3% beyond 6); a value typed in centimetres lies 8-15 SD out. (A model of survey
# people, docs/measure.md: within 4.9 SD in every column.)
PLAUSIBLE_SD = 6.0
# A hand farther than this from the mean (the length of z, in SDs) is refused: the model does not know hands
# like it. From hand length and breadth, 40 random survey people need at most 3.4 SD of the built-in model;
# from the six hand and forearm columns, 11 of the 40 need 8-15 SD and are refused: the built-in model's
# independent synthetic proportions do not make real people's combinations (a model of survey people: at
# most 3.8 SD). A 235 mm hand with a 92 mm palm needs 11.
MAX_NORM_SD = 8.0
RIDGE = 1e-9            # relative ridge on J J^T: columns the model moves together stay solvable


class MeasurementsError(AnatomicHandError):
    """Measurements the shape model cannot make into a hand (the message says which and why)."""


# ------------------------------------------------------------------------------------------------ the input
def parse_measurements(doc, file="measurements file") -> dict:
    """``{column: mm}`` of a measurements document: ``{"handlength": 189, "handbreadth": 85}``, or
    ``anatomic-hand measure``'s output (its ``measurements``), with an optional ``"units"`` (mm, cm or m;
    mm when absent). Unknown names, non-numbers and values that are not positive are refused by name."""
    from . import io

    where = schema.Where(file)
    schema.mapping(doc, where)
    values = doc["measurements"] if "measurements" in doc else {k: v for k, v in doc.items() if k != "units"}
    inner = where["measurements"] if "measurements" in doc else where
    schema.mapping(values, inner)
    factor = 1.0
    if "units" in doc:
        units = io.UNIT_WORDS.get(str(doc["units"]).strip().lower()) if isinstance(doc["units"], str) else None
        if units is None:
            where["units"].fail(f"expected mm, cm or m, got {schema._shown(doc['units'])}")
        factor = io.unit_factor(units)
    out = {}
    for name, value in values.items():
        check_column(name, inner[name])
        x = schema.number(value, inner[name])
        if x <= 0:
            inner[name].fail(f"a measurement must be a positive length in {doc.get('units', 'mm')}, got {value!r} "
                             f"(leave out a column you do not know)")
        out[name] = x * factor
    if not out:
        inner.fail(f"no measurements: give at least one of {', '.join(COLUMNS)} (mm)")
    return out


def check_column(name, where=None):
    """Refuse a column this module cannot ask for, with the known names (and why, for the survey's columns
    that a hand mesh does not hold)."""
    if name in COLUMNS:
        return
    why = f" ({measure.OMITTED[name]})" if name in measure.OMITTED else ""
    text = f"unknown measurement {name!r}{why}; the known ones are {', '.join(COLUMNS)}"
    if where is not None:
        where.fail(text)
    raise InputError(text)


# -------------------------------------------------------------------------------- the columns of the model
def columns_of(solver, vertices, names, forearm_share=None) -> np.ndarray:
    """``(len(names),)`` the columns ``names`` (mm) of a skin in the reference topology, as
    :func:`.measure.measure_points` takes them, each taken only if asked (the forearm's 16 sections cost
    most). ``solver`` is a :class:`.population.ScaleSolver` of the skin's reference.
    With ``forearm_share``, the forearm's circumference is the one at that level (a share of the styloid-to-
    elbow distance) instead of the largest over the levels (see :meth:`MeasuredModel.jacobian`). A column the
    skin does not give (an open section) is NaN."""
    v = np.asarray(vertices, float)
    f = solver.ref.skin_faces
    pts = solver.points(v)
    frame = measure.hand_frame(pts)
    values = {}
    wanted = set(names)
    if wanted & {"handlength", "palmlength"}:
        values.update(measure.hand_lengths(pts, frame)[0])
    if wanted & {"handbreadth", "handcircumference"}:
        values.update(measure.knuckle_measures(v, f, frame)[0])
    if "wristcircumference" in wanted:
        values["wristcircumference"] = measure.wrist_circumference(v, f, pts, frame)
    if "forearmcircumferenceflexed" in wanted:
        if forearm_share is None:
            values["forearmcircumferenceflexed"] = forearm_largest(v, f, pts, frame)[0] or None
        else:
            values["forearmcircumferenceflexed"] = forearm_at(v, f, pts, frame, forearm_share)
    if "radialestylionlength" in wanted:
        values["radialestylionlength"] = float((pts.joints["radiale"] - frame.wrist_level) @ frame.forearm)
    return np.array([np.nan if values.get(n) is None else values[n] for n in names], float)


def forearm_largest(vertices, faces, pts, frame) -> tuple[float, float]:
    """``(the forearm's largest circumference, its level)`` (:func:`.measure.forearm_circumference`)."""
    return measure.forearm_circumference(vertices, faces, pts, frame, measure.forearm_reach(vertices, frame))


def forearm_at(vertices, faces, pts, frame, share) -> float | None:
    """The forearm's circumference at one level (``share`` of the styloid-to-elbow distance above the styloid
    level), taken as :func:`.measure.forearm_circumference` takes each of its levels; None without a loop."""
    elbow, wrist = pts.joints["elbow"], pts.joints["wrist"]
    length = float((elbow - frame.wrist_level) @ frame.forearm)
    origin = frame.wrist_level + share * length * frame.forearm
    loop = measure.section_around(vertices, faces, origin, frame.forearm, wrist + share * (elbow - wrist))
    return None if loop is None else measure.hull_perimeter(loop.points, frame.forearm)


@dataclass(frozen=True, eq=False)
class MeasuredModel:
    """A shape model with what measuring its hands needs: its reference (of the model's side, the same
    topology), the scale solver's stored joint regressors, and the columns and Jacobian at the mean (computed
    once, on first use)."""

    model: ShapeModel

    @cached_property
    def ref(self) -> Reference:
        from .anatomy.reference import reference

        ref = reference(self.model.side)
        if self.model.mean.shape != ref.skin_vertices.shape or tuple(self.model.bone_names) != ref.skeleton.names:
            raise AnatomicHandError("the shape model was built on another reference (vertex count or bones differ); "
                                    "rebuild it from fits of this version's reference")
        return ref

    @cached_property
    def solver(self):
        from .population import solver_for

        return solver_for(self.ref)

    def columns(self, z, names=COLUMNS) -> np.ndarray:
        """The columns ``names`` (mm) of the model's hand with coefficients ``z`` (SD)."""
        return columns_of(self.solver, self.model.instance(z), names)

    def jacobian(self, z, names=COLUMNS) -> np.ndarray:
        """``(len(names), K)`` d column (mm) / d z_k (per SD) at ``z``, by central differences of :data:`STEP_SD`.
        The forearm's largest circumference is differentiated at the level where it is largest at ``z`` (the
        derivative of a maximum is that of its argument's value there), one section a difference, not 16."""
        z = np.asarray(z, float)
        share = None
        if "forearmcircumferenceflexed" in names:
            v = self.model.instance(z)
            pts = self.solver.points(v)
            share = forearm_largest(v, self.ref.skin_faces, pts, measure.hand_frame(pts))[1]
            share = None if not np.isfinite(share) else share
        K = self.model.n_modes
        J = np.zeros((len(names), K))
        for k in range(K):
            step = np.zeros(K)
            step[k] = STEP_SD
            up = columns_of(self.solver, self.model.instance(z + step), names, share)
            down = columns_of(self.solver, self.model.instance(z - step), names, share)
            J[:, k] = (up - down) / (2 * STEP_SD)
        return J

    @cached_property
    def mean_columns(self) -> np.ndarray:
        """Every column of :data:`COLUMNS` (mm) of the mean hand."""
        return self.columns(np.zeros(self.model.n_modes))

    @cached_property
    def _mean_rows(self) -> dict:
        """Column -> its row of the Jacobian at the mean, filled as columns are asked for (the forearm's
        circumference costs ten times a hand column's)."""
        return {}

    def mean_jacobian(self, names=COLUMNS) -> np.ndarray:
        """:meth:`jacobian` of the columns ``names`` at the mean hand."""
        missing = [n for n in names if n not in self._mean_rows]
        if missing:
            self._mean_rows.update(zip(missing, self.jacobian(np.zeros(self.model.n_modes), missing)))
        return np.array([self._mean_rows[n] for n in names]).reshape(len(names), self.model.n_modes)

    def column_sd(self, names=COLUMNS) -> np.ndarray:
        """The model's spread of the columns ``names`` (mm): ``|J row|`` at the mean, the SD of each linearised
        column over the model's hands (z ~ N(0, I))."""
        return np.linalg.norm(self.mean_jacobian(names), axis=1)


# ----------------------------------------------------------------------------------------------- the solve
@dataclass(frozen=True, eq=False)
class MeasuredHand:
    """The result: ``z (K,)`` in SD, ``asked`` and ``measured`` (column -> mm; ``measured`` has every column
    the hand gives), the Gauss-Newton ``steps`` taken and ``norm_sd`` (the length of ``z``: how unusual the
    hand is)."""

    z: np.ndarray
    asked: dict
    measured: dict
    steps: int
    norm_sd: float

    @property
    def residual_mm(self) -> float:
        """The largest difference between a given column and the result's (mm)."""
        return max(abs(self.measured[c] - x) for c, x in self.asked.items())


def conditional_step(J, target, at, z) -> np.ndarray:
    """The most likely ``z`` (prior N(0, I)) given ``J z = target - at + J z_i`` exactly: the columns
    linearised about ``z_i`` (``at = m(z_i)``). ``J (k, K)``."""
    b = np.asarray(target, float) - at + J @ z
    G = J @ J.T
    G = G + RIDGE * max(np.trace(G), 1e-300) * np.eye(len(G))
    return J.T @ np.linalg.solve(G, b)


def check_plausible(mm: MeasuredModel, asked: dict):
    """Refuse, before solving, a column farther than :data:`PLAUSIBLE_SD` model SDs from the model's mean."""
    for name, x in asked.items():
        mean, sd = mm.mean_columns[COLUMNS.index(name)], float(mm.column_sd([name])[0])
        if not np.isfinite(mean) or sd <= 0:
            raise MeasurementsError(f"this shape model's hands do not give {name} (it does not vary or cannot be "
                                    f"measured on them): leave it out")
        if abs(x - mean) > PLAUSIBLE_SD * sd:
            lo, hi = mean - PLAUSIBLE_SD * sd, mean + PLAUSIBLE_SD * sd
            raise MeasurementsError(f"{name} {x:g} mm is beyond any hand this shape model makes: its hands measure "
                                    f"{mean:.0f} mm (SD {sd:.1f}) there, {lo:.0f}-{hi:.0f} mm at most "
                                    f"({PLAUSIBLE_SD:g} SD); check the value and its units (millimetres)")


def solve(mm: MeasuredModel, asked: dict, relinearise=RELINEARISE, log=None) -> MeasuredHand:
    """The most likely hand of the model given the columns ``asked`` (column -> mm; module docstring)."""
    for name in asked:
        check_column(name)
    if not asked:
        raise InputError(f"no measurements: give at least one of {', '.join(COLUMNS)} (mm)")
    if len(asked) > mm.model.n_modes:
        raise MeasurementsError(f"this shape model has {mm.model.n_modes} modes: it cannot meet {len(asked)} "
                                f"measurements at once; give at most {mm.model.n_modes}")
    check_plausible(mm, asked)
    names = list(asked)
    target = np.array([asked[n] for n in names], float)
    J = mm.mean_jacobian(names)
    z = np.zeros(mm.model.n_modes)
    at = mm.mean_columns[[COLUMNS.index(n) for n in names]]
    steps = 0
    while np.abs(at - target).max() >= STOP_MM and steps < MAX_STEPS:
        if 0 < steps <= relinearise:
            J = mm.jacobian(z, names)
        z = conditional_step(J, target, at, z)
        steps += 1
        if np.linalg.norm(z) > 2 * MAX_NORM_SD:       # far beyond any hand of the model: not worth measuring
            break
        at = mm.columns(z, names)
        if log:
            log(f"step {steps}: largest difference {np.abs(at - target).max():.2f} mm, |z| {np.linalg.norm(z):.2f} SD")
        if not np.isfinite(at).all():
            break
    norm = float(np.linalg.norm(z))
    if norm > MAX_NORM_SD:
        raise MeasurementsError("no hand of this shape model has these measurements together: they need a hand "
                                + (f"more than {2 * MAX_NORM_SD:g}" if norm > 2 * MAX_NORM_SD else f"{norm:.1f}")
                                + f" SD from its mean hand, and its hands lie within about {MAX_NORM_SD:g} ("
                                + _deviations(mm, asked) + "); " + FEWER)
    result = {c: float(x) for c, x in zip(COLUMNS, mm.columns(z)) if np.isfinite(x)}
    off = {n: abs(result[n] - asked[n]) if n in result else np.inf for n in names}
    if max(off.values()) > TARGET_MM:
        got = ", ".join(f"{n} {result[n]:.1f} mm for {asked[n]:g}" if n in result else f"no {n}" for n in names)
        raise MeasurementsError(f"no hand of this shape model has these measurements together: the nearest it "
                                f"came measures {got} ({_deviations(mm, asked)}); {FEWER}")
    return MeasuredHand(z=z, asked=dict(asked), measured=result, steps=steps, norm_sd=norm)


# what a refusal advises: real people's measurements are often beyond the built-in model together (it is
# narrower than the survey, issue 21: of 60 survey people given all seven columns, 39 were refused; given hand
# length and breadth, none), so not only a typing error
FEWER = ("check the values; if they are right, the model's hands do not vary that much together (the built-in "
         "model is narrower than real people): give fewer; hand length and breadth alone suit nearly everyone")


def _deviations(mm: MeasuredModel, asked: dict) -> str:
    """Each asked column as SDs above or below the model's mean of it: what contradicts what."""
    parts = []
    for n, x in asked.items():
        d = (x - mm.mean_columns[COLUMNS.index(n)]) / float(mm.column_sd([n])[0])
        parts.append(f"{n} {abs(d):.1f} SD {'above' if d >= 0 else 'below'} its mean")
    return ", ".join(parts)


# ------------------------------------------------------------------------------------------ the hand itself
def _turn_frames(frames, old_dir, new_dir):
    """Each bone's frame turned by the smallest rotation taking its old shaft direction to the new one."""
    from .rotations import axis_angle

    a = old_dir / np.linalg.norm(old_dir, axis=1, keepdims=True)
    c = new_dir / np.linalg.norm(new_dir, axis=1, keepdims=True)
    axis = np.cross(a, c)
    s = np.linalg.norm(axis, axis=1)
    angle = np.arctan2(s, np.einsum("ij,ij->i", a, c))
    axis = np.where(s[:, None] > 1e-12, axis / np.maximum(s, 1e-300)[:, None], [1.0, 0.0, 0.0])
    R = axis_angle(axis, np.where(s > 1e-12, angle, 0.0))
    return frames @ R.transpose(0, 2, 1)         # rows are the bone's axes in the world: turn each by R


def personal_reference(model: ShapeModel, ref: Reference, z) -> Reference:
    """The model's hand with coefficients ``z`` (SD) as a personal :class:`Reference` of ``ref``'s topology
    and side (module docstring), its wrist at the reference's."""
    skin = model.instance(z)
    heads, tails, affine = model.skeleton(z)
    skel = ref.skeleton
    root = skel.bone(naming.WRIST)
    offset = skel.heads[root] - heads[root]
    skin, heads, tails = skin + offset, heads + offset, tails + offset
    affine = affine.copy()
    affine[:, :, 3] += offset
    frames = _turn_frames(skel.frames, skel.tails - skel.heads, tails - heads)
    new_skel = kinematics.with_rest_bend(skel, replace(skel, heads=heads, tails=tails, frames=frames))
    # the mechanical skin rides on the skin as the skin rides on it: embedded in the reference's skin
    fid, coords = geometry.embed(ref.low_vertices, ref.skin_vertices, ref.skin_faces)
    low = geometry.unembed(skin, ref.skin_faces, fid, coords)
    efid, ecoords = geometry.embed(skin, low, ref.low_faces)
    bones = {}
    for base, (v, f) in ref.bones.items():
        A = affine[skel.bone(base)]
        bones[base] = (v @ A[:, :3].T + A[:, 3], f)
    masses = ref.masses_kg * np.abs(np.linalg.det(affine[:, :, :3]))
    return Reference(side=ref.side, skeleton=new_skel, skin_vertices=skin, skin_faces=ref.skin_faces,
                     low_vertices=low, low_faces=ref.low_faces, embedding_faces=efid, embedding_coords=ecoords,
                     bones=bones, weights=ref.weights, landmarks=ref.landmarks_on(skin),
                     landmark_vertices=dict(ref.landmark_vertices), feature_points=ref.feature_points_on(skin),
                     masses_kg=masses)


def report(hand: MeasuredHand, side: str, source: str) -> dict:
    """``measurements.json``: what was asked, what the hand measures (every column), the coefficients."""
    return {"units": "mm", "side": side, "shape_model": source,
            "asked": {k: round(float(x), 3) for k, x in hand.asked.items()},
            "measured": {k: round(float(x), 3) for k, x in hand.measured.items()},
            "difference_mm": {k: round(hand.measured[k] - x, 3) for k, x in hand.asked.items()},
            "coefficients": np.round(hand.z, 6).tolist(), "coefficient_units": "standard deviations",
            "distance_from_mean_sd": round(hand.norm_sd, 4), "steps": hand.steps,
            "definitions": {k: measure.MEASURES[k] for k in hand.measured}}


# ------------------------------------------------------------------------------------------- the leave-out
@dataclass(frozen=True, eq=False)
class LeaveOut:
    """How well the model predicts survey people's other columns from a few (:func:`leave_out`): per predicted
    column, the RMS and mean (bias) error of the model's hand (mm), and the RMS error of the survey's mean
    scaled by the person's hand length (the baseline a model should beat); ``people`` predicted, ``refused``
    those the model could not make."""

    given: tuple
    predicted: tuple
    people: int
    refused: int
    rms_mm: dict
    bias_mm: dict
    baseline_rms_mm: dict


def leave_out(mm: MeasuredModel, people, given=("handlength", "handbreadth"), survey=None, log=None) -> LeaveOut:
    """Predict every other column of :data:`COLUMNS` of each of ``people`` (:class:`.population.Person`, none of
    them in the model's training set) from their ``given`` columns alone (:func:`solve`), against the baseline
    of the survey's means (over ``survey``, the people themselves by default) times the person's hand length
    over the survey's mean hand length."""
    from .population import columns

    given = tuple(given)
    predicted = tuple(c for c in COLUMNS if c not in given)
    everyone = columns(people if survey is None else survey, COLUMNS)
    means = everyone.mean(axis=0)
    hl = COLUMNS.index("handlength")
    errors, baseline, refused = [], [], 0
    for k, p in enumerate(people):
        truth = np.array([p.values[c] for c in COLUMNS])
        try:
            hand = solve(mm, {c: p.values[c] for c in given})
        except MeasurementsError:
            refused += 1
            continue
        errors.append([hand.measured.get(c, np.nan) - p.values[c] for c in predicted])
        guess = means * truth[hl] / means[hl]
        baseline.append([guess[COLUMNS.index(c)] - p.values[c] for c in predicted])
        if log and (k + 1) % 20 == 0:
            log(f"{k + 1}/{len(people)} people")
    E, B = np.array(errors).reshape(-1, len(predicted)), np.array(baseline).reshape(-1, len(predicted))
    return LeaveOut(given=given, predicted=predicted, people=len(E), refused=refused,
                    rms_mm=dict(zip(predicted, np.sqrt(np.nanmean(E ** 2, axis=0)).tolist())),
                    bias_mm=dict(zip(predicted, np.nanmean(E, axis=0).tolist())),
                    baseline_rms_mm=dict(zip(predicted, np.sqrt((B ** 2).mean(axis=0)).tolist())))


@functools.lru_cache(maxsize=2)
def builtin_measured(side) -> MeasuredModel:
    """The :class:`MeasuredModel` of the built-in model of ``side``, kept for the session (the add-on asks for
    one hand after another; its Jacobian at the mean is computed once)."""
    return MeasuredModel(load_model("builtin", side))


def measured_hand(asked: dict, side="right", source="builtin") -> tuple[MeasuredHand, Reference]:
    """``(the solved hand, its personal reference)`` of the model ``source`` (``"builtin"`` or a ``model.npz``)
    given the columns ``asked`` (column -> mm): what the command and the add-on's operator build."""
    mm = builtin_measured(side) if source in (None, "builtin") else MeasuredModel(load_model(source, side))
    hand = solve(mm, asked)
    return hand, personal_reference(mm.model, mm.ref, hand.z)


def load_model(source, side) -> ShapeModel:
    """The shape model ``source`` names (``"builtin"``, or a ``model.npz``) for hands of ``side``: a model of
    the other side is mirrored (:func:`.shape_model.mirrored`)."""
    from . import builtin, shape_model

    if side not in naming.SIDES:
        raise InputError(f"side must be right or left, not {side!r}")
    model = builtin.load(source, side)
    return model if model.side == side else shape_model.mirrored(model)


# ---------------------------------------------------------------------------------------------- mode labels
# What each column is called in the add-on (its properties, the shape sliders' labels).
COLUMN_LABELS = {"handlength": "hand length", "handbreadth": "hand breadth", "handcircumference": "hand girth",
                 "palmlength": "palm length", "wristcircumference": "wrist girth",
                 "radialestylionlength": "forearm length", "forearmcircumferenceflexed": "forearm girth"}
LABEL_COLUMNS = COLUMNS     # the columns a mode is labelled by
# A mode says what it does when a column's correlation with its coefficient reaches CLEAR_CORRELATION (it
# explains at least a sixth of that column's spread over the model's hands); it is "size" when at least
# SIZE_COLUMNS columns reach SIZE_CORRELATION with the same sign (most columns move together).
CLEAR_CORRELATION = 0.4
SIZE_CORRELATION = 0.5
SIZE_COLUMNS = 4
LABEL_PARTS = 2           # at most this many columns in a label


@dataclass(frozen=True, eq=False)
class ModeLabel:
    """What mode ``index`` (0-based) does: ``label`` (``"size"``, ``"palm length"``, ``"hand breadth vs hand
    length"``, or ``""`` where no column follows it clearly), ``share`` (its fraction of the model's total
    variance) and ``correlations`` (column -> the correlation of the column with the mode's coefficient over
    the model's hands, linearised at the mean)."""

    index: int
    label: str
    share: float
    correlations: dict

    @property
    def title(self) -> str:
        """``"Shape 01 (size)"``: the slider's name (:func:`.naming.shape_key`) with its label."""
        return naming.shape_key(self.index) + (f" ({self.label})" if self.label else "")


def correlations(J) -> np.ndarray:
    """``(k, K)`` the correlation of each column with each mode's coefficient, from the columns' Jacobian ``J
    (k, K)`` per SD: with independent unit coefficients, column c's variance is ``|J_c|^2`` and its covariance
    with ``z_k`` is ``J_ck``."""
    J = np.asarray(J, float)
    norm = np.linalg.norm(J, axis=1, keepdims=True)
    return np.divide(J, norm, out=np.zeros_like(J), where=norm > 0)


def label_of(r: dict) -> str:
    """The label of a mode whose correlations with the columns are ``r`` (column -> correlation)."""
    strong = {c: x for c, x in r.items() if abs(x) >= SIZE_CORRELATION}
    for sign in (1, -1):
        if sum(1 for x in strong.values() if sign * x > 0) >= SIZE_COLUMNS:
            return "size"
    clear = sorted((c for c, x in r.items() if abs(x) >= CLEAR_CORRELATION), key=lambda c: -abs(r[c]))
    if not clear:
        return ""
    first, *rest = clear[:LABEL_PARTS]
    text = COLUMN_LABELS[first]
    for c in rest:
        text += (" & " if np.sign(r[c]) == np.sign(r[first]) else " vs ") + COLUMN_LABELS[c]
    return text


def mode_labels(mm: MeasuredModel) -> tuple:
    """A :class:`ModeLabel` per mode of the model: its correlations with :data:`LABEL_COLUMNS` (the linear
    sensitivity of each column to the mode at the mean hand, :meth:`MeasuredModel.mean_jacobian`)."""
    R = correlations(mm.mean_jacobian(LABEL_COLUMNS))
    shares = mm.model.variances / mm.model.total_variance
    out = []
    for k in range(mm.model.n_modes):
        r = dict(zip(LABEL_COLUMNS, R[:, k].tolist()))
        out.append(ModeLabel(index=k, label=label_of(r), share=float(shares[k]), correlations=r))
    return tuple(out)


def with_labels(model: ShapeModel) -> ShapeModel:
    """The model with its modes' labels kept among its quality figures (``mode_labels``: label, share and
    correlations per mode), so that putting it on a hand computes none (:func:`labels_of`; the built-in
    model carries them, 1-2 s of measurements otherwise)."""
    labels = mode_labels(MeasuredModel(model))
    kept = [{"label": m.label, "share": m.share, "correlations": m.correlations} for m in labels]
    return replace(model, quality={**model.quality, "mode_labels": kept})


def labels_of(model: ShapeModel) -> tuple:
    """The :class:`ModeLabel` of each mode: those the model keeps (:func:`with_labels`), else computed."""
    kept = model.quality.get("mode_labels")
    if kept and len(kept) == model.n_modes:
        return tuple(ModeLabel(index=k, label=str(m["label"]), share=float(m["share"]),
                               correlations={c: float(x) for c, x in m["correlations"].items()})
                     for k, m in enumerate(kept))
    return mode_labels(MeasuredModel(model))
