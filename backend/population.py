"""A population of real people: the reference hand scaled to the measured hands of the ANSUR II survey.

:mod:`.synth` draws every scaling group of a synthetic person independently, so its hands lack the
covariance of real ones (hand length with palm length, breadth with circumference...). Here a person is a set
of the survey's measurements (:data:`FITTED_COLUMNS`): either one of the survey's 6,068 soldiers (Gordon et
al. 2014, NATICK/TR-15/007; ``shared/data/ansur2_hand``, :func:`ansur_people`) or drawn from the survey's
joint distribution (:func:`draw_survey`: one multivariate normal per sex whose means, SDs and correlations,
:data:`SURVEY`, were computed from that file, so nothing here needs the file). The scaling groups the survey
constrains are solved so that :func:`.measure.measure` of the scaled rest-pose reference gives that person's
columns (:func:`subject_scales`); the groups it does not measure (the proportions of each digit and phalanx,
the upper arm) are drawn as :func:`.synth.sample_scales` draws them, with synth's individual surface
variation. ``docs/population.md`` says how well the population and a shape model of it follow the survey, and
why synth and the built-in model do not use it yet (the reference's own proportions).

The scales are those :func:`.synth.sample_scales` returns (scaling-group values and a global scale), applied
to the reference by :func:`.kinematics.bone_scales` and :func:`.skinning.rest_shape`.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from functools import cached_property, lru_cache
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from . import kinematics, measure, naming, skinning, synth
from .anatomy.reference import Reference
from .errors import AnatomicHandError, InputError
from .naming import across, along, thick

SURVEY_CSV = Path(__file__).resolve().parents[2] / "shared" / "data" / "ansur2_hand" / "ansur2_hand.csv"
SEXES = ("male", "female")

# The survey's columns that the scales are solved for: every column measure.py takes, except the forearm's
# largest circumference. The survey took it with the fist clenched and the elbow flexed (the mesh is relaxed),
# and the scaling groups widen the whole forearm by one factor, wrist and belly together, so the survey's
# forearm-to-wrist ratio (its SD 0.05 in log) cannot follow a person's: fitting it would move the wrist.
FITTED_COLUMNS = ("handlength", "handbreadth", "handcircumference", "palmlength", "wristcircumference",
                  "radialestylionlength")
MEASURED_COLUMNS = (*FITTED_COLUMNS, "forearmcircumferenceflexed")

# The survey's fitted columns, per sex: the people, each column's mean and SD (mm) and their correlations (in
# the order of FITTED_COLUMNS), computed from shared/data/ansur2_hand/ansur2_hand.csv (Gordon et al. 2014) by
# survey_statistics (tests/test_population.py checks them against the file). Each column is close to normal
# (skewness 0.06-0.33, excess kurtosis -0.00-0.39 in the file), so a multivariate normal per sex with these
# moments is the survey's joint distribution here (draw_survey).
SURVEY = {
    "male": {"people": 4082,
             "mean": (193.28, 88.26, 212.28, 116.46, 175.92, 267.88),
             "sd": (9.95, 4.39, 10.24, 6.23, 8.96, 15.42),
             "corr": ((1.000, 0.582, 0.590, 0.795, 0.545, 0.674),
                      (0.582, 1.000, 0.922, 0.477, 0.713, 0.373),
                      (0.590, 0.922, 1.000, 0.501, 0.772, 0.372),
                      (0.795, 0.477, 0.501, 1.000, 0.469, 0.610),
                      (0.545, 0.713, 0.772, 0.469, 1.000, 0.371),
                      (0.674, 0.373, 0.372, 0.610, 0.371, 1.000))},
    "female": {"people": 1986,
               "mean": (181.08, 78.15, 186.55, 108.70, 154.79, 241.33),
               "sd": (10.06, 3.84, 8.82, 5.94, 7.83, 15.24),
               "corr": ((1.000, 0.570, 0.562, 0.839, 0.538, 0.688),
                        (0.570, 1.000, 0.893, 0.498, 0.669, 0.433),
                        (0.562, 0.893, 1.000, 0.505, 0.737, 0.443),
                        (0.839, 0.498, 0.505, 1.000, 0.498, 0.656),
                        (0.538, 0.669, 0.737, 0.498, 1.000, 0.435),
                        (0.688, 0.433, 0.443, 0.656, 0.435, 1.000))},
}
# Drawn people stay within this many SDs of their sex's mean (in the Mahalanobis sense): the survey's
# farthest person lies 5.6 SD out, a normal draw of a few hundred rarely passes 4.5.
SURVEY_LIMIT_SD = 5.0

# The factors solved for each person: name -> the scaling groups the factor multiplies ("global" is the global
# scale). A thick hand against a broad one is told apart by the palm's thickness (palm:thick; without it only
# the digits' width told them apart, with half its lever on the ratio, and the survey's people were solved
# with fingers 0.6-1.3 times the reference's width).
SOLVED = {
    "global": (),
    "palm:perp": (across(naming.PALM),),
    "palm:thick": (thick(naming.PALM),),
    "digits:perp": tuple(across(naming.digit(d)) for d in naming.DIGITS),
    "metacarpals:par": tuple(along(naming.metacarpal(d)) for d in naming.DIGITS),
    "digits:par": tuple(along(naming.digit(d)) for d in naming.DIGITS),
    "forearm:par": (along(naming.FOREARM),),
    "forearm:perp": (across(naming.FOREARM),),
}
# The solved factors stay within these bounds (a person needing more is fitted as far as they allow).
FACTOR_BOUNDS = (0.6, 1.6)
# The global scale carries what it can: a solved factor's departure from 1 (in log) costs this many mm of
# residual, which settles the two directions six columns leave free (eight factors) and adds under 0.1 mm.
PRIOR_MM = 1.0
DRAWN_CLIP = (0.75, 1.3)     # the drawn groups are clipped to this
JACOBIAN_STEP = 0.02         # central differences of the Jacobian, in log of a factor
MAX_STEPS = 10               # Gauss-Newton steps per person at most
MAX_POLISH = 20              # least_squares evaluations when a bound stops the steps
STOP_MM = 0.05               # stop when every fitted column is this close to the person's
FIT_TARGET_MM = 1.0          # what issue 21 asks: every fitted column within this of the person's


class SurveyError(AnatomicHandError):
    """The survey's file is absent (a malformed one is an :class:`~.errors.InputError`)."""


