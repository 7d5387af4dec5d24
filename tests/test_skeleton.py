import numpy as np
import pytest

from anatomic_hand.backend import naming
from anatomic_hand.backend.anatomy import tables
from anatomic_hand.backend.anatomy.skeleton import build_reference_skeleton


@pytest.fixture(scope="module")
def skel():
    return build_reference_skeleton("right")


def test_tree_is_wrist_rooted_and_topological(skel):
    assert skel.parents[0] == -1 and skel.base_names[0] == "wrist"
    assert (skel.parents == -1).sum() == 1
    for b, p in enumerate(skel.parents):
        assert p < b
    ix = skel.bone
    assert skel.parents[ix("metacarpal3")] == ix("wrist")
    assert skel.parents[ix("radius")] == ix("wrist")
    assert skel.parents[ix("ulna")] == ix("radius")
    assert skel.parents[ix("humerus")] == ix("ulna")
    for c in naming.CARPALS:
        assert skel.parents[ix(c)] == ix("metacarpal3")
    assert skel.parents[ix("distal1")] == ix("proximal1")  # the thumb has no middle phalanx


def test_frames_are_rotations_with_y_along_the_shaft(skel):
    C = skel.frames
    assert np.allclose(C @ np.transpose(C, (0, 2, 1)), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(C), 1.0)
    for d in naming.DIGITS:
        for bone in (naming.metacarpal(d),) + naming.phalanges(d):
            b = skel.bone(bone)
            shaft = skel.heads[b] - skel.tails[b]
            assert np.allclose(C[b][1], shaft / np.linalg.norm(shaft), atol=1e-12)
            assert C[b][0] @ (np.array([0.5, 0, -0.87]) if d == 1 else np.array([1.0, 0, 0])) > 0.5


def test_dofs_follow_the_anatomy(skel):
    counts = {b: len(skel.dofs_of(skel.bone(b))) for b in skel.base_names}
    for d in (2, 3, 4, 5):
        assert counts[naming.proximal(d)] == 3 and counts[naming.middle(d)] == 1 and counts[naming.distal(d)] == 1
    assert counts["metacarpal1"] == 3 and counts["distal1"] == 1
    assert counts["metacarpal2"] == 0 and counts["metacarpal4"] == 2 and counts["metacarpal5"] == 2
    assert counts["metacarpal3"] == 2 and counts["ulna"] == 1 and counts["humerus"] == 1
    assert all(counts[c] == 0 for c in naming.CARPALS)
    pip = skel.dof("middle3", "flexion")
    assert np.degrees(skel.dof_min[pip]) == 0 and np.degrees(skel.dof_max[pip]) == 100
    elbow = skel.dof("humerus", "elbow_flexion")
    assert np.degrees(skel.dof_max[elbow]) == 145
    assert all(s in tables.SOURCES for s in skel.dof_sources)
    assert np.allclose(np.linalg.norm(skel.dof_axis, axis=1), 1.0)


def test_segment_lengths_within_15_percent_of_anatomy(skel):
    for d, (prox, mid) in tables.FINGER_SEGMENTS_MM.items():
        pp = np.linalg.norm(skel.tails[skel.bone(naming.proximal(d))] - skel.heads[skel.bone(naming.proximal(d))])
        pm = np.linalg.norm(skel.tails[skel.bone(naming.middle(d))] - skel.heads[skel.bone(naming.middle(d))])
        assert abs(pp - prox) / prox < 0.15 and abs(pm - mid) / mid < 0.15


def test_left_is_the_mirror_with_L_names(skel):
    left = build_reference_skeleton("left")
    assert all(n.endswith(".L") for n in left.names) and all(n.endswith(".R") for n in skel.names)
    assert np.allclose(left.heads, skel.heads * [1, 1, -1])
    assert np.allclose(np.linalg.det(left.frames), 1.0)
    assert np.allclose(left.mirrored().frames, skel.frames)
    assert [naming.mirror_name(n) for n in left.names] == list(skel.names)


def test_json_round_trip(skel):
    from anatomic_hand.backend.skeleton import Skeleton

    back = Skeleton.from_dict(skel.to_dict())
    assert back.names == skel.names
    assert np.allclose(back.frames, skel.frames, atol=1e-9)
    assert np.allclose(back.dof_min, skel.dof_min) and np.array_equal(back.dof_bone, skel.dof_bone)
