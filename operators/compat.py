"""What differs between the Blender versions the extension supports (4.2 LTS to 5.x), in one place."""

import bpy


def node_tree(idblock):
    """The shader node tree of a material or world.

    Before Blender 5.0 a new material or world has none until ``use_nodes`` is set (which adds
    the default Principled BSDF or Background); from 5.0 on it always has one and ``use_nodes``
    is deprecated, so it is only touched before 5.0.
    """
    if bpy.app.version < (5, 0, 0) and not idblock.use_nodes:
        idblock.use_nodes = True
    return idblock.node_tree


def fcurve(action, datablock, data_path):
    """The F-curve of ``action`` animating ``data_path`` of ``datablock`` (whose action it is), made if missing.

    Blender 4.4+ actions are layered (slots, ``fcurve_ensure_for_datablock``; 5.0 dropped
    ``Action.fcurves``); 4.2 has only the legacy ``Action.fcurves``.
    """
    if hasattr(action, "fcurve_ensure_for_datablock"):
        return action.fcurve_ensure_for_datablock(datablock, data_path)
    return action.fcurves.find(data_path) or action.fcurves.new(data_path)
