"""anatomic-hand render with the real bpy module: Cycles pictures, the contact sheet, failures reported."""
import json
import subprocess
import sys

import pytest

bpy = pytest.importorskip("bpy")


def cli(*args):
    return subprocess.run([sys.executable, "-m", "anatomic_hand.cli", *map(str, args)], capture_output=True, text=True)


def test_random_hands_render_with_a_contact_sheet(tmp_path, ref):
    from anatomic_hand.backend import io, shape_model, synth

    m = shape_model.build(synth.population(ref, 5, 3), ref.skin_faces, ref.skeleton.names, quality=False)
    io.write_model(tmp_path / "m.npz", m)
    r = cli("render", "random", tmp_path / "m.npz", "--count", 2, "--out", tmp_path / "r", "--samples", 2,
            "--resolution", "64x80", "--background", "transparent")
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "r" / "render_report.json").read_text())
    assert rep["pictures"] == ["random_000.png", "random_001.png"] and not rep["failures"]
    sheet = (tmp_path / "r" / "contact_sheet.png").read_bytes()
    assert sheet.startswith(b"\x89PNG")
    from anatomic_hand.addon.render import read_png

    px = read_png(tmp_path / "r" / "random_000.png")
    assert px.shape == (80, 64, 4) and px[..., 3].max() == 255 and px[..., 3].min() == 0   # a hand, transparent


def test_a_failed_picture_is_reported_and_the_batch_goes_on(tmp_path):
    from anatomic_hand.addon import render as R
    from anatomic_hand.backend.errors import AnatomicHandError

    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    R.setup_scene(scene, R.Settings(samples=1, resolution=(32, 32)))
    bpy.ops.mesh.primitive_uv_sphere_add()
    R.frame_camera(scene, R.evaluated_points([bpy.context.object]), R.Settings(resolution=(32, 32)))

    def broken():
        raise AnatomicHandError("this picture cannot be made")

    rep = R.run_batch([("one", lambda: None), ("two", broken), ("three", lambda: None)], tmp_path / "b", scene)
    assert rep["pictures"] == ["one.png", "three.png"]
    assert rep["failures"] == [{"picture": "two", "reason": "this picture cannot be made"}]
    assert (tmp_path / "b" / "contact_sheet.png").is_file() and not (tmp_path / "b" / "two.png").exists()


def test_bad_render_input(tmp_path):
    r = cli("render", "blend", tmp_path / "missing.blend", "--out", tmp_path / "x")
    assert r.returncode == 2 and "does not exist" in r.stderr and "Traceback" not in r.stderr
    r = cli("render", "model", "builtin", "--out", tmp_path / "y", "--resolution", "big")
    assert r.returncode == 2 and "--resolution" in r.stderr
