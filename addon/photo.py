"""Personalise from Photo: the photograph as an image empty, feature points clicked on it in a guided order
(markers that can be skipped and moved), two ruler clicks, then the backend's warp (:mod:`..backend.warp`)
and a rigged, weighted hand built from the warped reference like "Add > Anatomic Hand".

The clicks live in the scene as small empties parented to the photo (``fp_<name>``, ``ruler_0``,
``ruler_1``): move one with G to correct it; the warp reads wherever they are. The photo is an image file
(any format Blender reads) or an image already in the .blend; the warp finds the hand's outline in its pixels
(:func:`..backend.warp.with_photo_outline`) unless told not to.
"""
from __future__ import annotations

import bpy
import numpy as np

from ..backend import naming
from ..backend.anatomy.tables import FEATURE_POINTS
from ..backend.errors import AnatomicHandError
from .record import MARKER_PROP, PHOTO_PROP, WARP_REPORT_PROP

RULER = ("ruler_0", "ruler_1")
ORDER = FEATURE_POINTS + RULER       # the guided order: feature points, then the ruler's two marks
MARKER_SIZE = 0.01


def load_photo(context, filepath=None, display_size=0.4, image=None):
    """An image empty showing the photograph (the file ``filepath``, or ``image``, one already in the .blend),
    upright in the front view. Object mode; adds the empty to the scene's collection."""
    if image is None:
        if not filepath:
            raise AnatomicHandError("choose a photo file, or an image already in the .blend")
        try:
            image = bpy.data.images.load(filepath, check_existing=True)
        except RuntimeError as e:
            raise AnatomicHandError(f"cannot load {filepath} as an image: {e}") from None
    w, h = image.size
    if not w or not h:
        raise AnatomicHandError(f"{filepath or image.name} has no pixels (is its file missing?)")
    ob = bpy.data.objects.new(f"Photo {image.name}", None)
    ob.empty_display_type = "IMAGE"
    ob.data = image
    ob.empty_display_size = display_size
    ob.rotation_euler = (1.5707963267948966, 0.0, 0.0)     # the image's XY plane faces the front view (-Y)
    ob[PHOTO_PROP] = {"image_size": [int(w), int(h)], "ruler_mm": 200.0}
    context.scene.collection.objects.link(ob)
    context.view_layer.objects.active = ob
    return ob


def markers(photo) -> dict:
    """Name -> marker empty of the clicks made on a photo."""
    out = {}
    for ob in photo.children:
        name = ob.get(MARKER_PROP)
        if name:
            out[name] = ob
    return out


def next_name(photo, skipped=()):
    """The next point to click in the guided order (None when every point is placed or skipped)."""
    done = set(markers(photo)) | set(skipped)
    for name in ORDER:
        if name not in done:
            return name
    return None


def place_marker(photo, name, local_xy):
    """Put (or move) the marker of ``name`` at a local point of the photo's plane."""
    if name not in ORDER:
        raise AnatomicHandError(f"{name} is neither a feature point nor a ruler mark")
    ob = markers(photo).get(name)
    if ob is None:
        ob = bpy.data.objects.new(naming.photo_marker(name), None)
        ob.empty_display_type = "SPHERE"
        ob.empty_display_size = MARKER_SIZE
        ob[MARKER_PROP] = name
        for coll in photo.users_collection:
            coll.objects.link(ob)
        ob.parent = photo
    ob.location = (float(local_xy[0]), float(local_xy[1]), 0.0)
    return ob


def photo_document(photo) -> dict:
    """The feature-point file of the clicks (the schema ``anatomic-hand warp`` reads)."""
    from ..backend import warp

    data = photo[PHOTO_PROP]
    size = tuple(data["image_size"])
    pix = {n: list(warp.pixels_from_local((ob.location.x, ob.location.y), size, photo.empty_display_size))
           for n, ob in markers(photo).items()}
    missing = [r for r in RULER if r not in pix]
    if missing:
        raise AnatomicHandError("click the two ruler marks (ruler_0, ruler_1) before warping")
    return {"image_size": list(size),
            "ruler": {"p0": pix["ruler_0"], "p1": pix["ruler_1"], "distance_mm": float(data["ruler_mm"])},
            "points": {n: p for n, p in pix.items() if n in FEATURE_POINTS}}


def photo_pixels(photo):
    """``(h, w, channels) float32`` (RGBA for most images), rows top down, of the photo's image (Blender keeps
    them bottom up)."""
    from ..backend import image as picture

    image = photo.data
    if image is None or not isinstance(image, bpy.types.Image):
        raise AnatomicHandError(f"{photo.name} shows no image: load the photo again (Load Hand Photo)")
    w, h = image.size
    if not w or not h or len(image.pixels) != w * h * image.channels:
        raise AnatomicHandError(f"the image {image.name} of {photo.name} has no pixels (its file "
                                f"{image.filepath or '(none)'} is missing?): reload it, or warp without the outline")
    if (w, h) != tuple(photo[PHOTO_PROP]["image_size"]):
        raise AnatomicHandError(f"the image {image.name} is {w} x {h} pixels now, not the "
                                f"{' x '.join(str(v) for v in photo[PHOTO_PROP]['image_size'])} it was clicked on: "
                                f"load the photo the points were clicked on")
    px = np.empty(w * h * image.channels, np.float32)
    image.pixels.foreach_get(px)
    return picture.from_blender(px, w, h, image.channels)


def warp_from_photo(context, photo, side="auto", view="dorsal", smoothing=0.0, with_bones=True, use_outline=True,
                    correctives=False):
    """Warp the reference to the clicks (and, with ``use_outline``, the hand's outline found in the photo's
    pixels) and build the rigged hand; returns (armature, backend result). Object mode. ``correctives``: as
    :func:`.build.build_personal_hand` takes them."""
    from ..backend import warp
    from .build import build_personal_hand, presets_record

    clicked = warp.parse_points(photo_document(photo), photo.name)
    if use_outline:
        clicked = warp.with_photo_outline(clicked, photo_pixels(photo), f"the photo {photo.data.name}")
    res = warp.from_photo(clicked, side=side, view=view, smoothing=smoothing)
    arm, presets = build_personal_hand(context, res.reference, with_bones, correctives)
    arm[WARP_REPORT_PROP] = {**{k: v for k, v in res.report.items() if isinstance(v, (int, float, str))},
                             "presets": presets_record(presets)}
    return arm, res
