"""Anatomic Hand: the package root is the Blender extension and the pip package ``anatomic_hand``.

Importing it never needs Blender: the add-on (``.addon``, which uses bpy) is imported inside
:func:`register`, so ``import anatomic_hand.backend`` works in plain Python.
"""


def register():
    from . import addon

    addon.register()


def unregister():
    from . import addon

    addon.unregister()
