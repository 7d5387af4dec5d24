"""Renders with the bpy module (``anatomic-hand render``): Cycles on the CPU, automatic camera framing,
transparent or studio background, one PNG per picture and a contact sheet of the batch. A picture that
fails is reported and the batch goes on.

Every number (camera placement, the variance colour ramp, the sheet's layout and its pixels) comes from the
backend (``framing``); this module only writes it into the scene and reads and writes images with Blender.
"""
from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import bpy
from mathutils import Matrix

from ..backend.errors import AnatomicHandError

SKIN_COLOUR = (0.80, 0.58, 0.48, 1.0)
SCAN_COLOUR = (0.25, 0.45, 0.85, 1.0)


@dataclass
class Settings:
    samples: int = 16
    resolution: tuple = (480, 640)
    background: str = "studio"          # or "transparent"
    view: str = "palmar"


def setup_scene(scene, settings: Settings):
    """Cycles on the CPU at the requested samples and size, and the background."""
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(settings.samples)
    scene.cycles.use_denoising = False
    scene.render.resolution_x, scene.render.resolution_y = map(int, settings.resolution)
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.film_transparent = settings.background == "transparent"
    world = scene.world or bpy.data.worlds.new("Anatomic Hand studio")
    scene.world = world
    if world.node_tree is None:
        world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    if bg is not None:
        bg.inputs[0].default_value = (0.92, 0.92, 0.94, 1.0)
        bg.inputs[1].default_value = 0.6
    if not any(ob.type == "LIGHT" for ob in scene.objects):
        for name, energy, rot in (("Key", 3.5, (0.9, 0.2, 0.6)), ("Fill", 1.2, (1.2, -0.3, -2.4))):
            light = bpy.data.objects.new(f"Anatomic Hand {name}", bpy.data.lights.new(name, "SUN"))
            light.data.energy = energy
            light.rotation_euler = rot
            scene.collection.objects.link(light)


def material(name, colour, ramp_attribute=None):
    """A skin-like material: a flat colour, or the named float attribute of the mesh (values in [0, 1])
    through a Color Ramp with the stops of ``framing.variance_ramp`` (viridis)."""
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = colour
    bsdf.inputs["Roughness"].default_value = 0.55
    if colour[3] < 1.0:
        bsdf.inputs["Alpha"].default_value = colour[3]
    if ramp_attribute:
        from ..backend import framing

        node = nodes.new("ShaderNodeAttribute")
        node.attribute_name = ramp_attribute
        ramp = nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.interpolation = "LINEAR"
        stops = framing.variance_ramp()
        elements = ramp.color_ramp.elements            # a new ramp has two stops, at 0 and 1
        for element, (position, rgba) in zip((elements[0], elements[-1]), (stops[0], stops[-1])):
            element.position, element.color = position, rgba
        for position, rgba in stops[1:-1]:
            elements.new(position).color = rgba
        links.new(node.outputs["Fac"], ramp.inputs["Fac"])
        links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def set_material(ob, mat):
    ob.data.materials.clear()
    ob.data.materials.append(mat)


def evaluated_points(objects):
    """World positions of the evaluated vertices of mesh objects (after modifiers)."""
    import numpy as np

    from ..backend import rig

    dg = bpy.context.evaluated_depsgraph_get()
    out = []
    for ob in objects:
        ev = ob.evaluated_get(dg)
        me = ev.to_mesh()
        co = np.empty(len(me.vertices) * 3)
        me.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        out.append(rig.transform_points(co.reshape(-1, 3), [list(r) for r in ob.matrix_world]))
    return np.concatenate(out)


def frame_camera(scene, points, settings: Settings, wrist=None, elbow=None):
    """Place (or create) the scene camera so that the points fill the picture."""
    from ..backend import framing

    aspect = settings.resolution[0] / settings.resolution[1]
    M, scale = framing.camera_for(points, settings.view, aspect=aspect, wrist_m=wrist, elbow_m=elbow)
    cam = scene.camera
    if cam is None:
        cam = bpy.data.objects.new("Anatomic Hand camera", bpy.data.cameras.new("Anatomic Hand camera"))
        scene.collection.objects.link(cam)
        scene.camera = cam
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = scale
    cam.data.clip_end = 100.0
    cam.matrix_world = Matrix(M.tolist())
    return cam


def render_still(scene, path: Path):
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    if not path.is_file():
        raise AnatomicHandError(f"Blender wrote no picture to {path}")


def read_png(path):
    """``(h, w, 4) uint8`` pixels of a PNG (rows top down), through Blender's image loader."""
    import numpy as np

    from ..backend import framing

    img = bpy.data.images.load(str(path), check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return framing.from_blender_pixels(px, w, h)


def write_png(path, image):
    """Write a picture ``(h, w, 3|4) uint8`` (rows top down) to ``path`` as an 8-bit RGBA PNG with Blender's
    image writer. Adds no image to the blend data (the one it makes is removed)."""
    from ..backend import framing

    h, w = image.shape[:2]
    img = bpy.data.images.new("Anatomic Hand picture", w, h, alpha=True)
    try:
        img.pixels.foreach_set(framing.to_blender_pixels(image))
        img.filepath_raw = str(path)
        img.file_format = "PNG"
        img.save()
    finally:
        bpy.data.images.remove(img)


def run_batch(jobs, out: Path, scene, columns=None) -> dict:
    """Render ``jobs`` (``(name, prepare)``: ``prepare()`` sets the scene up for that picture) into ``out``;
    failures are recorded and the batch goes on. Writes ``contact_sheet.png`` and ``render_report.json``."""
    from ..backend import framing, io

    out.mkdir(parents=True, exist_ok=True)
    done, failed = [], []
    t0 = time.perf_counter()
    for k, (name, prepare) in enumerate(jobs, 1):
        path = out / f"{name}.png"
        try:
            prepare()
            with io.atomic_path(path) as tmp:
                render_still(scene, tmp)
            done.append(path)
            state = "ok"
        except (AnatomicHandError, RuntimeError, ValueError) as e:    # one failed picture; the batch goes on
            failed.append({"picture": name, "reason": str(e)})
            state = "FAILED"
        bar = "#" * int(30 * k / len(jobs))
        print(f"\r[{bar:<30}] {k}/{len(jobs)} {name}: {state}", end="\n" if k == len(jobs) else "",  # noqa: T201
              file=sys.stderr, flush=True)
    report = {"pictures": [p.name for p in done], "failures": failed, "seconds": round(time.perf_counter() - t0, 1)}
    if done:
        sheet = framing.tile([read_png(p) for p in done], columns)
        with io.atomic_path(out / "contact_sheet.png", fresh=True) as tmp:
            write_png(tmp, sheet)
        report["contact_sheet"] = "contact_sheet.png"
    io.write_json(out / "render_report.json", report)
    return report