# ------------------------------------------------------------------------------------------------ the survey
@dataclass(frozen=True, eq=False)
class Person:
    """A person: ``sex`` ("male" or "female"), ``values`` (column -> mm) and ``subjectid``, the survey's for one
    of its people (:func:`ansur_people`), None for one drawn from its distribution (:func:`draw_survey`)."""

    subjectid: int | None
    sex: str
    values: dict


def check_sex(sex):
    """Refuse a ``sex`` other than male, female or None (both)."""
    if sex is not None and sex not in SEXES:
        raise AnatomicHandError(f"sex must be male, female or None (both), not {sex!r}")


def ansur_people(path=None, sex=None) -> list[Person]:
    """The people of the ANSUR II hand CSV (default :data:`SURVEY_CSV`, the shared folder beside the
    repository), of one ``sex`` or both, in the file's order."""
    check_sex(sex)
    path = Path(SURVEY_CSV if path is None else path)
    if not path.is_file():
        raise SurveyError(f"the ANSUR II survey file {path} is absent: it comes with the shared/ folder "
                          f"(shared/data/ansur2_hand/ansur2_hand.csv beside the repository)")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    missing = [c for c in ("subjectid", "sex", *MEASURED_COLUMNS) if rows and c not in rows[0]]
    if not rows or missing:
        raise InputError(f"{path}: no people, or no column {', '.join(missing)}")
    people = []
    for line, row in enumerate(rows, start=2):
        try:
            values = {k: float(x) for k, x in row.items() if k not in ("subjectid", "sex")}
            people.append(Person(subjectid=int(row["subjectid"]), sex=row["sex"].strip().lower(), values=values))
        except ValueError as e:
            raise InputError(f"{path}, line {line}: {e}") from None
    return [p for p in people if sex is None or p.sex == sex]


