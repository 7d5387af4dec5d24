"""Entry point of ``anatomic-hand``: the backend's commands plus the headless Blender ones.

The Blender commands' module is imported only to declare their arguments; bpy itself is imported when one
of them runs, so every other command works without Blender.
"""
import sys

from .backend import cli as backend_cli


def _demo_with_blender(args):
    """The backend demo, then hand.blend (rig, shape sliders, a baked fist) and a contact sheet of renders,
    when the bpy module is installed."""
    import time
    from pathlib import Path

    from .addon import headless

    backend_cli.cmd_demo(args)
    out = Path(args.out)
    try:
        t0 = time.perf_counter()
        headless.demo_blend(out)
        print(f"demo: {out}/hand.blend: the rigged hand with shape-key sliders, the fist baked from muscle "
              f"contractions (Action + Mesh Cache) and the personal hand ({time.perf_counter() - t0:.0f} s)")
        t0 = time.perf_counter()
        headless.demo_renders(out, overwrite=args.overwrite)
        print(f"demo: renders and {out}/renders/contact_sheet.png ({time.perf_counter() - t0:.0f} s)")
    except headless.NoBlender as e:      # no bpy module: the rest of the demo stands
        print(f"demo: no hand.blend or renders ({e})")
    print(f"demo: everything is in {out}/")


def _rig_with_blender(args):
    """The backend's rig command, then rigged.blend when the bpy module is installed."""
    from pathlib import Path

    from .addon import headless

    missing = []

    def blend(folder, rigged, factor):
        try:
            headless.rig_blend(args.mesh, rigged, factor, Path(folder))
        except headless.NoBlender as e:      # no bpy module: skeleton.json and weights.npz stand
            missing.append(str(e))

    backend_cli.cmd_rig(args, also=blend)
    print(f"no rigged.blend ({missing[0]})" if missing else f"rigged mesh written to {args.out}/rigged.blend")


def main(argv=None):
    parser = backend_cli.build_parser()
    from .addon import headless

    headless.add_commands(parser.subcommands)
    parser.subcommands.choices["demo"].set_defaults(func=_demo_with_blender)
    parser.subcommands.choices["rig"].set_defaults(func=_rig_with_blender)
    parser.subcommands.choices["warp"].set_defaults(read_photo=headless.read_photo)    # JPEG and the rest via bpy
    return backend_cli.main(argv, parser)


if __name__ == "__main__":
    sys.exit(main())
