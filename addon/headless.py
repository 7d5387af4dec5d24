"""Headless Blender commands of ``anatomic-hand`` (run with the PyPI bpy module). They call the same code
as the add-on's operators."""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from ..backend import outputs
from ..backend.errors import AnatomicHandError
from .record import MUSCLE_PROP, PROP_OWNER, REFERENCE_PROP, VARIANCE_ATTRIBUTE


class NoBlender(AnatomicHandError):
    """The bpy module is not installed (commands that only add Blender files go on without them)."""


def _bpy():
    """The bpy module with this add-on's classes registered (headless commands use its properties too)."""
    try:
        import bpy
    except ImportError:
        raise NoBlender("this command needs Blender's Python module: pip install 'bpy==5.0.*' "
                        "(Python 3.11)") from None
    if not hasattr(bpy.types.Object, MUSCLE_PROP):
        from . import register

        register()
    return bpy


def cmd_blend(args):
    """A .blend with the rigged hand, made by the same code as "Add > Anatomic Hand"."""
    outputs.check_file(args.out, ".blend", "blend", args.overwrite)
    if args.reference:
        from ..backend.reference_files import read_reference

        read_reference(args.reference)          # a bad folder is refused before Blender starts
    bpy = _bpy()
    from .operators import make_hand

    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = make_hand(bpy.context, args.side, with_bones=not args.no_bones, with_landmarks=args.landmarks,
                    folder=getattr(args, "reference", None), correctives=args.correctives)
    model = getattr(args, "shape_model", None)
    if model:
        from .shape import add_shape_model

        add_shape_model(bpy.context, arm, None if model == "builtin" else model)
    out = Path(args.out)
    with outputs.output_file(out, ".blend", "blend", args.overwrite) as tmp:
        save_copy(bpy, tmp)
    print(f"rigged {args.side} hand written to {out} in {time.perf_counter() - t0:.1f} s")  # noqa: T201


def read_photo(path, what="photo"):
    """The pixels of a photo for ``anatomic-hand warp --photo``: a PNG through the backend's reader, another
    format (JPEG...) through Blender's image loader when the bpy module is installed, else the backend's
    refusal, which names the format. ``(h, w, c)``, rows top down."""
    import numpy as np

    from ..backend import image

    try:
        return image.read_image(path, what)
    except image.OtherFormat as refusal:
        try:
            import bpy
        except ImportError:
            raise refusal from None          # no Blender to read it: the backend's refusal names the format
    try:
        img = bpy.data.images.load(str(path), check_existing=False)
    except RuntimeError as e:
        raise image.ImageError(f"{what} {path}: Blender cannot read it ({e})") from None
    try:
        (w, h), channels = img.size, img.channels
        if not w or not h:
            raise image.ImageError(f"{what} {path}: Blender reads no pixels from it (a damaged file?)")
        px = np.empty(w * h * channels, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return image.from_blender(px, w, h, channels)


def save_copy(bpy, path):
    """Save the open file as a compressed copy at ``path`` (a name that does not exist yet, so Blender keeps
    no ``.blend1`` backup of it)."""
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True, compress=True)