def columns(people, names=MEASURED_COLUMNS) -> np.ndarray:
    """``(N, k)`` the columns ``names`` (mm) of ``people``."""
    return np.array([[p.values[c] for c in names] for p in people], float)


def survey_statistics(people) -> dict:
    """What :data:`SURVEY` holds, computed from ``people`` (:func:`ansur_people`): per sex the count, and the
    mean, SD (ddof 1) and correlations of :data:`FITTED_COLUMNS`."""
    out = {}
    for sex in SEXES:
        X = columns([p for p in people if p.sex == sex], FITTED_COLUMNS)
        out[sex] = {"people": len(X), "mean": X.mean(axis=0), "sd": X.std(axis=0, ddof=1),
                    "corr": np.corrcoef(X.T)}
    return out


def _survey_normal(sex) -> tuple[np.ndarray, np.ndarray]:
    """The mean ``(k,)`` and a Cholesky factor ``(k, k)`` of the covariance of ``sex``'s columns (:data:`SURVEY`)."""
    st = SURVEY[sex]
    sd = np.asarray(st["sd"], float)
    return np.asarray(st["mean"], float), np.linalg.cholesky(np.asarray(st["corr"], float) * np.outer(sd, sd))


def _standard_normal(count, dims, rng, matched) -> np.ndarray:
    """``(count, dims)`` standard normal rows, drawn within :data:`SURVEY_LIMIT_SD` of 0; ``matched`` (and more
    rows than dimensions) then makes their sample mean exactly 0 and their sample covariance exactly the
    identity: the draw carries the distribution's first two moments without chance error (the whitening moves
    each row a little, so a matched row may end slightly beyond the limit)."""
    z = rng.standard_normal((count, dims))
    while True:
        far = np.linalg.norm(z, axis=1) > SURVEY_LIMIT_SD
        if not far.any():
            break
        z[far] = rng.standard_normal((int(far.sum()), dims))
    if matched and count > dims:
        z = z - z.mean(axis=0)
        L = np.linalg.cholesky(np.cov(z.T))
        z = np.linalg.solve(L, z.T).T
    return z


def survey_moments(sex=None) -> tuple[np.ndarray, np.ndarray]:
    """The mean ``(k,)`` and covariance ``(k, k)`` of :data:`FITTED_COLUMNS` (mm) of ``sex``'s people, or of
    everyone (men and women in the survey's proportion: the mixture's moments), from :data:`SURVEY`."""
    check_sex(sex)
    parts = []
    for x in (SEXES if sex is None else (sex,)):
        mean, L = _survey_normal(x)
        parts.append((SURVEY[x]["people"], mean, L @ L.T))
    total = sum(n for n, _, _ in parts)
    mean = sum(n * m for n, m, _ in parts) / total
    cov = sum(n * (c + np.outer(m - mean, m - mean)) for n, m, c in parts) / total
    return mean, cov


