"""Blender add-on layer (bpy + mathutils): operators, panels and properties that turn backend results into
Blender data. No geometry or numerics here; see ``backend/rig.py`` for the plan it applies.

The bpy modules are imported in :func:`register`, so ``anatomic_hand.addon.headless`` can declare its
command-line arguments without Blender.
"""


def _modules():
    from . import files, muscles, operators, panels, shape

    return (files, muscles, operators, panels, shape)


def register():
    for m in _modules():
        m.register()


def unregister():
    for m in reversed(_modules()):
        m.unregister()
