"""The survey population (backend/population.py): the ANSUR II file read, the scales that reproduce a person's
measurements, and a small population whose correlations follow the survey's."""
from __future__ import annotations

import numpy as np
import pytest

from anatomic_hand.backend import kinematics, measure, skinning
from anatomic_hand.backend import population as P
from anatomic_hand.backend.errors import AnatomicHandError
from conftest import SHARED

ANSUR = SHARED / "data" / "ansur2_hand" / "ansur2_hand.csv"
# the survey's people (shared/data/ansur2_hand/README.md)
SURVEY_MEN, SURVEY_WOMEN = 4082, 1986
POPULATION_SEED = 2121
POPULATION_COUNT = 30
CORRELATION_TOLERANCE = 0.25


@pytest.fixture(scope="module")
def survey():
    if not ANSUR.is_file():
        pytest.skip(f"the shared ANSUR II survey is absent ({ANSUR}); it comes with the shared/ folder")
    return P.ansur_people()


@pytest.fixture(scope="module")
def solver(ref):
    return P.ScaleSolver(ref)


@pytest.fixture(scope="module")
def subjects(ref, survey):
    return P.subjects(ref, POPULATION_COUNT, POPULATION_SEED, people=survey)


def test_survey_is_read(survey):
    assert len(survey) == SURVEY_MEN + SURVEY_WOMEN
    assert sum(p.sex == "male" for p in survey) == SURVEY_MEN
    women = P.ansur_people(sex="female")
    assert len(women) == SURVEY_WOMEN and {p.sex for p in women} == {"female"}
    assert set(P.MEASURED_COLUMNS) <= set(survey[0].values)


def test_absent_survey_names_its_path(tmp_path):
    missing = tmp_path / "nowhere" / "ansur2_hand.csv"
    with pytest.raises(P.SurveyError, match="nowhere"):
        P.ansur_people(missing)


def test_bad_sex_is_refused():
    with pytest.raises(AnatomicHandError, match="sex"):
        P.ansur_people(sex="m")


def test_survey_table_is_the_survey(survey):
    """population.SURVEY (what every synthetic person is drawn from) holds the file's figures."""
    stats = P.survey_statistics(survey)
    for sex in P.SEXES:
        assert P.SURVEY[sex]["people"] == stats[sex]["people"]
        assert np.allclose(P.SURVEY[sex]["mean"], stats[sex]["mean"], atol=0.006)
        assert np.allclose(P.SURVEY[sex]["sd"], stats[sex]["sd"], atol=0.006)
        assert np.allclose(P.SURVEY[sex]["corr"], stats[sex]["corr"], atol=0.0006)


def test_drawn_people_carry_the_survey_moments():
    """A matched draw has each sex's means, SDs and correlations exactly, in the survey's proportion; an
    unmatched one is random, and a person is one of either sex."""
    people = P.draw_survey(60, 4)
    men = [p for p in people if p.sex == "male"]
    assert len(men) == round(60 * 4082 / 6068) and len(people) == 60
    for sex in P.SEXES:
        X = P.columns([p for p in people if p.sex == sex], P.FITTED_COLUMNS)
        assert np.allclose(X.mean(axis=0), P.SURVEY[sex]["mean"], atol=1e-9)
        assert np.allclose(X.std(axis=0, ddof=1), P.SURVEY[sex]["sd"], atol=1e-9)
        assert np.allclose(np.corrcoef(X.T), P.SURVEY[sex]["corr"], atol=1e-9)
    women = P.draw_survey(10, 5, sex="female", matched=False)
    assert {p.sex for p in women} == {"female"} and all(p.subjectid is None for p in women)
    assert P.draw_survey(10, 5, matched=False)[0].values != P.draw_survey(10, 6, matched=False)[0].values
    assert {P.draw_person(k).sex for k in range(30)} == set(P.SEXES)
    with pytest.raises(AnatomicHandError, match="count"):
        P.draw_survey(-1, 0)


def test_people_drawn_without_replacement(survey):
    rng = np.random.default_rng(0)
    drawn = P.draw_people(200, rng, people=survey)
    assert len({p.subjectid for p in drawn}) == 200
    assert {p.sex for p in P.draw_people(20, rng, sex="female", people=survey)} == {"female"}


def test_fast_measure_is_measure(ref, solver):
    """The solver's measurement (stored regressors) gives what measure.measure gives on the same skin."""
    groups = {"palm:perp": 1.1, "digit3:par": 0.9, "forearm:perp": 1.05}
    v = solver.rest_shape(ref.skin_vertices, groups, 1.03).vertices
    fast = solver.measure(v)
    full = measure.measure(v, ref.skin_faces, side="right").values
    assert fast.keys() == full.keys()
    for k in full:
        assert fast[k] == pytest.approx(full[k], abs=1e-6)