def against_survey(X, sex=None) -> dict:
    """How the columns ``X (N, len(FITTED_COLUMNS))`` (mm, e.g. measured random hands of a shape model) follow
    the survey's (:func:`survey_moments`): per column the relative error of the mean and of the SD, the
    largest correlation difference with the pair, and whether every figure meets :data:`TARGETS`."""
    X = np.asarray(X, float)
    mean, cov = survey_moments(sex)
    sd = np.sqrt(np.diag(cov))
    corr = cov / np.outer(sd, sd)
    d_mean = X.mean(axis=0) / mean - 1
    d_sd = X.std(axis=0, ddof=1) / sd - 1
    d_corr = np.corrcoef(X.T) - corr
    i, j = np.unravel_index(np.argmax(np.abs(d_corr)), d_corr.shape)
    out = {"group": sex or "pooled", "n": len(X),
           "mean": dict(zip(FITTED_COLUMNS, d_mean.tolist())), "sd": dict(zip(FITTED_COLUMNS, d_sd.tolist())),
           "worst": {"mean": float(np.abs(d_mean).max()), "sd": float(np.abs(d_sd).max()),
                     "corr": float(np.abs(d_corr).max()), "corr_pair": [FITTED_COLUMNS[i], FITTED_COLUMNS[j]]}}
    out["meets_targets"] = all(out["worst"][k] <= TARGETS[k] for k in TARGETS)
    return out


def draw_survey(count, rng, sex=None, matched=True) -> list[Person]:
    """``count`` people drawn from the survey's joint distribution (:data:`SURVEY`, no file needed), men and
    women in the survey's proportion unless ``sex`` is given, in random order. With ``matched`` (the default)
    each sex's group has exactly the survey's means, SDs and correlations (:func:`_standard_normal`), and the
    sexes are split in the survey's proportion (rounded); without it every person is an independent draw, the
    sex included."""
    check_sex(sex)
    count = int(count)
    if count < 0:
        raise AnatomicHandError(f"a population needs a count of at least 0 people, not {count}")
    rng = np.random.default_rng(rng)
    share = SURVEY["male"]["people"] / sum(SURVEY[x]["people"] for x in SEXES)
    if sex is not None:
        sexes = [sex] * count
    elif matched:
        men = int(round(count * share))
        sexes = ["male"] * men + ["female"] * (count - men)
    else:
        sexes = ["male" if rng.random() < share else "female" for _ in range(count)]
    people = [None] * count
    for x in SEXES:
        mine = [k for k, y in enumerate(sexes) if y == x]
        if not mine:
            continue
        mean, L = _survey_normal(x)
        values = mean + _standard_normal(len(mine), len(mean), rng, matched) @ L.T
        for k, v in zip(mine, values):
            people[k] = Person(subjectid=None, sex=x, values=dict(zip(FITTED_COLUMNS, v.tolist())))
    return [people[k] for k in rng.permutation(count)]


def draw_person(rng, sex=None) -> Person:
    """One person drawn from the survey's distribution (:func:`draw_survey`; of either sex, in the survey's
    proportion, unless ``sex`` is given)."""
    return draw_survey(1, rng, sex, matched=False)[0]


