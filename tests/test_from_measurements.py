"""A hand from measurements (issue 21): the columns of the model's hands as measure.py takes them, the most
likely hand within 1 mm of what was asked, refusals by name, the command's reference layout, survey people
predicted from hand length and breadth, and the sliders' labels."""
import json
import subprocess
import sys

import numpy as np
import pytest

from anatomic_hand.backend import cli, measure, population, shape_model
from anatomic_hand.backend import from_measurements as fm
from anatomic_hand.backend.errors import InputError


@pytest.fixture(scope="module")
def measured():
    """The built-in model with its measuring set-up (kept for the session, as the add-on keeps it)."""
    return fm.builtin_measured("right")


def test_columns_are_those_measure_takes(measured):
    z = shape_model.sample(measured.model, 1, 3)[0]
    v = measured.model.instance(z)
    expect = measured.solver.measure(v)
    got = measured.columns(z)
    assert set(expect) == set(fm.COLUMNS)
    assert np.allclose(got, [expect[c] for c in fm.COLUMNS], atol=1e-9)


def test_the_jacobian_is_the_columns_slope(measured):
    # the forearm's largest circumference is differentiated at its level (one section): the same slope as
    # the 16-level search gives, mode by mode
    rows = measured.mean_jacobian(["forearmcircumferenceflexed", "handlength"])
    for k in range(2):
        step = np.zeros(measured.model.n_modes)
        step[k] = fm.STEP_SD
        slope = (measured.columns(step) - measured.columns(-step)) / (2 * fm.STEP_SD)
        # (to 1e-4 of it: a step may move the largest section to the next level)
        assert np.allclose(rows[:, k], slope[[fm.COLUMNS.index("forearmcircumferenceflexed"), 0]], rtol=1e-4,
                           atol=1e-6)


def test_a_model_hand_comes_back_from_all_its_columns(measured):
    z_true = shape_model.sample(measured.model, 1, 11, n_modes=8)[0]
    names = fm.COLUMNS[:5]              # the hand's own columns (the forearm's search costs ten times more)
    asked = dict(zip(names, measured.columns(z_true, names).tolist()))
    hand = fm.solve(measured, asked)
    assert hand.residual_mm < fm.TARGET_MM and set(hand.measured) == set(fm.COLUMNS)
    # the most likely hand with these columns is no farther from the mean than the hand that has them
    assert hand.norm_sd <= np.linalg.norm(z_true) + 0.05
    # ... and, being the conditional mean, lies in the row space of the columns' Jacobian there
    J = measured.jacobian(hand.z, list(asked))
    inside = J.T @ np.linalg.lstsq(J.T, hand.z, rcond=None)[0]
    assert np.linalg.norm(hand.z - inside) < 0.05 * hand.norm_sd


def test_documents_are_read_and_refused_by_name():
    assert fm.parse_measurements({"handlength": 190, "handbreadth": 85.5}) == {"handlength": 190.0,
                                                                                "handbreadth": 85.5}
    # what anatomic-hand measure writes is a measurements file too; units in cm are turned into mm
    assert fm.parse_measurements({"units": "mm", "measurements": {"palmlength": 110}, "notes": []}) == {
        "palmlength": 110.0}
    assert fm.parse_measurements({"units": "cm", "handlength": 19}) == {"handlength": 190.0}
    for doc, text in (({"handlenght": 190}, "known ones are handlength, handbreadth"),
                      ({"stature": 1800}, "standing height"),
                      ({"handlength": -190}, "must be a positive length"),
                      ({"handlength": 0}, "must be a positive length"),
                      ({"handlength": "190"}, "expected a number"),
                      ({"handlength": True}, "expected a number"),
                      ({"units": "inch", "handlength": 7}, "expected mm, cm or m"),
                      ({}, "no measurements"), ([190], "expected an object")):
        with pytest.raises(InputError, match=text):
            fm.parse_measurements(doc, "m.json")