def extreme_people(survey) -> list:
    """A short woman, a tall man, the one with the thinnest palm for its breadth, and a middle one."""
    X = P.columns(survey)
    length, ratio = X[:, 0], X[:, 2] / X[:, 1]
    women = np.array([p.sex == "female" for p in survey])
    pick = [np.flatnonzero(women)[np.argmin(length[women])], int(np.argmax(length)),
            int(np.argsort(ratio)[len(ratio) // 100]), int(np.argsort(length)[len(length) // 2])]
    return [survey[k] for k in pick]


def test_subject_scales_reproduce_people(ref, survey, solver):
    rng = np.random.default_rng(7)
    for person in extreme_people(survey):
        sc = P.subject_scales(ref, person, rng, solver=solver)
        assert sc.residual_mm < P.FIT_TARGET_MM, (person, sc.measured)
        kinematics.bone_scales(ref.skeleton, sc.groups)          # the groups synth applies, all known
    # measured the public way, on the rest shape synth's scaling gives
    v = skinning.rest_shape(ref.skeleton, ref.binding, ref.skin_vertices,
                            kinematics.bone_scales(ref.skeleton, sc.groups), sc.global_scale).vertices
    values = measure.measure(v, ref.skin_faces, side="right").values
    for c in P.FITTED_COLUMNS:
        assert values[c] == pytest.approx(person.values[c], abs=P.FIT_TARGET_MM)


def test_population_follows_the_survey(ref, survey, solver, subjects):
    assert all(s.scales.residual_mm < P.FIT_TARGET_MM for s in subjects)
    assert all(s.shape.vertices.shape == ref.skin_vertices.shape for s in subjects)
    names = list(P.MEASURED_COLUMNS)
    got = np.array([[m[c] for c in names] for m in map(solver.measure, (s.shape.vertices for s in subjects))])
    want = P.columns(survey)
    for a, b in (("handlength", "palmlength"), ("handbreadth", "handcircumference"),
                 ("handlength", "handbreadth")):
        i, j = names.index(a), names.index(b)
        r_got, r_want = np.corrcoef(got[:, i], got[:, j])[0, 1], np.corrcoef(want[:, i], want[:, j])[0, 1]
        assert abs(r_got - r_want) < CORRELATION_TOLERANCE, (a, b, r_got, r_want)


def test_scales_are_reproducible(ref, survey, solver):
    a = P.subject_scales(ref, survey[0], 5, solver=solver)
    b = P.subject_scales(ref, survey[0], 5, solver=solver)
    assert a.groups == b.groups and a.global_scale == b.global_scale


def test_population_gives_rest_shapes(ref):
    shapes = P.population(ref, 1, 5)           # from the survey's distribution: no file needed
    assert len(shapes) == 1 and isinstance(shapes[0], skinning.RestShape)
    assert shapes[0].vertices.shape == ref.skin_vertices.shape


def test_representative_draw(survey):
    """The best of many draws lies closer to the survey than a single draw."""
    values, sexes = P.columns(survey), np.array([p.sex for p in survey])
    index = {p.subjectid: k for k, p in enumerate(survey)}

    def score(people):
        return P.representativeness(np.array([index[p.subjectid] for p in people]), values, sexes)

    rng = np.random.default_rng(3)
    single = np.median([score(P.draw_people(100, rng, people=survey)) for _ in range(5)])
    best = score(P.draw_people(100, rng, people=survey, tries=200))
    assert best < single


def test_the_survey_against_itself_and_a_model_against_the_survey(ref, survey):
    """against_survey of the survey's own columns is nil; model_report.survey_check measures a model's random
    hands against it, and passes over a model of another topology."""
    from dataclasses import replace

    from anatomic_hand.backend import model_report, shape_model

    worst = P.against_survey(P.columns(survey, P.FITTED_COLUMNS))["worst"]
    assert worst["mean"] < 1e-3 and worst["sd"] < 1e-3 and worst["corr"] < 1e-3
    men = P.against_survey(P.columns([p for p in survey if p.sex == "male"], P.FITTED_COLUMNS), "male")
    assert men["meets_targets"] and men["group"] == "male"
    model = shape_model.build(P.population(ref, 14, 3), ref.skin_faces, ref.skeleton.names, quality=False)
    check = model_report.survey_check(model, samples=40)
    assert check["n"] == 40 and set(check["mean"]) == set(P.FITTED_COLUMNS)
    assert check["worst"]["mean"] < 0.03                # 14 people of the survey's means, 40 random hands
    assert model_report.survey_check(replace(model, mean=model.mean[:-1])) is None
