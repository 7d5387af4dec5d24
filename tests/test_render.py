"""anatomic-hand render with the real bpy module: Cycles pictures, the contact sheet, failures reported, the
variance colour ramp; and the framing they use (backend/framing.py)."""
import json
import subprocess
import sys

import numpy as np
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
    sheet = read_png(tmp_path / "r" / "contact_sheet.png")           # two columns, 8-pixel gaps, on white
    assert sheet.shape == (80 + 16, 2 * 64 + 24, 4) and (sheet[:8] == 255).all()
    assert (sheet[8:88, 8:72, :3] < 250).any()                        # the hand is in the first cell


def test_model_renders_colour_the_skin_by_variance(tmp_path, ref):
    from anatomic_hand.addon.render import read_png
    from anatomic_hand.backend import io, shape_model, synth

    m = shape_model.build(synth.population(ref, 5, 3), ref.skin_faces, ref.skeleton.names, quality=False)
    io.write_model(tmp_path / "m.npz", m)
    r = cli("render", "model", tmp_path / "m.npz", "--modes", 1, "--sd", 3, "--out", tmp_path / "r", "--samples", 2,
            "--resolution", "48x64", "--background", "transparent")
    assert r.returncode == 0, r.stderr[-2000:]
    px = read_png(tmp_path / "r" / "mode01_+3.0sd.png").astype(float)
    hand = px[px[..., 3] == 255][:, :3]
    assert len(hand) > 100
    # viridis (blue-violet to green to yellow) rather than the skin colour (red above green above blue)
    assert np.mean(hand[:, 2] > hand[:, 0]) > 0.5