def add_commands(sub):
    from ..backend.cli import add_out, add_side, count, real

    b = sub.add_parser("blend", help="write a .blend with the rigged hand (needs the bpy module)")
    add_out(b, "file", ".blend file to write")
    add_side(b)
    b.add_argument("--no-bones", action="store_true", help="leave out the bone meshes")
    b.add_argument("--landmarks", action="store_true", help="add the 22 landmarks as empties")
    b.add_argument("--correctives", action="store_true",
                   help="experimental: add the pose correctives as bone-driven shape keys (docs/correctives.md)")
    b.add_argument("--reference", default=None, metavar="DIR",
                   help="a personal hand (warp --out) or reference folder instead of the built-in reference")
    b.add_argument("--shape-model", default=None, metavar="MODEL",
                   help="add shape-key sliders from a model.npz (or 'builtin' for the built-in model)")
    b.set_defaults(func=cmd_blend)

    r = sub.add_parser("render", help="batch renders with Cycles (CPU) and a contact sheet (needs the bpy module)")
    r.add_argument("what", choices=("model", "random", "animation", "blend", "scan", "turntable"),
                   help="model: modes at SDs; random: random hands; animation: a keyframe JSON baked and rendered; "
                        "blend: a .blend's frames; scan: a fit folder's registered.ply over its scan; turntable: a "
                        "mesh or .blend turning once around the vertical")
    r.add_argument("source", nargs="?", default=None,
                   help="model.npz or 'builtin' (model, random), KEYS.json (animation), FILE.blend, FIT_DIR (scan), "
                        "MESH or FILE.blend (turntable)")
    add_out(r, "folder", "folder for the PNGs, contact_sheet.png and render_report.json")
    r.add_argument("--samples", type=count(1, 4096), default=24, help="Cycles samples (denoised)")
    r.add_argument("--resolution", default="1024x1280", help="WIDTHxHEIGHT")
    r.add_argument("--no-denoise", dest="denoise", action="store_false", help="leave OpenImageDenoise off")
    r.add_argument("--no-labels", dest="labels", action="store_false", help="no name in each picture's corner")
    r.add_argument("--video", default=None, metavar="FILE.mp4",
                   help="animation, blend, turntable: also write the pictures as an H.264 video (Blender's FFmpeg)")
    r.add_argument("--fps", type=count(1, 240), default=24, help="the video's frames per second")
    r.add_argument("--background", choices=("studio", "transparent"), default="studio")
    r.add_argument("--view", choices=("palmar", "dorsal"), default="palmar")
    r.add_argument("--modes", type=count(1, 100), default=4, help="model: the first modes; random: vary this many")
    r.add_argument("--sd", type=real(-5.0, 5.0), nargs="+", default=[-3.0, 0.0, 3.0],
                   help="model: standard deviations")
    r.add_argument("--count", type=count(1, 500), default=8, help="random: how many hands; turntable: frames")
    r.add_argument("--seed", type=count(0, 2 ** 32 - 1), default=0)
    r.add_argument("--step", type=count(1, 100000), default=4, help="animation: render every STEP-th frame")
    r.add_argument("--frames", default=None, help="blend: START:END[:STEP] (default: the current frame)")
    r.add_argument("--scan", default=None, help="scan: the scan file that was fitted")
    r.add_argument("--units", choices=("mm", "cm", "m"), default="mm", help="scan: units of the scan")
    r.add_argument("--columns", type=count(1, 100), default=None, help="columns of the contact sheet")
    add_side(r)
    r.set_defaults(func=cmd_render)


RENDER_RATE = 2e6           # pixel-samples per second of Cycles on one CPU core, hand alone (make demo's renders)
MAX_RENDER_HOURS = 4.0     # a batch estimated to take longer is refused at the door


def _resolution(text):
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise AnatomicHandError(f"--resolution must look like 480x640, got {text!r}") from None
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise AnatomicHandError("--resolution must be between 16 and 8192 pixels a side")
    return w, h


def _hand_frame(arm):
    """World positions of the wrist and the elbow of a hand armature (for framing the hand)."""
    from ..backend import naming

    side = arm[PROP_OWNER]
    wrist = arm.pose.bones[naming.full_name(naming.WRIST, side)].head
    elbow = arm.pose.bones[naming.full_name(naming.HUMERUS, side)].head
    return tuple(arm.matrix_world @ wrist), tuple(arm.matrix_world @ elbow)


