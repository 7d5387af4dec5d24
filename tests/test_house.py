"""The shared pieces every command and the add-on go through: the one reference resolver, the rig's joint
check, the typed commands, the names built in one place."""
import dataclasses
import os
import time

import numpy as np
import pytest

from anatomic_hand.backend import cli, naming, rigging
from anatomic_hand.backend.anatomy import tables
from anatomic_hand.backend.errors import AnatomicHandError
from anatomic_hand.backend.reference_files import resolve_reference, write_reference


def test_resolver_reads_a_folder_once_and_again_when_it_changes(ref_left, tmp_path):
    folder = tmp_path / "left_hand"
    write_reference(ref_left, folder)
    first, grids = resolve_reference(folder)
    assert first.side == "left" and grids                      # the folder's muscle grids come along
    assert resolve_reference(str(folder), "left")[0] is first   # same folder, unchanged: not read again
    later = time.time() + 5
    os.utime(folder / "landmarks.json", (later, later))
    assert resolve_reference(folder)[0] is not first            # a file changed: read again
    with pytest.raises(AnatomicHandError, match="holds a left hand, not a right one"):
        resolve_reference(folder, "right")
    assert resolve_reference(None, "left")[0].side == "left"    # no folder: the built-in reference
    assert resolve_reference(None)[0].side == "right"


def test_rig_report_names_joints_outside_a_closed_skin(ref):
    skel, v, f = ref.skeleton, ref.skin_vertices, ref.skin_faces
    assert rigging.joints_outside_skin(skel, v, f) == []       # the reference's own joints lie inside its skin
    moved = skel.heads.copy()
    d = naming.distal(2)
    moved[skel.bone(d)] += np.array([0.0, 0.0, 60.0])           # the index DIP 60 mm off to the side
    outside = rigging.joints_outside_skin(dataclasses.replace(skel, heads=moved), v, f)
    assert outside == [naming.full_name(d, "right")]
    assert rigging.joints_outside_skin(skel, v, f[:-10]) is None    # an open skin has no inside


def test_typed_commands_are_what_the_parser_runs():
    parser = cli.build_parser()
    args = parser.parse_args(["model", "--synthetic", "7", "--out", "m.npz"])
    assert args.func.__name__ == "cmd_build_model"
    # every parameter of the typed function is an option of the command, with the same default
    import inspect

    for name, p in inspect.signature(cli.build_model).parameters.items():
        assert hasattr(args, name), name
        if p.default is not inspect.Parameter.empty and name not in ("synthetic", "out"):
            assert getattr(args, name) == p.default or (name == "fit_dirs" and not getattr(args, name)), name


def test_landmark_and_object_names_come_from_naming(ref):
    assert tables.LANDMARKS[3:8] == tuple(naming.tip(d) for d in naming.DIGITS)
    assert naming.digit_chain(1) == ("mcp1", "ip1", "tip1") and naming.web(2) == "web23"
    assert naming.landmark_of_empty(naming.landmark_empty("tip2", "left")) == "tip2"
    assert naming.landmark_of_empty(naming.bone_mesh("radius", "left")) is None
    assert naming.along(naming.digit(3)) == "digit3:par" and naming.across(naming.PALM) == "palm:perp"
    groups = ref.skeleton.scale_groups
    assert naming.along(naming.FOREARM) in groups and all(naming.along(naming.digit(d)) in groups
                                                         for d in naming.DIGITS)
