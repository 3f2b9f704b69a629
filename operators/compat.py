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


def fcurve(action, datablock, data_path, index: int = 0):
    """The F-curve of ``action`` animating item ``index`` of ``data_path`` of ``datablock`` (whose action it is),
    made if missing.

    Blender 4.4+ actions are layered (slots, ``fcurve_ensure_for_datablock``; 5.0 dropped
    ``Action.fcurves``); 4.2 has only the legacy ``Action.fcurves``.
    """
    if hasattr(action, "fcurve_ensure_for_datablock"):
        return action.fcurve_ensure_for_datablock(datablock, data_path, index=index)
    return action.fcurves.find(data_path, index=index) or action.fcurves.new(data_path, index=index)


def fcurves(datablock):
    """The F-curves animating ``datablock`` (a list; empty when it has no action)."""
    data = datablock.animation_data
    action = data.action if data is not None else None
    if action is None:
        return []
    if hasattr(data, "action_slot"):  # layered actions (4.4+): the channels of the datablock's slot
        from bpy_extras import anim_utils

        bag = anim_utils.action_get_channelbag_for_slot(action, data.action_slot)
        return list(bag.fcurves) if bag is not None else []
    return list(action.fcurves)


def usd_texture_export():
    """The ``wm.usd_export`` argument that writes a material's images beside the USD file.

    Blender 4.5 replaced the ``export_textures`` toggle of 4.2 with ``export_textures_mode``
    (4.5 has both; 5.0 only the mode).
    """
    if bpy.app.version >= (4, 5, 0):
        return {"export_textures_mode": 'NEW'}
    return {"export_textures": True}


def _inputs(modifier):
    """Where a geometry-nodes modifier keeps its input values: ID properties of the modifier keyed by socket
    identifier up to 5.0 (None is returned); from 5.2 on ``modifier.properties.inputs``, an attribute per
    identifier with a ``value``."""
    return modifier.properties.inputs if hasattr(modifier, "properties") else None


def modifier_input(modifier, name):
    """The value of input ``name`` of a geometry-nodes ``modifier``."""
    identifier = modifier.node_group.interface.items_tree[name].identifier
    inputs = _inputs(modifier)
    return modifier[identifier] if inputs is None else getattr(inputs, identifier).value


def set_modifier_input(modifier, name, value):
    """Set input ``name`` of a geometry-nodes ``modifier`` to ``value``."""
    identifier = modifier.node_group.interface.items_tree[name].identifier
    inputs = _inputs(modifier)
    if inputs is None:
        modifier[identifier] = value
    else:
        getattr(inputs, identifier).value = value