# ------------------------------------------------------------------------------------------ the scale solver
@dataclass(frozen=True, eq=False)
class ScaleSolver:
    """What every person's fit on one reference shares: the skin binding and the Jacobian of the fitted
    columns at the reference (its measurements take the joint-centre regressors :func:`.measure.regressors`
    keeps per reference, so a measurement takes about 12 ms)."""

    ref: Reference

    @cached_property
    def binding(self):
        return self.ref.binding

    def points(self, vertices) -> measure.HandPoints:
        """:func:`.measure.points_from_topology` of a skin in the reference topology (its regressors are
        computed once per reference)."""
        return measure.points_from_topology(vertices, self.ref)

    def measure(self, vertices, forearm_largest=True) -> dict:
        """The survey's columns (mm) of a skin in the reference topology, as :func:`.measure.measure` takes them
        (without the forearm's largest circumference unless ``forearm_largest``: a fifth of the time)."""
        return measure.measure_points(vertices, self.ref.skin_faces, self.points(vertices),
                                      forearm_largest=forearm_largest, one_piece=True).values

    def rest_shape(self, rest, groups, global_scale) -> skinning.RestShape:
        """The unscaled rest skin ``rest (n, 3)`` given the scaling-group values and global scale."""
        skel = self.ref.skeleton
        return skinning.rest_shape(skel, self.binding, rest, kinematics.bone_scales(skel, groups), global_scale)

    def fitted(self, rest, groups, global_scale) -> np.ndarray:
        """``(len(FITTED_COLUMNS),)`` the fitted columns (mm) of the scaled rest skin."""
        values = self.measure(self.rest_shape(rest, groups, global_scale).vertices, forearm_largest=False)
        return np.array([values[c] for c in FITTED_COLUMNS])

    @cached_property
    def reference_columns(self) -> np.ndarray:
        """The fitted columns (mm) of the reference itself."""
        return self.fitted(self.ref.skin_vertices, {}, 1.0)

    def first_guess(self, target) -> np.ndarray:
        """The log factors that the linearised columns (:attr:`jacobian`, about the reference) say give
        ``target (len(FITTED_COLUMNS),)`` mm, with the prior of :func:`subject_scales`."""
        n = len(SOLVED)
        prior = PRIOR_MM * np.eye(n)[1:]
        A = np.vstack([target[:, None] * self.jacobian, prior])
        b = np.concatenate([target * np.log(target / self.reference_columns), np.zeros(n - 1)])
        return np.clip(np.linalg.lstsq(A, b, rcond=None)[0], *np.log(FACTOR_BOUNDS))

    @cached_property
    def jacobian(self) -> np.ndarray:
        """``(len(FITTED_COLUMNS), len(SOLVED))`` d log(column) / d log(factor) at the reference, by central
        differences. The columns are nearly homogeneous in the factors, so times a person's target (mm) it is
        the Jacobian of every fit."""
        rest = self.ref.skin_vertices
        J = np.zeros((len(FITTED_COLUMNS), len(SOLVED)))
        for k in range(len(SOLVED)):
            step = np.zeros(len(SOLVED))
            step[k] = JACOBIAN_STEP
            up = self.fitted(rest, *compose({}, step))
            down = self.fitted(rest, *compose({}, -step))
            J[:, k] = (np.log(up) - np.log(down)) / (2 * JACOBIAN_STEP)
        return J


@lru_cache(maxsize=4)
def solver_for(ref: Reference) -> ScaleSolver:
    """The :class:`ScaleSolver` of ``ref``, set up once per reference in a process (1 s)."""
    return ScaleSolver(ref)


def compose(drawn: dict, log_factors) -> tuple[dict, float]:
    """``(scaling-group values, global scale)``: the drawn group values times the solved factors
    (``log_factors``, in the order of :data:`SOLVED`). The upper arm's width, which no column measures,
    follows the forearm's."""
    groups = dict(drawn)
    factors = dict(zip(SOLVED, np.exp(np.asarray(log_factors, float))))
    for name, members in SOLVED.items():
        for g in members:
            groups[g] = groups.get(g, 1.0) * factors[name]
    groups[across(naming.UPPER_ARM)] = groups.get(across(naming.UPPER_ARM), 1.0) * factors["forearm:perp"]
    return {k: float(x) for k, x in groups.items()}, float(factors["global"])


def draw_unmeasured(rng) -> dict:
    """The scaling groups the survey does not constrain, drawn with :data:`.synth.VARIATION`'s spreads (as
    :func:`.synth.sample_scales` draws them): each digit's length, width and metacarpal apart from the
    others, each phalanx apart from its digit, the upper arm's width. Values about 1, clipped to
    :data:`DRAWN_CLIP`."""
    sd = synth.VARIATION
    v = {}
    for d in naming.DIGITS:
        v[along(naming.digit(d))] = rng.normal(1, sd["digit:par"])
        v[across(naming.digit(d))] = rng.normal(1, sd["digit:perp"])
        v[along(naming.metacarpal(d))] = rng.normal(1, sd["metacarpal:par"])
        for p in naming.phalanges(d):
            v[along(p)] = rng.normal(1, sd["phalanx:par"])
    v[across(naming.UPPER_ARM)] = rng.normal(1, sd["upper_arm:perp"])
    return {k: float(np.clip(x, *DRAWN_CLIP)) for k, x in v.items()}


