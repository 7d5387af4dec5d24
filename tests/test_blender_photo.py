"""Personalise from Photo in the real bpy module: the photo as an image empty, markers, the warp operator
building a rigged, weighted hand equal to the backend's warp, which then poses and bakes."""
import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from anatomic_hand.backend import naming, rig, synth, warp  # noqa: E402
from anatomic_hand.addon import photo as P  # noqa: E402
from anatomic_hand.addon.record import REFERENCE_PROP  # noqa: E402
from anatomic_hand.addon.render import write_png  # noqa: E402



pytestmark = pytest.mark.usefixtures("blender_addon")


@pytest.fixture(scope="module")
def photo_doc(ref):
    shape = synth.population(ref, 1, 12)[0]
    fp = ref.feature_points_on(shape.vertices)
    n, up = warp.photo_axes(ref, fp)
    return warp.synthetic_photo(fp, n, up, mm_per_pixel=0.5, image_size=(800, 1000))


def clicked_photo(photo_doc, tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    w, h = photo_doc["image_size"]
    write_png(tmp_path / "hand.png", np.full((h, w, 3), 230, np.uint8))
    assert bpy.ops.anatomic_hand.load_photo(filepath=str(tmp_path / "hand.png")) == {"FINISHED"}
    photo = bpy.context.object
    assert photo.empty_display_type == "IMAGE" and tuple(photo[P.PHOTO_PROP]["image_size"]) == (w, h)
    size = photo.empty_display_size
    clicks = {**photo_doc["points"], "ruler_0": photo_doc["ruler"]["p0"], "ruler_1": photo_doc["ruler"]["p1"]}
    for name in P.ORDER:                                  # the guided order
        assert P.next_name(photo) == name
        P.place_marker(photo, name, warp.local_from_pixels(clicks[name], (w, h), size))
    assert P.next_name(photo) is None
    return photo


def test_clicks_round_trip_and_markers_move(photo_doc, tmp_path):
    photo = clicked_photo(photo_doc, tmp_path)
    doc = P.photo_document(photo)
    for k, p in photo_doc["points"].items():
        assert np.allclose(doc["points"][k], p, atol=1e-3)
    # moving a marker (what G does) moves the point
    ob = P.markers(photo)["tip3"]
    ob.location.x += 0.01
    assert P.photo_document(photo)["points"]["tip3"][0] > photo_doc["points"]["tip3"][0] + 1.0


def test_skipped_points_are_not_asked_again(photo_doc, tmp_path):
    photo = clicked_photo(photo_doc, tmp_path)
    bpy.data.objects.remove(P.markers(photo)["web12"])
    assert P.next_name(photo) == "web12" and P.next_name(photo, skipped=["web12"]) is None


def test_warp_operator_builds_the_personal_hand(ref, photo_doc, tmp_path):
    photo = clicked_photo(photo_doc, tmp_path)
    bpy.context.view_layer.objects.active = photo
    assert bpy.ops.anatomic_hand.warp_photo(ruler_mm=photo_doc["ruler"]["distance_mm"], use_outline=False) \
        == {"FINISHED"}
    arm = bpy.data.objects[naming.full_name("AnatomicHand", "right")]
    skin = bpy.data.objects[naming.full_name("HandSkin", "right")]
    expect = warp.from_photo(warp.parse_points(photo_doc)).reference
    co = np.empty(len(skin.data.vertices) * 3)
    skin.data.vertices.foreach_get("co", co)
    assert np.abs(co.reshape(-1, 3) - rig.to_blender(expect.skin_vertices)).max() < 1e-6
    assert len(arm.data.bones) == len(rig.build_plan(ref).bones) and len(skin.vertex_groups) > 20
    head = rig.from_blender(np.array(arm.data.bones[naming.full_name("proximal2", "right")].head_local))
    assert np.linalg.norm(head - expect.skeleton.heads[ref.skeleton.bone("proximal2")]) < 1e-3
    # it poses and bakes like any hand, with its own proportions
    bpy.context.view_layer.objects.active = arm
    assert bpy.ops.anatomic_hand.apply_pose(pose="FIST") == {"FINISHED"}
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 4
    from anatomic_hand.addon.muscles import MUSCLE_PROP, bake_muscles

    getattr(arm, MUSCLE_PROP).flexor_digitorum_profundus_index = 1.0
    path = bake_muscles(bpy.context, arm)
    assert path.is_file() and arm[REFERENCE_PROP]


def test_add_hand_takes_a_warped_folder(photo_doc, tmp_path):
    import json
    import subprocess
    import sys

    (tmp_path / "p.json").write_text(json.dumps(photo_doc))
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "warp", str(tmp_path / "p.json"), "--out",
                        str(tmp_path / "me")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.anatomic_hand.add_hand(folder=str(tmp_path / "me")) == {"FINISHED"}
    skin = bpy.data.objects[naming.full_name("HandSkin", "right")]
    expect = warp.from_photo(warp.parse_points(photo_doc)).reference
    co = np.empty(len(skin.data.vertices) * 3)
    skin.data.vertices.foreach_get("co", co)
    assert np.abs(co.reshape(-1, 3) - rig.to_blender(expect.skin_vertices)).max() < 1e-5
    # its finger controls take the presets warp fitted to its skin (presets.json); a damaged file is refused
    from anatomic_hand.addon.record import TUNING_PROP
    from anatomic_hand.backend.control_drivers import Tuning
    from anatomic_hand.backend.reference_files import read_presets

    arm = bpy.data.objects[naming.full_name(naming.ARMATURE, "right")]
    tuning = read_presets(tmp_path / "me")
    assert (json.loads(arm[TUNING_PROP]) == tuning.record()) if tuning != Tuning() else TUNING_PROP not in arm
    (tmp_path / "me" / "presets.json").write_text('{"tuning": {"reach": [1, 2]}}')
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with pytest.raises(RuntimeError, match="presets.json is damaged"):
        bpy.ops.anatomic_hand.add_hand(folder=str(tmp_path / "me"))
    assert not bpy.data.objects
    (tmp_path / "me" / "presets.json").unlink()               # without one: the presets as designed
    # and headless: anatomic-hand blend --reference
    r = subprocess.run([sys.executable, "-m", "anatomic_hand.cli", "blend", "--reference", str(tmp_path / "me"),
                        "--out", str(tmp_path / "me.blend")], capture_output=True, text=True)
    assert r.returncode == 0 and (tmp_path / "me.blend").is_file(), r.stderr


# ---------------------------------------------------------------------------------------------------------
# The photo's pixels: the outline found in them shapes the warp, as anatomic-hand warp --photo
# ---------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def hand_photo(ref, tmp_path_factory):
    """A photograph of a hand of our family as a PNG (backend writer) and its clicks: ``(path, doc, pixels)``."""
    from anatomic_hand.backend import image, photo

    shape = synth.population(ref, 1, 10)[0]
    joints = photo.skeleton_joints(ref.skeleton, shape.heads, shape.tails)
    doc, truth = photo.synthetic_photo(shape.vertices, ref.skin_faces, joints, mm_per_pixel=0.5, noise_px=1.0, rng=3)
    pixels = photo.photo_image(doc, truth, rng=3, shade=0.3)
    path = tmp_path_factory.mktemp("photo") / "hand.png"
    image.write_png(path, pixels)
    return path, doc, pixels


def _click(photo, doc):
    size = photo.empty_display_size
    clicks = {**doc["points"], "ruler_0": doc["ruler"]["p0"], "ruler_1": doc["ruler"]["p1"]}
    for name in P.ORDER:
        P.place_marker(photo, name, warp.local_from_pixels(clicks[name], tuple(doc["image_size"]), size))


def test_the_warp_follows_the_outline_in_the_photos_pixels(hand_photo):
    path, doc, pixels = hand_photo
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.anatomic_hand.load_photo(filepath=str(path)) == {"FINISHED"}
    photo = bpy.context.object
    # Blender's pixels (float RGBA, rows bottom up) are the file's, top down
    assert np.abs(P.photo_pixels(photo)[..., :3] * 255 - pixels).max() < 0.01
    _click(photo, doc)
    bpy.context.scene.cursor.location = (0.3, -0.2, 0.1)          # the hand lands there, as Add Hand's does
    assert bpy.ops.anatomic_hand.warp_photo(ruler_mm=doc["ruler"]["distance_mm"]) == {"FINISHED"}
    skin = bpy.data.objects[naming.full_name("HandSkin", "right")]
    assert np.allclose(skin.parent.location, (0.3, -0.2, 0.1))
    expect = warp.from_photo(warp.with_photo_outline(warp.parse_points(doc), pixels))
    assert expect.report["outline_points"] > 50
    co = np.empty(len(skin.data.vertices) * 3)
    skin.data.vertices.foreach_get("co", co)
    assert np.abs(co.reshape(-1, 3) - rig.to_blender(expect.reference.skin_vertices)).max() < 1e-5


def test_a_photo_without_a_hand_is_reported_and_an_image_in_the_blend_is_taken(hand_photo, tmp_path):
    from anatomic_hand.backend import image

    path, doc, pixels = hand_photo
    # Blender's PNG writer (libpng's filters) read back by the backend's reader
    write_png(tmp_path / "blender.png", pixels)
    assert np.array_equal(image.read_image(tmp_path / "blender.png")[..., :3], pixels)
    # a JPEG: refused by the backend's reader by name, read through bpy by the command line's
    from anatomic_hand.addon import headless
    from anatomic_hand.backend import framing

    jpeg = bpy.data.images.new("jpeg", *doc["image_size"])
    jpeg.pixels.foreach_set(framing.to_blender_pixels(pixels))
    jpeg.filepath_raw, jpeg.file_format = str(tmp_path / "hand.jpg"), "JPEG"
    jpeg.save()
    with pytest.raises(image.OtherFormat, match="is a JPEG image"):
        image.read_image(tmp_path / "hand.jpg")
    read = headless.read_photo(tmp_path / "hand.jpg")
    assert np.abs(read[..., :3] * 255 - pixels).mean() < 8.0
    assert len(warp.with_photo_outline(warp.parse_points(doc), read).outline) > 500
    bpy.ops.wm.read_factory_settings(use_empty=True)
    with pytest.raises(RuntimeError, match="Select the photo"):
        bpy.ops.anatomic_hand.warp_photo()                                   # wrong context: no photo
    plain = bpy.data.images.new("plain", *doc["image_size"])
    assert bpy.ops.anatomic_hand.load_photo(image="plain") == {"FINISHED"}  # an image already in the .blend
    photo = bpy.context.object
    assert photo.data == plain
    _click(photo, doc)
    with pytest.raises(RuntimeError, match="no hand found"):
        bpy.ops.anatomic_hand.warp_photo(ruler_mm=doc["ruler"]["distance_mm"])
    assert naming.full_name("HandSkin", "right") not in bpy.data.objects     # nothing half built
    with pytest.raises(RuntimeError, match="no image 'absent'"):
        bpy.ops.anatomic_hand.load_photo(image="absent")
