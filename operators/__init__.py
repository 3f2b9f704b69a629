"""All Blender operators of the extension (ids ``animcollage.*``) and their menu entries.

Modules reach the core only through :mod:`._core`. To add an operator: put its class in
``classes`` (and a menu entry in ``register``/``unregister`` if it has one).
"""

import bpy

from . import import_obj_sequence

classes = (
    import_obj_sequence.ANIMCOLLAGE_OT_import_obj_sequence,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.TOPBAR_MT_file_import.append(import_obj_sequence.menu_func_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(import_obj_sequence.menu_func_import)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