@dataclass(frozen=True, eq=False)
class SubjectScales:
    """One person's scales: ``groups`` (scaling group -> value) and ``global_scale``, what
    :func:`.kinematics.bone_scales` and :func:`.skinning.rest_shape` take; ``target`` and ``measured``
    (fitted column -> mm), the person's and the scaled reference's; ``factors`` (:data:`SOLVED` name -> the
    solved factor)."""

    groups: dict
    global_scale: float
    target: dict
    measured: dict
    factors: dict

    @property
    def residual_mm(self) -> float:
        """The largest difference between a fitted column and the person's (mm)."""
        return max(abs(self.measured[c] - self.target[c]) for c in self.target)


def subject_scales(ref: Reference, person: Person, rng=None, rest=None, solver: ScaleSolver | None = None
                   ) -> SubjectScales:
    """The scales that give the rest skin ``rest (n, 3)`` (unscaled, in the reference topology; the reference's
    own by default) the person's :data:`FITTED_COLUMNS` when scaled: the :data:`SOLVED` factors on top of the
    unmeasured groups drawn with ``rng`` (:func:`draw_unmeasured`).

    Gauss-Newton steps on the residuals (mm) of the fitted columns and a small pull of each factor towards 1
    (:data:`PRIOR_MM`), with the fixed Jacobian :attr:`ScaleSolver.jacobian` scaled to the person's size, from
    the linearised solution (:meth:`ScaleSolver.first_guess`), until every column is within
    :data:`STOP_MM` (three to five measurements). Where a factor reaches :data:`FACTOR_BOUNDS` (a palm much
    thinner for its breadth than the reference's, docs/population.md) ``scipy.optimize.least_squares`` finds
    the best fit within them. ``solver`` defaults to the reference's own (:func:`solver_for`)."""
    solver = solver or solver_for(ref)
    rng = np.random.default_rng(rng)
    rest = ref.skin_vertices if rest is None else np.asarray(rest, float)
    target = np.array([person.values[c] for c in FITTED_COLUMNS])
    drawn = draw_unmeasured(rng)
    n = len(SOLVED)
    prior = PRIOR_MM * np.eye(n)[1:]                   # the global scale is free
    A = np.vstack([target[:, None] * solver.jacobian, prior])
    bounds = np.log(FACTOR_BOUNDS)
    x = solver.first_guess(target)

    def residuals(x):
        return np.concatenate([solver.fitted(rest, *compose(drawn, x)) - target, prior @ x])

    for _ in range(MAX_STEPS):
        r = residuals(x)
        if np.abs(r[:len(target)]).max() < STOP_MM:
            break
        x = np.clip(x - np.linalg.lstsq(A, r, rcond=None)[0], *bounds)
    else:       # a factor at its bound: the best compromise within the bounds
        fit = least_squares(residuals, x, jac=lambda _x: A, bounds=bounds, method="trf", max_nfev=MAX_POLISH)
        x, r = fit.x, fit.fun
    measured = r[:len(target)] + target
    groups, g = compose(drawn, x)
    return SubjectScales(groups=groups, global_scale=g, target=dict(zip(FITTED_COLUMNS, target.tolist())),
                         measured=dict(zip(FITTED_COLUMNS, measured.tolist())),
                         factors=dict(zip(SOLVED, np.exp(x).tolist())))


# ----------------------------------------------------------------------------------------------- population
@dataclass(frozen=True, eq=False)
class ScaledPerson:
    """One person of the population: the survey's ``person``, the solved ``scales`` and the rest-pose
    ``shape`` (:class:`~.skinning.RestShape`, reference topology, with the individual surface variation)."""

    person: Person
    scales: SubjectScales
    shape: skinning.RestShape


# Issue 21's targets for a population against the survey: the relative error of each column's mean and SD,
# and the difference of every pairwise correlation (pooled and per sex).
TARGETS = {"mean": 0.01, "sd": 0.10, "corr": 0.10}


