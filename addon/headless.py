"""Headless Blender commands of ``anatomic-hand`` (run with the PyPI bpy module). They call the same code
as the add-on's operators."""
from __future__ import annotations

import time
from pathlib import Path

from ..backend.errors import AnatomicHandError


def _bpy():
    try:
        import bpy
    except ImportError:
        raise AnatomicHandError("this command needs Blender's Python module: pip install 'bpy==5.0.*' "
                                "(Python 3.11)") from None
    return bpy


def cmd_blend(args):
    """A .blend with the rigged hand, made by the same code as "Add > Anatomic Hand"."""
    bpy = _bpy()
    from ..backend import io
    from .operators import make_hand

    t0 = time.perf_counter()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    arm = make_hand(bpy.context, args.side, with_bones=not args.no_bones, with_landmarks=args.landmarks)
    model = getattr(args, "shape_model", None)
    if model:
        from .shape import add_shape_model

        add_shape_model(bpy.context, arm, None if model == "builtin" else model)
    out = Path(args.out)
    with io.atomic_path(out) as tmp:
        bpy.ops.wm.save_as_mainfile(filepath=str(tmp), copy=True, compress=True)
    print(f"rigged {args.side} hand written to {out} in {time.perf_counter() - t0:.1f} s")  # noqa: T201


def add_commands(sub):
    b = sub.add_parser("blend", help="write a .blend with the rigged hand (needs the bpy module)")
    b.add_argument("--out", required=True, help=".blend file to write")
    b.add_argument("--side", choices=("right", "left"), default="right")
    b.add_argument("--no-bones", action="store_true", help="leave out the bone meshes")
    b.add_argument("--landmarks", action="store_true", help="add the 22 landmarks as empties")
    b.add_argument("--shape-model", default=None, metavar="MODEL",
                   help="add shape-key sliders from a model.npz (or 'builtin' for the built-in model)")
    b.set_defaults(func=cmd_blend)
