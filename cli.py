"""Entry point of ``anatomic-hand``: the backend's commands plus the headless Blender ones.

The Blender commands' module is imported only to declare their arguments; bpy itself is imported when one
of them runs, so every other command works without Blender.
"""
import sys

from .backend import cli as backend_cli


def main(argv=None):
    parser = backend_cli.build_parser()
    from .addon import headless

    headless.add_commands(parser.subcommands)
    return backend_cli.main(argv, parser)


if __name__ == "__main__":
    sys.exit(main())
