"""A Workbench contact sheet of muscle bakes, for looking at them side by side: one row per ``skin.pc2`` (what
``anatomic-hand animate`` writes, the built-in right hand's skin), one column per frame, the hand alone (the
forearm left out), all seen from one orthographic camera.

usage: python tools/bake_sheet.py OUT.png FRAMES SKIN.pc2 [SKIN.pc2 ...]
       FRAMES: comma-separated frame numbers, 1 = the first frame of the cache (e.g. 20,21,22,23)

Session 22 looked at the tree before and after the contacts' fix this way (the full index deep flexor and
adductor pollicis keyed from rest: the curled index jumped in length from frame to frame before, and holds
still now).
"""
import sys

import bpy
import numpy as np

from anatomic_hand.backend import io
from anatomic_hand.backend.anatomy.reference import reference
from anatomic_hand.backend.registration.articulated import hand_vertices

GAP_M = (0.15, 0.22)        # the copies' spacing across (columns) and down (rows), metres


def hand_only(ref):
    """``(used, faces)``: the reference skin's vertices of the hand (the forearm left out) and its faces
    renumbered onto them (a list, as ``from_pydata`` takes it)."""
    keep = hand_vertices(ref)
    faces = ref.skin_faces[keep[ref.skin_faces].all(axis=1)]
    used = np.unique(faces)
    renumber = np.full(len(ref.skin_vertices), -1)
    renumber[used] = np.arange(len(used))
    return used, renumber[faces].tolist()


def add_hand(scene, name, vertices, faces):
    """A smooth-shaded mesh object of ``vertices`` (Blender metres) and ``faces`` in ``scene``."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(np.asarray(vertices).tolist(), [], faces)
    me.shade_smooth()
    scene.collection.objects.link(bpy.data.objects.new(me.name, me))


def render_from_palm(scene, points, out, width, height, along=(0.0, -1.0, 0.0)):
    """Render ``scene`` with Workbench's studio light from an orthographic camera on the palm's side
    (Blender's -Y; ``along`` another side, e.g. the radial side of a right hand, -X) framing ``points``
    ``(n, 3)``, to the PNG ``out``."""
    from correctives_sheet import camera_along       # this folder's other Workbench sheet
    from mathutils import Matrix

    frame, scale = camera_along(points, np.array(along, float), np.array([0.0, 0.0, 1.0]), aspect=width / height)
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.data.type = "ORTHO"
    cam.matrix_world = Matrix(frame.tolist())
    cam.data.ortho_scale = scale
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.filepath = str(out)
    bpy.ops.render.render(write_still=True)


def main(argv):
    if len(argv) < 3:
        print(__doc__)
        return 2
    out, frames, paths = argv[0], [int(k) - 1 for k in argv[1].split(",")], argv[2:]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    ref = reference("right")
    used, faces = hand_only(ref)
    scene = bpy.context.scene
    points = []
    for row, path in enumerate(paths):
        cache, _, _ = io.read_pc2(path)
        for col, k in enumerate(frames):
            v = cache[k].astype(float)[used] + np.array([col * GAP_M[0], 0.0, -row * GAP_M[1]])
            add_hand(scene, f"bake{row}_{k + 1}", v, faces)
            points.append(v)
    render_from_palm(scene, np.concatenate(points), out, 1600, 1000)
    print(f"wrote {out}: {len(paths)} bakes x frames {argv[1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
