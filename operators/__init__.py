"""All Blender operators of the extension (ids ``animcollage.*``), their menu entries, and the command
``blender -c animcollage …`` (:func:`commands.command`).

Modules reach the core by relative import (``from .. import animcollage``). To add an operator: put its class in
``classes`` (and a menu entry in ``register``/``unregister`` if it has one).
"""

import bpy

from . import (collage_export, commands, import_obj_sequence, pov_export, preferences, reuse, shapes,
               stage_operators, state, thumbnails)

_command = []  # its handle, between register() and unregister()

classes = (
    import_obj_sequence.ANIMCOLLAGE_OT_import_obj_sequence,
    pov_export.ANIMCOLLAGE_OT_export_pov,
    *collage_export.classes,
    *preferences.classes,
    *state.classes,
    *stage_operators.classes,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    state.register()
    thumbnails.register()
    shapes.register()
    reuse.register()
    bpy.types.TOPBAR_MT_file_import.append(import_obj_sequence.menu_func_import)
    bpy.types.TOPBAR_MT_file_export.append(pov_export.menu_func_export)
    bpy.types.TOPBAR_MT_file_export.append(collage_export.menu_func_export)
    _command.append(bpy.utils.register_cli_command(commands.COMMAND, commands.command))


def unregister():
    for handle in _command:
        bpy.utils.unregister_cli_command(handle)
    _command.clear()
    reuse.unregister()
    shapes.unregister()
    bpy.types.TOPBAR_MT_file_export.remove(collage_export.menu_func_export)
    bpy.types.TOPBAR_MT_file_export.remove(pov_export.menu_func_export)
    bpy.types.TOPBAR_MT_file_import.remove(import_obj_sequence.menu_func_import)
    thumbnails.unregister()
    state.unregister()
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