def test_what_no_hand_of_the_model_has_is_refused(measured):
    with pytest.raises(fm.MeasurementsError, match=r"handlength 1900 mm is beyond any hand .* units"):
        fm.solve(measured, {"handlength": 1900})
    # a long hand with a short palm: each column alone is a hand, together none
    with pytest.raises(fm.MeasurementsError, match=r"together.*handlength \d\.\d SD above its mean, palmlength "
                                                   r"\d\.\d SD below"):
        fm.solve(measured, {"handlength": 235, "palmlength": 92})


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "anatomic_hand.cli", *map(str, args)], capture_output=True,
                          text=True)


def test_the_command_writes_a_personal_hand_within_1_mm(measured, tmp_path):
    from anatomic_hand.backend.reference_files import read_reference

    asked = {"handlength": 201.0, "handbreadth": 90.0, "wristcircumference": 172.0}
    (tmp_path / "m.json").write_text(json.dumps(asked))
    r = _cli("from-measurements", tmp_path / "m.json", "--out", tmp_path / "hand")
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "hand" / "measurements.json").read_text())
    assert doc["asked"] == asked and len(doc["coefficients"]) == measured.model.n_modes
    assert all(abs(doc["difference_mm"][c]) < fm.TARGET_MM for c in asked)
    # the folder is a reference every command takes (--reference DIR), and measures what was asked
    ref, grids = read_reference(tmp_path / "hand")
    assert ref.side == "right" and len(grids) and ref.weights.shape[0] == len(ref.skin_vertices)
    got = measure.measure(ref.skin_vertices, ref.skin_faces).values
    for c, x in asked.items():
        assert abs(got[c] - x) < fm.TARGET_MM, (c, got[c], x)
    # its skeleton is the shape's own, wrist where the reference has it, and its bones sit in its skin
    wrist = ref.skeleton.bone("wrist")
    assert np.allclose(ref.skeleton.heads[wrist], measured.ref.skeleton.heads[wrist])
    assert np.abs(ref.skeleton.heads - measured.ref.skeleton.heads).max() > 2.0
    from anatomic_hand.backend import geometry

    assert geometry.points_inside(ref.skeleton.heads[1:], ref.skin_vertices, ref.skin_faces).mean() > 0.9


def test_a_personal_hand_s_presets_are_fitted_to_its_skin(tmp_path):
    """A survey man's hand from his hand length and breadth (205 and 92 mm): with the presets as designed for
    the built-in hand its Fist pushes a fingertip 1.4 mm into the palm; the folder's presets.json holds the
    presets fitted to its own skin, which meet the limits. A survey woman's long narrow hand (217 and 75 mm),
    whose fingertips no Fist brings near the palm, gets a warning that says so."""
    from anatomic_hand.backend import preset_fit
    from anatomic_hand.backend.control_drivers import Tuning
    from anatomic_hand.backend.reference_files import read_presets, read_reference

    (tmp_path / "m.json").write_text(json.dumps({"handlength": 205.0, "handbreadth": 92.0}))
    r = _cli("from-measurements", tmp_path / "m.json", "--out", tmp_path / "hand")
    assert r.returncode == 0 and "warning" not in r.stderr, r.stderr
    ref, _ = read_reference(tmp_path / "hand")
    tuning = read_presets(tmp_path / "hand")
    assert tuning != Tuning()
    hand = preset_fit.Hand(ref.skeleton, ref.skin_vertices, ref.skin_faces, ref.weights)
    assert not preset_fit.meets("fist", hand.measure(preset_fit.MEASURED["fist"], Tuning()))
    for name, values in preset_fit.MEASURED.items():
        assert preset_fit.meets(name, hand.measure(values, tuning)), name
    (tmp_path / "w.json").write_text(json.dumps({"handlength": 217.0, "handbreadth": 75.0}))
    r = _cli("from-measurements", tmp_path / "w.json", "--out", tmp_path / "long")
    # (the fingers curl past the designed full curl, up to their ranges, and some still fall short)
    assert r.returncode == 0 and "warning: in the Fist preset the " in r.stderr, r.stderr
    assert "'s tip " in r.stderr and "from the palm (limit 5)" in r.stderr
    assert (tmp_path / "long" / "presets.json").is_file()


