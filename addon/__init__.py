"""Blender add-on layer (bpy + mathutils). Turns backend results into Blender data; no numerics here."""


def register():
    pass


def unregister():
    pass
