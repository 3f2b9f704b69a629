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

