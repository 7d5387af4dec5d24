"""docs/correctives.png: linear blend skinning beside the pose correctives, as Blender shows them.

The built-in right hand is added twice by the add-on's own operator, with *Pose Correctives* off (plain linear
blend skinning) and on (shape keys driven by the bones), and posed the same way by its bones: the Fist preset,
and each finger curled alone (MCP and PIP at 90 degrees, DIP at its 80 degree limit), then the index MCP, PIP
and DIP each flexed alone to 90 (DIP: 80) degrees. A finger's pictures show that finger and the palm only (a Mask
modifier on the skin, after the Armature modifier), seen from the radial side along its MCP's flexion axis, so
the knuckle's and the flexion crease's profile is what one sees; the Fist is seen from the radial side whole.
Workbench, studio light. Top row linear blend skinning, bottom row the correctives, tile by tile the same pose
and camera; each tile's label is its pose and the closed skin's volume change from rest (cm3).

usage: python tools/correctives_sheet.py [--out docs/correctives.png] [--size 360]
"""
import sys
from pathlib import Path

import bpy
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def poses(skel):
    """``[(label, angles (D,), digit to show or None)]``: the pictures' poses."""
    from anatomic_hand.backend import controls, naming

    def with_(values):
        a = np.zeros(skel.n_dofs)
        for (bone, dof), deg in values.items():
            a[skel.dof_names.index(f"{naming.full_name(bone, skel.side)}:{dof}")] = np.radians(deg)
        return a

    out = [("fist", controls.pose_angles(skel, "fist"), None)]
    for d in (2, 3, 4, 5):
        out.append((f"{naming.DIGIT_NAMES[d]} curled", with_({(naming.proximal(d), "flexion"): 90,
                                                            (naming.middle(d), "flexion"): 90,
                                                            (naming.distal(d), "flexion"): 80}), d))
    for bone, deg, what in ((naming.proximal(2), 90, "MCP"), (naming.middle(2), 90, "PIP"),
                            (naming.distal(2), 80, "DIP")):
        out.append((f"index {what} {deg}", with_({(bone, "flexion"): deg}), 2))
    return out


def shown_vertices(ref, digit):
    """The skin vertices a picture shows (dominant bone): a digit's phalanges and the palm within
    ``PALM_MM`` of its MCP, or, for the whole hand, everything but the forearm and the arm."""
    from anatomic_hand.backend import naming

    skel = ref.skeleton
    dominant = np.asarray(ref.weights.argmax(axis=1)).ravel()
    if digit is None:
        arm = [skel.bone(b) for b in (naming.RADIUS, naming.ULNA, naming.HUMERUS)]
        return np.flatnonzero(~np.isin(dominant, arm))
    phalanges = [skel.bone(b(digit)) for b in (naming.proximal, naming.middle, naming.distal)]
    mcp = skel.heads[phalanges[0]]
    near = np.linalg.norm(ref.skin_vertices - mcp, axis=1) < PALM_MM
    return np.flatnonzero(np.isin(dominant, phalanges) | (near & (dominant == skel.bone(naming.metacarpal(digit)))))


PALM_MM = 22.0


def camera_along(points, axis, up, aspect=1.0, margin=1.12):
    """A 4x4 orthographic camera looking along ``-axis`` (from the ``axis`` side) with ``up`` up, framing the
    points in a picture ``aspect`` (width over height) wide, and its ortho scale (Blender metres: the extent of
    the picture's longer side)."""
    z = axis / np.linalg.norm(axis)
    y = up - (up @ z) * z
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    R = np.column_stack([x, y, z])
    local = points @ R
    lo, hi = local.min(axis=0), local.max(axis=0)
    M = np.eye(4)
    M[:3, :3] = R
    M[:3, 3] = R @ (0.5 * (lo + hi)) + z * (hi[2] - lo[2] + 0.5)
    width, height = hi[0] - lo[0], hi[1] - lo[1]
    return M, margin * (max(width, height * aspect) if aspect >= 1 else max(height, width / aspect))


