"""Anatomic Hand: the package root is the Blender extension and the pip package ``anatomic_hand``.

Importing it never needs Blender: the add-on (``.addon``, which uses bpy) is imported inside
:func:`register`, so ``import anatomic_hand.backend`` works in plain Python.
"""


def register():
    import os

    import bpy

    from . import addon

    try:  # installed as an extension: keep the reference-hand cache in the extension's user folder
        os.environ.setdefault("ANATOMIC_HAND_CACHE",
                              bpy.utils.extension_path_user(__package__, path="cache", create=True))
    except ValueError:
        pass  # a legacy add-on install: the default cache folder is used
    addon.register()


def unregister():
    from . import addon

    addon.unregister()