def _model_jobs(bpy, args, settings):
    """Modes at chosen SDs (``model``) or random hands (``random``) on the rigged hand's shape keys."""
    from ..backend import builtin, framing, shape_model
    from . import render as R
    from .operators import make_hand
    from .shape import add_shape_model, set_shape_values, sync_rig

    scene = bpy.context.scene
    path = None if args.source in (None, "builtin") else args.source
    model = builtin.load(path, args.side)
    arm = make_hand(bpy.context, args.side, with_bones=False, with_landmarks=False)
    skin = add_shape_model(bpy.context, arm, path, model=model)
    K = model.n_modes
    if args.what == "model":
        coeffs = []
        for k in range(min(args.modes, K)):
            for sd in args.sd:
                z = [0.0] * K
                z[k] = sd
                coeffs.append((f"mode{k + 1:02d}_{sd:+.1f}sd", z, k))
        # the skin coloured by the mode's per-vertex variance (1 = its largest) through a Color Ramp
        skin.data.attributes.new(VARIANCE_ATTRIBUTE, "FLOAT", "POINT")
        R.set_material(skin, R.material("Anatomic Hand variance", R.SKIN_COLOUR, ramp_attribute=VARIANCE_ATTRIBUTE))
    else:
        coeffs = [(f"random_{i:03d}", z.tolist(), None)
                  for i, z in enumerate(shape_model.sample(model, args.count, args.seed, n_modes=args.modes))]
        R.set_material(skin, R.material("Anatomic Hand skin", R.SKIN_COLOUR))

    def colours(k):
        if k is not None:
            values = framing.ramp_values(shape_model.vertex_variance(model, k))
            skin.data.attributes[VARIANCE_ATTRIBUTE].data.foreach_set("value", values)

    points = []
    for _, z, _ in coeffs[:: max(1, len(coeffs) // 6)] + coeffs[-1:]:
        set_shape_values(arm, z)
        sync_rig(bpy.context, arm)
        bpy.context.view_layer.update()
        points.append(R.evaluated_points([skin]))
    import numpy as np

    R.frame_camera(scene, np.concatenate(points), settings, *_hand_frame(arm))

    def job(z, k):
        def prepare():
            set_shape_values(arm, z)
            sync_rig(bpy.context, arm)
            colours(k)
        return prepare

    return [(name, job(z, k)) for name, z, k in coeffs]


def _animation_jobs(bpy, args, settings):
    from ..backend import io
    from ..backend.muscles import keys as K
    from ..backend.muscles import table
    from . import render as R
    from .muscles import bake_muscles
    from .operators import make_hand
    from .shape import hand_parts

    k = K.parse_keys(io.read_json(args.source, "keyframe file"), [m.id for m in table.PSEUDO_MUSCLES])
    scene = bpy.context.scene
    arm = make_hand(bpy.context, args.side, with_bones=False, with_landmarks=False)
    for mid, (frames, values) in k.muscles.items():
        for f, v in zip(frames, values):
            setattr(getattr(arm, MUSCLE_PROP), mid, float(v))
            arm.keyframe_insert(f"{MUSCLE_PROP}.{mid}", frame=f)
    scene.frame_start, scene.frame_end = k.first_frame, k.last_frame
    scene.render.fps = int(round(k.fps))
    bake_muscles(bpy.context, arm)
    skin, _, _ = hand_parts(arm)
    R.set_material(skin, R.material("Anatomic Hand skin", R.SKIN_COLOUR))
    import numpy as np

    frames = list(range(scene.frame_start, scene.frame_end + 1, max(1, args.step)))
    pts = []
    for f in (frames[0], frames[len(frames) // 2], frames[-1]):
        scene.frame_set(f)
        pts.append(R.evaluated_points([skin]))
    R.frame_camera(scene, np.concatenate(pts), settings, *_hand_frame(arm))
    return [(f"frame_{f:04d}", (lambda f=f: scene.frame_set(f))) for f in frames]


def _open_blend(bpy, path: Path, settings):
    """Open a .blend for rendering: ``(its scene, set up for ``settings``, and its visible meshes)``."""
    from . import render as R

    if not path.is_file():
        raise AnatomicHandError(f"{path} does not exist")
    try:
        bpy.ops.wm.open_mainfile(filepath=str(path))
    except RuntimeError as e:
        raise AnatomicHandError(f"cannot open {path}: {e}") from None
    scene = bpy.context.scene
    R.setup_scene(scene, settings)
    return scene, [ob for ob in scene.objects if ob.type == "MESH" and ob.visible_get()]


def _blend_jobs(bpy, args, settings):
    from . import render as R

    path = Path(args.source)
    scene, meshes = _open_blend(bpy, path, settings)
    if scene.camera is None:
        if not meshes:
            raise AnatomicHandError(f"{path} has no camera and no visible mesh to frame")
        R.frame_camera(scene, R.evaluated_points(meshes), settings)
    else:
        R.follow_camera(scene, scene.camera, settings)
    frames = [scene.frame_current] if not args.frames else _frames(args.frames)
    return [(f"frame_{f:04d}", (lambda f=f: scene.frame_set(f))) for f in frames]


def _frames(text):
    try:
        parts = [int(x) for x in text.split(":")]
    except ValueError:
        raise AnatomicHandError(f"--frames must be START:END[:STEP], got {text!r}") from None
    start, end = parts[0], parts[1] if len(parts) > 1 else parts[0]
    step = parts[2] if len(parts) > 2 else 1
    if end < start or step < 1:
        raise AnatomicHandError("--frames needs START <= END and STEP >= 1")
    return list(range(start, end + 1, step))


def _scan_jobs(bpy, args, settings):
    from ..backend import io, rig
    from . import render as R
    from .build import _new_mesh

    fit = Path(args.source)
    if not (fit / "registered.ply").is_file():
        raise AnatomicHandError(f"{fit} is not a fit folder (no registered.ply)")
    if not args.scan:
        raise AnatomicHandError("render scan needs --scan SCAN.ply (the scan that was fitted)")
    scene = bpy.context.scene
    # turn the scan's frame so the fitted hand faces the camera as the reference does (the fit's placement)
    placement = io.read_json(fit / "pose.json", "fit pose") if (fit / "pose.json").is_file() else {}
    undo = rig.undo_placement(placement.get("root_rotation_rotvec", [0, 0, 0]),
                              placement.get("root_translation", [0, 0, 0]))
    objs = []
    for name, path, colour in (("registered", fit / "registered.ply", R.SKIN_COLOUR),
                               ("scan", Path(args.scan), R.SCAN_COLOUR[:3] + (0.45,))):
        v, f = io.read_mesh(path, args.units)
        ob = bpy.data.objects.new(name, _new_mesh(name, rig.to_blender(rig.transform_points(v, undo)), f))
        scene.collection.objects.link(ob)
        R.set_material(ob, R.material(f"Anatomic Hand {name}", colour))
        objs.append(ob)
    points = R.evaluated_points(objs[:1])
    jobs = []
    for view in ("palmar", "dorsal"):
        def prepare(view=view):
            R.frame_camera(scene, points, dataclasses.replace(settings, view=view))
        jobs.append((f"registered_over_scan_{view}", prepare))
    return jobs


def _turntable_jobs(bpy, args, settings):
    """A mesh file (``--units``) or the visible meshes of a .blend, turning once about the vertical through
    their centre, in ``--count`` pictures; framed once for every angle."""
    from ..backend import framing, io, rig
    from . import render as R
    from .build import _new_mesh

    path = Path(args.source)
    scene = bpy.context.scene
    if path.suffix == ".blend":
        scene, meshes = _open_blend(bpy, path, settings)
        if not meshes:
            raise AnatomicHandError(f"{path} has no visible mesh to turn")
    else:
        v, f = io.read_mesh(path, args.units)
        ob = bpy.data.objects.new(path.stem, _new_mesh(path.stem, rig.to_blender(v), f))
        scene.collection.objects.link(ob)
        R.set_material(ob, R.material("Anatomic Hand skin", R.SKIN_COLOUR))
        meshes = [ob]
    centre, angles, framed = framing.turntable(R.evaluated_points(meshes), args.count)
    pivot = bpy.data.objects.new("Anatomic Hand turntable", None)
    scene.collection.objects.link(pivot)
    pivot.location = tuple(centre)
    bpy.context.view_layer.update()        # the parent inverses below must see the moved pivot, not the stale one
    # what turns: the top of each mesh's parent chain, and of the armatures that deform it (a rigged hand's
    # skin hangs off its armature, its bone meshes off bones)
    tops = set()
    for ob in meshes:
        owners = [ob] + [m.object for m in ob.modifiers if m.type == "ARMATURE" and m.object is not None]
        for o in owners:
            while o.parent is not None:
                o = o.parent
            tops.add(o)
    for ob in tops:
        world = ob.matrix_world.copy()
        ob.parent = pivot
        ob.matrix_parent_inverse = pivot.matrix_world.inverted()
        ob.matrix_world = world
    R.frame_camera(scene, framed, settings)

    def turn(a):
        pivot.rotation_euler = (0.0, 0.0, a)
    return [(f"turn_{k:03d}", (lambda a=a: turn(a))) for k, a in enumerate(angles)]


def cmd_render(args):
    """Batch renders with Cycles on the CPU and a contact sheet (see addon/render.py)."""
    outputs.check_folder(args.out, args.overwrite, "render")
    if args.what in ("animation", "blend", "scan", "turntable") and not args.source:
        raise AnatomicHandError(f"render {args.what} needs its source: "
                                + {"animation": "KEYS.json", "blend": "FILE.blend", "scan": "FIT_DIR",
                                   "turntable": "a mesh file or FILE.blend"}[args.what])
    if args.video is not None:
        if args.what in ("model", "random", "scan"):
            raise AnatomicHandError(f"--video is for animation, blend and turntable renders, not {args.what}")
        outputs.check_file(args.video, ".mp4", "render", args.overwrite)
    settings = render_settings(args)
    _check_render_time(_picture_count(args), settings)
    bpy = _bpy()
    from . import render as R

    opens_blend = args.what == "blend" or (args.what == "turntable" and str(args.source).endswith(".blend"))
    if not opens_blend:
        bpy.ops.wm.read_factory_settings(use_empty=True)
    make = {"model": _model_jobs, "random": _model_jobs, "animation": _animation_jobs, "blend": _blend_jobs,
            "scan": _scan_jobs, "turntable": _turntable_jobs}[args.what]
    if not opens_blend:
        R.setup_scene(bpy.context.scene, settings)
    jobs = make(bpy, args, settings)
    if not jobs:
        raise AnatomicHandError("nothing to render")
    out = Path(args.out)
    with outputs.output_folder(out, "render", args.overwrite) as tmp:
        rep = R.run_batch(jobs, tmp, bpy.context.scene, args.columns)
        if not rep["pictures"]:
            raise AnatomicHandError(f"every picture failed: {rep['failures'][0]['reason']}")
        if args.video is not None:
            with outputs.output_file(args.video, ".mp4", "render", args.overwrite) as video:
                R.write_video([tmp / p for p in rep["pictures"]], video, args.fps)
            rep["video"] = str(args.video)
    print(f"{len(rep['pictures'])} pictures rendered into {out} in {rep['seconds']:.0f} s"  # noqa: T201
          + (f", contact sheet {out}/contact_sheet.png" if rep.get("contact_sheet") else "")
          + (f", video {args.video}" if rep.get("video") else "")
          + (f"; {len(rep['failures'])} failed (see {out}/render_report.json)" if rep["failures"] else ""))


def _picture_count(args) -> int:
    """How many pictures a render command makes (at most), known before Blender starts."""
    if args.what == "model":
        return args.modes * len(args.sd)
    if args.what == "random":
        return args.count
    if args.what == "animation":
        from ..backend import io
        from ..backend.muscles import keys, table

        k = keys.parse_keys(io.read_json(args.source, "keyframe file"), [m.id for m in table.PSEUDO_MUSCLES],
                            Path(args.source).name)
        return -(-(k.last_frame - k.first_frame + 1) // args.step)
    if args.what == "blend":
        return len(_frames(args.frames)) if args.frames else 1
    if args.what == "turntable":
        return args.count
    return 2


def _check_render_time(pictures, settings):
    w, h = settings.resolution
    hours = pictures * w * h * settings.samples / RENDER_RATE / 3600
    if hours > MAX_RENDER_HOURS:
        raise AnatomicHandError(f"{pictures} pictures of {w}x{h} at {settings.samples} samples would take about "
                                f"{hours:.0f} hours on the CPU; render fewer, smaller or with fewer samples")


def render_settings(args):
    """The render settings of the command's options, checked before Blender starts."""
    from .render import Settings

    return Settings(samples=args.samples, resolution=_resolution(args.resolution), background=args.background,
                    view=args.view, denoise=args.denoise, labels=args.labels)


def demo_blend(out: Path):
    """``demo/hand.blend``: the rigged hand with the built-in shape model's sliders, the demo's fist baked from
    muscle contractions, and the personal hand warped from the example photo points beside it."""
    bpy = _bpy()
    from ..backend import io, naming, rig
    from ..backend.reference_files import read_presets, read_reference
    from .build import build_hand
    from .muscles import bake_muscles
    from .operators import make_hand
    from .shape import add_shape_model

    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0     # no hand.blend1 when the demo runs again
    context = bpy.context
    arm = make_hand(context, "right", with_bones=True, with_landmarks=True)
    add_shape_model(context, arm, str(out / "model.npz"))
    doc = io.read_json(out / "fist_keys.json", "keyframe file")
    props = getattr(arm, MUSCLE_PROP)
    frames = []
    for key in doc["keys"]:
        for mid, value in key["muscles"].items():
            setattr(props, mid, float(value))
            arm.keyframe_insert(f"{MUSCLE_PROP}.{mid}", frame=key["frame"])
        frames.append(key["frame"])
    scene = context.scene
    scene.frame_start, scene.frame_end = int(min(frames)), int(max(frames))
    personal, _ = read_reference(out / "personal_hand")
    plan = rig.build_plan(personal, with_bones=True, with_landmarks=False,
                          tuning=read_presets(out / "personal_hand"))     # its presets, fitted to its skin
    plan = rig.RigPlan(**{**plan.__dict__, "armature_name": naming.full_name(naming.PERSONAL_ARMATURE, "right"),
                          "skin_name": naming.full_name(naming.PERSONAL_SKIN, "right")})
    other = build_hand(context, plan)
    other.location = (0.25, 0.0, 0.0)
    other[REFERENCE_PROP] = str((out / "personal_hand").resolve())
    # saved under a hidden name first so that the bake's skin cache goes beside it (the Mesh Cache modifier's
    # path is relative to the .blend); hand.blend is replaced only by the finished file
    partial = out / ".hand.partial.blend"
    try:
        bpy.ops.wm.save_as_mainfile(filepath=str(partial))
        context.view_layer.objects.active = arm
        bake_muscles(context, arm)
        with outputs.output_file(out / "hand.blend", ".blend", "demo", overwrite=True) as tmp:
            save_copy(bpy, tmp)
    finally:
        partial.unlink(missing_ok=True)


def _render(argv):
    """``anatomic-hand render ARGV...`` through the command's own parser (the demo's renders)."""
    from ..backend import cli as backend_cli

    parser = backend_cli.build_parser()
    add_commands(parser.subcommands)
    cmd_render(parser.parse_args(["render", *map(str, argv)]))


def demo_renders(out: Path, samples=8, resolution="300x400", overwrite=False):
    """Renders of the demo (the first two modes of the model, random hands, the baked fist) with one contact
    sheet of them all, then the README's picture (:func:`demo_picture`)."""
    from ..backend import framing, io
    from . import render as R

    common = ["--samples", samples, "--resolution", resolution, "--seed", 3] + (["--overwrite"] if overwrite else [])
    pictures_done = []
    for sub, argv in (("modes", ["model", out / "model.npz", "--modes", 2, "--sd", -3.0, 3.0]),
                      ("random", ["random", out / "model.npz", "--modes", 6, "--count", 4]),
                      ("fist", ["animation", out / "fist_keys.json", "--step", 6])):
        _render(argv + ["--out", out / "renders" / sub] + common)
        rep = io.read_json(out / "renders" / sub / "render_report.json", "render report")
        pictures_done += [out / "renders" / sub / p for p in rep["pictures"]]
    sheet = framing.tile([R.read_png(p) for p in pictures_done], columns=6)
    with outputs.output_file(out / "renders" / "contact_sheet.png", ".png", "demo", overwrite=True) as tmp:
        R.write_png(tmp, sheet)
    demo_picture(out)


PICTURE_SIZE = (512, 640)      # each of the README picture's five
PICTURE_SAMPLES = 24


def demo_picture(out: Path):
    """``renders/readme.png``, the README's picture (``docs/hand_gallery.png`` is a copy): the reference
    hand, its Fist preset, the built-in model's first two modes at +3 SD and the demo's personal hand, at the
    render command's quality."""
    bpy = _bpy()
    from ..backend import builtin, control_drivers, framing
    from . import render as R
    from .operators import make_hand
    from .properties import set_controls
    from .shape import add_shape_model, hand_parts, set_shape_values, sync_rig

    bpy.ops.wm.read_factory_settings(use_empty=True)
    settings = R.Settings(samples=PICTURE_SAMPLES, resolution=PICTURE_SIZE)
    scene = bpy.context.scene
    R.setup_scene(scene, settings)
    kept = {ob.name for ob in scene.objects}           # the lamps

    shared = {}           # one scale for all five, the largest hand's (the first mode is mostly size)

    def hand(folder=None, pose=None, mode=None):
        def prepare():
            for ob in [o for o in scene.objects if o.name not in kept and o.type != "CAMERA"
                       and o.name != "Anatomic Hand label"]:
                bpy.data.objects.remove(ob)
            arm = make_hand(bpy.context, "right", with_bones=False, with_landmarks=False, folder=folder)
            if mode is not None:
                add_shape_model(bpy.context, arm, model=builtin.model("right"))
                z = [0.0] * (mode + 1)
                z[mode] = 3.0
                set_shape_values(arm, z)
                sync_rig(bpy.context, arm)
            if pose is not None:
                set_controls(arm, control_drivers.preset_controls(pose))
            skin = hand_parts(arm)[0]
            R.set_material(skin, R.material("Anatomic Hand skin", R.SKIN_COLOUR))
            bpy.context.view_layer.update()
            cam = R.frame_camera(scene, R.evaluated_points([skin]), settings, *_hand_frame(arm),
                                 ortho_scale=shared.get("scale"))
            shared.setdefault("scale", cam.data.ortho_scale)
        return prepare

    hand(mode=0)()                # sets the shared scale: the first mode at +3 SD is the largest hand
    jobs = [("reference_hand", hand()), ("fist_preset", hand(pose="fist")), ("mode01_+3.0sd", hand(mode=0)),
            ("mode02_+3.0sd", hand(mode=1)), ("personal_hand", hand(folder=out / "personal_hand"))]
    folder = out / "renders" / "readme"
    with outputs.output_folder(folder, "render", overwrite=True) as tmp:
        rep = R.run_batch(jobs, tmp, scene, columns=len(jobs))
    if rep["failures"]:
        raise AnatomicHandError(f"the README picture's {rep['failures'][0]['picture']} failed: "
                                f"{rep['failures'][0]['reason']}")
    sheet = framing.tile([R.read_png(folder / p) for p in rep["pictures"]], columns=len(jobs))
    with outputs.output_file(out / "renders" / "readme.png", ".png", "demo", overwrite=True) as tmp:
        R.write_png(tmp, sheet)


def rig_blend(mesh_path, rigged, factor, out: Path):
    """``rigged.blend``: the mesh file (in its own units scaled to metres) bound to its fitted armature."""
    bpy = _bpy()
    from ..backend import io, rig
    from .build import _new_mesh
    from .rigging import apply_rig

    bpy.ops.wm.read_factory_settings(use_empty=True)
    raw, f = io.read_mesh(mesh_path, "mm", check_size=False)
    v_mm = raw * factor
    ob = bpy.data.objects.new(Path(mesh_path).stem, _new_mesh(Path(mesh_path).stem, rig.to_blender(v_mm), f))
    bpy.context.scene.collection.objects.link(ob)
    apply_rig(bpy.context, ob, rigged, v_mm)
    save_copy(bpy, out / "rigged.blend")          # out is the command's temporary output folder