def render_row(correctives: bool, size: int, out_dir: Path):
    from mathutils import Matrix

    from anatomic_hand.addon import render as R
    from anatomic_hand.addon.properties import switch_controls
    from anatomic_hand.addon.shape import hand_parts
    from anatomic_hand.backend import geometry, naming, rig
    from anatomic_hand.backend.anatomy.reference import reference

    ref = reference("right")
    skel = ref.skeleton
    bpy.ops.wm.read_factory_settings(use_empty=True)
    assert bpy.ops.anatomic_hand.add_hand(side="right", with_bones=False, with_landmarks=False,
                                          correctives=correctives) == {"FINISHED"}
    arm = bpy.data.objects[naming.full_name(naming.ARMATURE, "right")]
    skin, _, _ = hand_parts(arm)
    switch_controls(arm, False)
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.show_cavity = True
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.image_settings.file_format = "PNG"
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.data.type = "ORTHO"
    group = skin.vertex_groups.new(name="shown")
    mask = skin.modifiers.new("shown", "MASK")
    mask.vertex_group = group.name
    rest_volume = geometry.mesh_volume(ref.skin_vertices, ref.skin_faces)
    pictures = []
    for k, (label, angles, digit) in enumerate(poses(skel)):
        for pb in arm.pose.bones:
            pb.rotation_mode = rig.EULER_MODE
            pb.matrix_basis = Matrix.Identity(4)
        for name, e in rig.euler_from_angles(skel, angles).items():
            arm.pose.bones[name].rotation_euler = e
        group.remove(list(range(len(skin.data.vertices))))
        group.add(shown_vertices(ref, digit).tolist(), 1.0, "REPLACE")
        mask.show_viewport = mask.show_render = False
        bpy.context.view_layer.update()
        posed = rig.from_blender(R.evaluated_points([skin]))
        change = (geometry.mesh_volume(posed, ref.skin_faces) - rest_volume) / 1000.0
        mask.show_viewport = mask.show_render = True
        bpy.context.view_layer.update()
        points = rig.to_blender(posed[shown_vertices(ref, digit)])
        side = skel.frames[skel.bone(naming.proximal(digit or 2))][2]       # the MCP's flexion axis (ISB z)
        up = -skel.frames[skel.bone(naming.metacarpal(digit or 3))][1]     # toward the fingers
        M, scale = camera_along(points, rig.to_blender(side) / rig.MM_TO_M, rig.to_blender(up) / rig.MM_TO_M)
        cam.matrix_world = Matrix(M.tolist())
        cam.data.ortho_scale = scale
        cam.data.clip_end = 10.0
        path = out_dir / f"{'corrected' if correctives else 'lbs'}_{k:02d}.png"
        R.render_still(scene, path)
        pictures.append((path, f"{label}: {change:+.2f} cm3"))
    return pictures


def main():
    from anatomic_hand import addon
    from anatomic_hand.addon import render as R
    from anatomic_hand.backend import framing

    out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else ROOT / "docs" / "correctives.png"
    size = int(sys.argv[sys.argv.index("--size") + 1]) if "--size" in sys.argv else 360
    work = out.parent / ".correctives_tiles"
    work.mkdir(parents=True, exist_ok=True)
    addon.register()
    rows = [render_row(False, size, work), render_row(True, size, work)]
    images = [R.read_png(path) for row in rows for path, _ in row]
    sheet = framing.tile(images, columns=len(rows[0]))
    from PIL import Image, ImageDraw, ImageFont

    picture = Image.fromarray(sheet)
    draw = ImageDraw.Draw(picture)
    font = ImageFont.load_default(size=max(11, size // 26))
    cell = (sheet.shape[1] + 8) / len(rows[0])
    for r, row in enumerate(rows):
        for c, (_, label) in enumerate(row):
            draw.text((c * cell + 6, r * (size + 8) + 6), ("LBS  " if r == 0 else "corrected  ") + label,
                      fill="black", font=font)
    tmp = out.with_name(f".{out.name}.tmp.png")
    picture.save(tmp)
    tmp.replace(out)
    for row in rows:
        for path, _ in row:
            path.unlink()
    work.rmdir()
    print(f"wrote {out}: " + "; ".join(f"{lbs[1]} -> {cor[1].split(': ')[1]}" for lbs, cor in zip(*rows)))


if __name__ == "__main__":
    main()