@pytest.mark.parametrize("doc, text", [
    ({"handlength": 190, "wristcirc": 170}, "unknown measurement 'wristcirc'; the known ones are handlength"),
    ({"handlength": 1900}, "beyond any hand"),
    ({"handlength": 235, "palmlength": 92}, "no hand of this shape model has these measurements together"),
])
def test_the_command_refuses_with_one_line_and_writes_nothing(tmp_path, capsys, doc, text):
    (tmp_path / "m.json").write_text(json.dumps(doc))
    assert cli.main(["from-measurements", str(tmp_path / "m.json"), "--out", str(tmp_path / "hand")]) == 2
    err = capsys.readouterr().err
    assert text in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]       # no folder, no partial one


def test_the_command_keeps_a_folder_it_did_not_write(tmp_path, capsys):
    (tmp_path / "m.json").write_text(json.dumps({"handlength": 190}))
    (tmp_path / "hand").mkdir()
    (tmp_path / "hand" / "notes.txt").write_text("mine")
    assert cli.main(["from-measurements", str(tmp_path / "m.json"), "--out", str(tmp_path / "hand")]) == 2
    assert "did not write" in capsys.readouterr().err
    assert [p.name for p in (tmp_path / "hand").iterdir()] == ["notes.txt"]


LEAVE_OUT_PEOPLE = 24        # tools/eval_measurements.py --people 200 gives the figures of docs/measure.md


def test_survey_people_from_hand_length_and_breadth(measured):
    try:
        survey = population.ansur_people()
    except population.SurveyError as e:
        pytest.skip(f"the ANSUR II survey is absent: {e}")
    rng = np.random.default_rng(21)
    people = [survey[k] for k in rng.choice(len(survey), LEAVE_OUT_PEOPLE, replace=False)]
    res = fm.leave_out(measured, people, survey=survey)
    print({c: (round(res.rms_mm[c], 1), round(res.baseline_rms_mm[c], 1)) for c in res.predicted})
    assert res.people == LEAVE_OUT_PEOPLE and res.refused == 0
    # the breadth tells the circumferences far better than the hand length's scaling does ...
    for c in ("handcircumference", "wristcircumference"):
        assert res.rms_mm[c] < 0.9 * res.baseline_rms_mm[c], c
    # The lengths are reported, not asserted: the built-in model of synth's hands has the reference's palm and
    # forearm proportions, which the survey's people do not (palm length 6 mm short on average; a model of
    # survey people predicts them as well as the scaled survey mean, docs/measure.md); nor the forearm's
    # circumference, the survey's flexed one against the model's relaxed forearm.


# ------------------------------------------------------------------------------------------ slider labels
def test_labels_say_what_a_mode_moves():
    assert fm.label_of({c: 0.7 for c in fm.COLUMNS}) == "size"
    assert fm.label_of({c: -0.6 for c in fm.COLUMNS}) == "size"
    assert fm.label_of({"handlength": 0.1, "palmlength": 0.8, "handbreadth": 0.3}) == "palm length"
    assert fm.label_of({"handbreadth": 0.6, "handcircumference": 0.5}) == "hand breadth & hand girth"
    assert fm.label_of({"handlength": -0.45, "palmlength": 0.7, "wristcircumference": 0.41}) == \
        "palm length vs hand length"
    assert fm.label_of({c: 0.2 for c in fm.COLUMNS}) == ""
    J = np.array([[3.0, 4.0], [0.0, 2.0], [0.0, 0.0]])
    assert np.allclose(fm.correlations(J), [[0.6, 0.8], [0.0, 1.0], [0.0, 0.0]])


def test_the_builtin_models_labels(measured):
    labels = fm.mode_labels(measured)
    assert [m.index for m in labels] == list(range(measured.model.n_modes))
    assert labels[0].label == "size" and labels[0].title == "Shape 01 (size)"
    shares = np.array([m.share for m in labels])
    assert np.all(np.diff(shares) <= 1e-12) and shares.sum() <= 1 + 1e-9
    for m in labels:
        assert all(-1 - 1e-9 <= r <= 1 + 1e-9 for r in m.correlations.values())
        assert m.label == fm.label_of(m.correlations)
