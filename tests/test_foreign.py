"""Registration on a hand of another family (issue 20's yardstick, the small version of tools/eval_foreign.py):
the shared MakeHuman hand posed by its own skeleton and weights, scanned, fitted from the three initialisation
landmarks, against its own landmarks carried by its own skinning."""
import json

import numpy as np
import pytest

from conftest import MAKEHUMAN, makehuman_or_skip

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def hand():
    from anatomic_hand.backend import foreign

    h = foreign.makehuman(MAKEHUMAN)
    return makehuman_or_skip(h)


def test_posing_by_its_own_weights_keeps_the_landmarks_on_the_skin(hand):
    from anatomic_hand.backend import foreign, geometry

    rng = np.random.default_rng(4)
    v, heads, tails = foreign.posed(hand, foreign.random_angles(rng))
    rest = hand.landmarks_on(hand.vertices)
    assert max(np.linalg.norm(rest[k] - p) for k, p in
               json.loads((MAKEHUMAN / "right_hand_landmarks.json").read_text())["landmarks"].items()) < 1.0
    lms = hand.landmarks_on(v)
    _, d, _, _ = geometry.MeshQuery(v, hand.faces).closest(np.array(list(lms.values())))
    assert d.max() < 1e-6                                     # surface points stay on the posed surface
    # the fingertips moved with their fingers, the wrist's landmarks with the wrist
    moved = {k: np.linalg.norm(lms[k] - rest[k]) for k in lms}
    assert min(moved[f"tip{d}"] for d in (2, 3, 4, 5)) > 10.0
    joints = hand.joint_centres(heads, tails)
    assert np.linalg.norm(joints["wrist"] - hand.joint_centres(hand.heads, hand.tails)["wrist"]) < 1e-9


def test_a_posed_scan_of_the_foreign_hand_is_fitted(hand, tmp_path):
    """One posed scan (seeded): its fingertips within the issue's 8 mm each, the registered skin on the true
    surface. The whole yardstick (six poses, the rest pose, our own family beside it) is tools/eval_foreign.py."""
    from anatomic_hand.backend import evaluation, foreign
    from anatomic_hand.backend.cli import fit_file

    stem = foreign.write_scans(hand, tmp_path / "scans", 1, np.random.default_rng(2026), rest=False)[0]
    fit_file(f"{stem}.ply", f"{stem}.landmarks.json", tmp_path / "fit")
    e = evaluation.evaluate(tmp_path / "fit", f"{stem}.truth.json")
    tips = [e["landmark_error_mm"]["per_item"][f"tip{d}"] for d in range(1, 6)]
    print(f"foreign posed scan: tips {np.round(tips, 2)} mm, landmarks {e['landmark_error_mm']['mean']:.2f} mm, "
          f"surface {e['surface_error_mm']['mean']:.3f} mm")
    assert max(tips) <= 8.0
    assert e["surface_error_mm"]["mean"] <= 0.25
    # this pose's flexed middle finger pulls the palm placed by the landmarks off the scan (the side's probe
    # finds 37% of it there); once fitted in full the palm lies on the scan, so no five-digit test was needed
    check = json.loads((tmp_path / "fit" / "report.json").read_text())["palm_check"]
    assert not check["probe"]["found"] and check["after_palm_fit"]["found"] and "five_digits" not in check
