"""Entry point of ``anatomic-hand``: the backend's commands plus the headless Blender ones.

The Blender commands' module is imported only to declare their arguments; bpy itself is imported when one
of them runs, so every other command works without Blender.
"""
import sys

from .backend import cli as backend_cli


def _demo_with_blender(args):
    """The backend demo, then the rigged hand as a .blend when the bpy module is installed."""
    from argparse import Namespace
    from pathlib import Path

    from .addon import headless

    from .backend.errors import AnatomicHandError

    backend_cli.cmd_demo(args)
    try:
        model = Path(args.out) / "model.npz"
        headless.cmd_blend(Namespace(out=str(Path(args.out) / "hand.blend"), side="right", no_bones=False,
                                     landmarks=True, shape_model=str(model) if model.is_file() else None))
    except AnatomicHandError as e:      # no bpy module: the rest of the demo stands
        print(f"demo: no hand.blend ({e})")


def main(argv=None):
    parser = backend_cli.build_parser()
    from .addon import headless

    headless.add_commands(parser.subcommands)
    parser.subcommands.choices["demo"].set_defaults(func=_demo_with_blender)
    return backend_cli.main(argv, parser)


if __name__ == "__main__":
    sys.exit(main())
