"""The finger controls are rig controls (issue 18): plain custom properties on the armature that drivers on
the digit bones read, so that keying a control animates, a preset sets the controls, a control moves only its
own digit, and the rig works with the add-on disabled."""

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.addon.properties import CONTROL_PROPS, controls_on, set_controls  # noqa: E402
from anatomic_hand.backend import control_drivers as CD  # noqa: E402
from anatomic_hand.backend import controls, naming, rig  # noqa: E402
from anatomic_hand.backend.anatomy.reference import reference  # noqa: E402
from conftest import in_blender_without_addon  # noqa: E402

from test_blender import fresh_hand  # noqa: E402

pytestmark = pytest.mark.usefixtures("blender_addon")
DRIVER_TOLERANCE_DEG = 0.5       # the drivers' polynomials against the controls' own angles (fit: 0.26 deg)


def eulers(arm) -> dict:
    bpy.context.view_layer.update()
    return {pb.name: np.array(pb.rotation_euler) for pb in arm.pose.bones}


def test_fitted_drivers_follow_the_controls_angles():
    # the backend side: the polynomials against control_angles off the fitting grid, both sides
    rng = np.random.default_rng(5)
    for side in ("right", "left"):
        skel = reference(side).skeleton
        channels = CD.fit(skel)
        assert max(ch.error_deg for ch in channels) < DRIVER_TOLERANCE_DEG
        for _ in range(40):
            values = {p: rng.uniform(*CD.CONTROL_RANGES[p]) for p in CD.CONTROL_RANGES}
            want = rig.euler_from_angles(skel, CD.control_angles(skel, values))
            for ch in channels:
                got = ch.value(values[ch.curl_prop], values[CD.SPREAD_PROP], values[CD.PINCH_PROP],
                               values[ch.spread_prop])
                assert abs(np.degrees(got - want[ch.bone][ch.index])) < DRIVER_TOLERANCE_DEG


@pytest.mark.parametrize("side", ["right", "left"])
def test_blender_drivers_pose_the_controls_angles(side):
    arm, _ = fresh_hand(side=side, with_bones=False)
    drivers = arm.animation_data.drivers
    assert len(drivers) >= 20 and all(fc.driver.is_simple_expression and fc.driver.is_valid for fc in drivers)
    skel = reference(side).skeleton
    rng = np.random.default_rng(1)
    for _ in range(5):
        values = {p: float(rng.uniform(*CD.CONTROL_RANGES[p])) for p in CONTROL_PROPS}
        set_controls(arm, values)
        got = eulers(arm)
        for name, e in rig.euler_from_angles(skel, CD.control_angles(skel, values)).items():
            assert np.degrees(np.abs(got[name] - np.array(e))).max() < DRIVER_TOLERANCE_DEG, name


def test_presets_set_the_controls_and_a_control_moves_only_its_digit():
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.apply_pose(pose="FIST") == {"FINISHED"}
    assert all(arm[CD.CURL_PROPS[d]] == 1.0 for d in naming.DIGITS) and arm["spread"] == 0.0
    fist = eulers(arm)
    skel = reference("right").skeleton
    for name, e in rig.euler_from_angles(skel, controls.pose_angles(skel, "fist")).items():
        assert np.degrees(np.abs(fist[name] - np.array(e))).max() < DRIVER_TOLERANCE_DEG, name
    for prop, digit in (("curl_middle", 3), ("spread_ring", 4)):    # after Fist, one slider: only its digit
        before = eulers(arm)
        set_controls(arm, {prop: 0.3})
        after = eulers(arm)
        moved = {n for n in fist if np.abs(after[n] - before[n]).max() > 1e-6}
        assert moved and all(naming.digit_of(naming.split_name(n)[0]) == digit for n in moved), (prop, moved)
    assert bpy.ops.anatomic_hand.apply_pose(pose="PINCH") == {"FINISHED"}
    assert arm["pinch"] == 1.0 and arm["curl_middle"] == 0.0
    assert bpy.ops.anatomic_hand.apply_pose(pose="REST") == {"FINISHED"}
    assert all(np.abs(e).max() < 1e-6 for e in eulers(arm).values())


def test_keyed_controls_animate_and_the_rig_needs_no_add_on(tmp_path):
    arm, _ = fresh_hand(with_bones=False)
    set_controls(arm, {"curl_index": 0.0}, frame=1)
    set_controls(arm, {"curl_index": 1.0}, frame=20)
    pip = naming.full_name(naming.middle(2), "right")
    scene = bpy.context.scene
    scene.frame_set(1)
    start = eulers(arm)[pip].copy()
    scene.frame_set(20)
    end = eulers(arm)[pip].copy()
    assert np.degrees(np.abs(end - start).max()) > 90
    path = tmp_path / "keyed.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    # a fresh Blender without the add-on (and with Python scripts in drivers blocked) plays it the same
    r = in_blender_without_addon(
        path, "s = bpy.context.scene; arm = bpy.data.objects['AnatomicHand.R']; pb = arm.pose.bones[sys.argv[2]]; "
        "s.frame_set(1); a = pb.rotation_euler[2]; s.frame_set(20); b = pb.rotation_euler[2]; print(a, b)", pip)
    assert r.returncode == 0, r.stderr
    a, b = map(float, r.stdout.split()[-2:])
    assert np.isclose(a, start[2], atol=1e-5) and np.isclose(b, end[2], atol=1e-5)


def test_controls_switch_off_and_on():
    arm, _ = fresh_hand(with_bones=False)
    bpy.context.view_layer.objects.active = arm
    set_controls(arm, {"curl_ring": 1.0})
    assert controls_on(arm)
    assert bpy.ops.anatomic_hand.finger_controls(on=False) == {"FINISHED"}
    assert not controls_on(arm)
    pb = arm.pose.bones[naming.full_name(naming.middle(4), "right")]
    pb.rotation_euler = (0.0, 0.0, 0.0)               # posed by hand: the muted drivers leave it
    assert np.abs(eulers(arm)[pb.name]).max() < 1e-9
    assert bpy.ops.anatomic_hand.finger_controls(on=True) == {"FINISHED"}
    assert np.abs(eulers(arm)[pb.name]).max() > 1.0
