"""Render a mesh (npz with v, f, or PLY) to PNG with bpy, for looking at the reference while developing.

usage: python tools/render_preview.py MESH OUT.png [front|back|radial|ulnar] [hand|all]
"""
import math
import sys

import bpy
import numpy as np


def load(path):
    if path.endswith(".npz"):
        d = np.load(path)
        return d["v"], d["f"]
    import trimesh
    m = trimesh.load(path, process=False)
    return np.asarray(m.vertices), np.asarray(m.faces)


def main():
    path, out = sys.argv[1], sys.argv[2]
    view = sys.argv[3] if len(sys.argv) > 3 else "front"
    region = sys.argv[4] if len(sys.argv) > 4 else "hand"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    v, f = load(path)
    v = np.column_stack([-v[:, 2], -v[:, 0], v[:, 1]]) * 0.001  # ISB world -> Blender, metres
    me = bpy.data.meshes.new("skin")
    me.from_pydata(v.tolist(), [], f.tolist())
    me.update()
    me.shade_smooth()
    ob = bpy.data.objects.new("skin", me)
    scene = bpy.context.scene
    scene.collection.objects.link(ob)
    mat = bpy.data.materials.new("m")
    mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (0.8, 0.6, 0.5, 1)
    me.materials.append(mat)
    sel = v[:, 2] < 0.03 if region == "hand" else np.ones(len(v), bool)
    lo, hi = v[sel].min(0), v[sel].max(0)
    centre = 0.5 * (lo + hi)
    size = (hi - lo).max()
    cam_data = bpy.data.cameras.new("cam")
    cam_data.type = "ORTHO"
    cam_data.ortho_scale = size * 1.1
    cam = bpy.data.objects.new("cam", cam_data)
    scene.collection.objects.link(cam)
    views = {"front": ((0, -1, 0), (90, 0, 0)), "back": ((0, 1, 0), (90, 0, 180)),
             "radial": ((-1, 0, 0), (90, 0, -90)), "ulnar": ((1, 0, 0), (90, 0, 90))}
    d, rot = views[view]
    cam.location = (centre + np.array(d) * 2.0).tolist()
    cam.rotation_euler = [math.radians(a) for a in rot]
    scene.camera = cam
    light = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    light.data.energy = 4
    light.rotation_euler = [math.radians(a) for a in (rot[0] - 30, rot[1], rot[2] + 25)]
    scene.collection.objects.link(light)
    world = bpy.data.worlds.new("w")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs[1].default_value = 0.5
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 12
    scene.cycles.device = "CPU"
    scene.render.resolution_x = 500
    scene.render.resolution_y = 600
    scene.render.filepath = out
    bpy.ops.render.render(write_still=True)


main()