def test_the_variance_ramp_is_viridis():
    matplotlib = pytest.importorskip("matplotlib")
    from anatomic_hand.addon import render as R
    from anatomic_hand.backend import framing

    viridis = matplotlib.colormaps["viridis"]
    assert np.abs(framing.VIRIDIS_STOPS - viridis(np.linspace(0, 1, len(framing.VIRIDIS_STOPS)))[:, :3]).max() < 1e-4
    bpy.ops.wm.read_factory_settings(use_empty=True)
    mat = R.material("ramp test", R.SKIN_COLOUR, ramp_attribute="v")
    ramp = next(n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeValToRGB").color_ramp
    assert len(ramp.elements) == len(framing.VIRIDIS_STOPS)
    t = np.linspace(0, 1, 101)
    lin = np.array([ramp.evaluate(x)[:3] for x in t])                # Blender's ramp, linear colours
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    assert np.abs(srgb - viridis(t)[:, :3]).max() < 6.5 / 255


def test_pngs_round_trip_through_blender(tmp_path):
    from anatomic_hand.addon.render import read_png, write_png

    bpy.ops.wm.read_factory_settings(use_empty=True)
    rgb = np.random.default_rng(0).integers(0, 256, (7, 5, 3), dtype=np.uint8)
    write_png(tmp_path / "a.png", rgb)
    px = read_png(tmp_path / "a.png")
    assert px.shape == (7, 5, 4) and np.array_equal(px[..., :3], rgb) and (px[..., 3] == 255).all()
    assert len(bpy.data.images) == 0


def test_framing_tiles_pictures_and_converts_blender_pixels():
    from anatomic_hand.backend import framing

    red = np.zeros((4, 3, 3), np.uint8)
    red[..., 0] = 255
    clear = np.zeros((2, 2, 4), np.uint8)                                 # fully transparent: the background
    half = np.full((4, 3, 4), 0, np.uint8)
    half[..., 3] = 128
    sheet = framing.tile([red, clear, half], columns=2, gap=1)
    assert framing.sheet_layout(3, 2) == (2, 2) and sheet.shape == (2 * 4 + 3, 2 * 3 + 3, 3)
    assert (sheet[1:5, 1:4] == (255, 0, 0)).all() and (sheet[1:5, 5:8] == 255).all()
    assert (sheet[6:10, 1:4] == 127).all() and (sheet[0] == 255).all()
    assert framing.sheet_layout(5) == (3, 2) and framing.sheet_layout(1, columns=4) == (1, 1)
    with pytest.raises(ValueError):
        framing.tile([])
    img = np.random.default_rng(1).integers(0, 256, (3, 4, 4), dtype=np.uint8)
    flat = framing.to_blender_pixels(img)
    assert flat.shape == (3 * 4 * 4,) and flat.dtype == np.float32
    assert np.allclose(flat[:4], img[-1, 0] / 255.0)                      # Blender's rows run bottom up
    assert np.array_equal(framing.from_blender_pixels(flat, 4, 3), img)
    assert np.allclose(framing.ramp_values([0.0, 2.0, 4.0]), [0.0, 0.5, 1.0])
    M, scale = framing.camera_for(np.array([[0.0, 0.0, 0.0], [0.1, 0.0, -0.2]]), "palmar", aspect=0.5)
    assert np.isclose(scale, 1.08 * 0.4) and np.allclose(M[:3, :3], framing.CAMERA_AXES["palmar"])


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


def test_the_default_render_frames_the_hand_and_labels_it(tmp_path, ref):
    """The defaults (denoiser on, studio light, skin with subsurface scattering, labels), at a small size: the
    hand fills at least 80% of the frame's height, the label is written in the corner."""
    from anatomic_hand.addon.render import read_png
    from anatomic_hand.backend import io, shape_model, synth

    m = shape_model.build(synth.population(ref, 5, 3), ref.skin_faces, ref.skeleton.names, quality=False)
    io.write_model(tmp_path / "m.npz", m)
    for name, extra in (("plain", ["--no-labels"]), ("labelled", [])):
        r = cli("render", "random", tmp_path / "m.npz", "--count", 1, "--out", tmp_path / name, "--samples", 4,
                "--resolution", "96x120", "--background", "transparent", *extra)
        assert r.returncode == 0, r.stderr[-2000:]
    plain = read_png(tmp_path / "plain" / "random_000.png")
    rows = np.flatnonzero(plain[..., 3].max(axis=1) > 0)
    assert (rows[-1] - rows[0] + 1) / plain.shape[0] >= 0.8
    labelled = read_png(tmp_path / "labelled" / "random_000.png")
    corner = (slice(100, 120), slice(0, 14))                # the lower left corner holds the label only
    assert plain[corner][..., 3].max() == 0 and labelled[corner][..., 3].max() > 0


def test_a_turntable_becomes_a_video(tmp_path, ref):
    from anatomic_hand.backend import io

    io.write_ply(tmp_path / "hand.ply", ref.skin_vertices, ref.skin_faces)
    r = cli("render", "turntable", tmp_path / "hand.ply", "--count", 4, "--out", tmp_path / "t", "--samples", 1,
            "--resolution", "64x80", "--no-denoise", "--video", tmp_path / "turn.mp4", "--fps", 4)
    assert r.returncode == 0, r.stderr[-2000:]
    rep = json.loads((tmp_path / "t" / "render_report.json").read_text())
    assert rep["pictures"] == [f"turn_{k:03d}.png" for k in range(4)]
    data = (tmp_path / "turn.mp4").read_bytes()
    assert len(data) > 1000 and data[4:8] == b"ftyp"           # an MP4 container
    assert not list(tmp_path.glob(".video.*"))                  # no scratch folder left behind


def test_a_turntable_of_a_blend_turns_the_rigged_hand(tmp_path):
    """In a .blend the skin hangs off its armature: the armature turns, and the skin with it."""
    from anatomic_hand.addon.render import read_png

    r = cli("blend", "--out", tmp_path / "h.blend", "--no-bones")
    assert r.returncode == 0, r.stderr[-2000:]
    r = cli("render", "turntable", tmp_path / "h.blend", "--count", 4, "--out", tmp_path / "t", "--samples", 1,
            "--resolution", "48x60", "--no-denoise", "--no-labels", "--background", "transparent")
    assert r.returncode == 0, r.stderr[-2000:]
    a, b = (read_png(tmp_path / "t" / f"turn_{k:03d}.png")[..., 3] > 0 for k in (0, 1))
    assert a.any() and b.any() and b.sum() < 0.8 * a.sum()         # a quarter turn later: seen from the side