def discrepancy(X, Y) -> dict:
    """The worst relative mean and SD errors and the worst correlation difference of the columns of
    ``X (N, k)`` against those of ``Y (M, k)`` (mm)."""
    return {"mean": float(np.abs(X.mean(axis=0) / Y.mean(axis=0) - 1).max()),
            "sd": float(np.abs(X.std(axis=0, ddof=1) / Y.std(axis=0, ddof=1) - 1).max()),
            "corr": float(np.abs(np.corrcoef(X.T) - np.corrcoef(Y.T)).max())}


def representativeness(pick, values, sexes) -> float:
    """How far the people ``pick`` (indices) are from all the people (``values (M, k)`` mm, ``sexes (M,)``),
    in units of :data:`TARGETS` (1 = the worst figure at its target), pooled and per sex (a sex with fewer
    than 3 picked is left out)."""
    worst = 0.0
    for sex in (None, *SEXES):
        every = np.ones(len(sexes), bool) if sex is None else sexes == sex
        mine = pick[every[pick]]
        if len(mine) >= 3:
            worst = max(worst, *(v / TARGETS[k] for k, v in discrepancy(values[mine], values[every]).items()))
    return worst


def draw_people(count, rng, sex=None, people=None, tries=1) -> list[Person]:
    """``count`` people of the survey (of ``sex``, or men and women as in the survey), without replacement
    while the survey has enough. With ``tries`` > 1, the most representative of that many random draws
    (:func:`representativeness`): a small population whose chance draw would miss the survey's spread."""
    check_sex(sex)
    people = ansur_people(sex=sex) if people is None else [p for p in people if sex is None or p.sex == sex]
    count = int(count)
    if count < 0:
        raise AnatomicHandError(f"a population needs a count of at least 0 people, not {count}")
    values, sexes = columns(people), np.array([p.sex for p in people])
    best, best_score = None, np.inf
    for _ in range(max(int(tries), 1)):
        pick = rng.choice(len(people), count, replace=count > len(people))
        score = representativeness(pick, values, sexes) if tries > 1 else 0.0
        if score < best_score:
            best, best_score = pick, score
    return [people[k] for k in best]


def subjects(ref: Reference, count, rng, sex=None, people=None, tries=1) -> list[ScaledPerson]:
    """``count`` people, each fitted (:func:`subject_scales`, on the reference's skin with
    :func:`.synth.surface_variation`) and scaled into its rest shape. The people are drawn from the survey's
    distribution (:func:`draw_survey`, moment-matched) unless ``people`` (e.g. :func:`ansur_people`) are given,
    from which they are drawn by :func:`draw_people` (with ``tries``)."""
    if people is None and tries > 1:
        raise AnatomicHandError("tries chooses among draws of the survey's own people: give people "
                                "(population.ansur_people()), or leave tries at 1 (the distribution's draws are "
                                "moment-matched)")
    rng = np.random.default_rng(rng)
    solver = solver_for(ref)
    drawn = draw_survey(count, rng, sex) if people is None else draw_people(count, rng, sex, people, tries)
    out = []
    for person in drawn:
        rest = ref.skin_vertices + synth.surface_variation(ref, rng)
        scales = subject_scales(ref, person, rng, rest=rest, solver=solver)
        out.append(ScaledPerson(person=person, scales=scales,
                                shape=solver.rest_shape(rest, scales.groups, scales.global_scale)))
    return out


def population(ref: Reference, count, rng, sex=None, people=None, tries=1) -> list[skinning.RestShape]:
    """Rest-pose shapes (:class:`~.skinning.RestShape`, reference topology, what :func:`.shape_model.build`
    takes) of ``count`` people (:func:`subjects`): the pose-normalised shapes a perfect fit of their scans
    would give, as :func:`.synth.population` returns them for its independent draws."""
    return [s.shape for s in subjects(ref, count, rng, sex, people, tries)]
