"""Cycles materials for library shapes: a Principled BSDF with the shape's procedural pattern.

Patterns are evaluated in the shape's own library coordinates, stored on each part's mesh as
the point attribute ``shape_co``, so they stick to the surface while MeshDeform moves it.
The pattern names and their meaning are those of ``animcollage.library.PATTERNS``.
"""

import bpy
import numpy as np

ATTRIBUTE = "shape_co"


def _pattern_mask(nodes, links, pattern, scale, coords):
    """A node socket that is 1 on the pattern's marks and 0 elsewhere."""
    def math(op, a, b=None):
        node = nodes.new("ShaderNodeMath")
        node.operation = op
        for socket, value in zip(node.inputs, (a, b)):
            if value is None:
                continue
            if isinstance(value, (int, float)):
                socket.default_value = value
            else:
                links.new(value, socket)
        return node.outputs[0]

    xyz = nodes.new("ShaderNodeSeparateXYZ")
    links.new(coords, xyz.inputs[0])
    if pattern in ("seeds", "speckles"):
        cells = nodes.new("ShaderNodeTexVoronoi")
        cells.inputs["Scale"].default_value = scale
        links.new(coords, cells.inputs["Vector"])
        return math('LESS_THAN', cells.outputs["Distance"], 0.12 if pattern == "seeds" else 0.3)
    if pattern == "rings":
        return math('LESS_THAN', math('FRACT', math('MULTIPLY', xyz.outputs["Z"], scale)), 0.5)
    # stripes and staves run around the z axis: the azimuth in turns, times the count
    turns = math('DIVIDE', math('ARCTAN2', xyz.outputs["Y"], xyz.outputs["X"]), 2 * np.pi)
    phase = math('FRACT', math('MULTIPLY', turns, scale))
    return math('LESS_THAN', phase, 0.5 if pattern == "stripes" else 0.06)


def library_material(name, material):
    """The Blender material for a library :class:`~animcollage.library.Material`, made once per shape name."""
    full = f"AC {name}"
    existing = bpy.data.materials.get(full)
    if existing is not None:
        return existing
    mat = bpy.data.materials.new(full)
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = material.roughness
    bsdf.inputs["Metallic"].default_value = material.metallic
    base = (*material.base_color, 1.0)
    mat.diffuse_color = base  # solid-mode viewport colour
    if material.pattern is None:
        bsdf.inputs["Base Color"].default_value = base
        return mat
    coords = nodes.new("ShaderNodeAttribute")
    coords.attribute_name = ATTRIBUTE
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = 'RGBA'
    mix.inputs["A"].default_value = base
    mix.inputs["B"].default_value = (*material.pattern_color, 1.0)
    links.new(_pattern_mask(nodes, links, material.pattern, material.pattern_scale, coords.outputs["Vector"]),
              mix.inputs["Factor"])
    links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
    return mat


def assign(obj, name, material, shape_coordinates):
    """Give ``obj`` the library material of shape ``name`` and its (V, 3) library coordinates as ``shape_co``."""
    attribute = obj.data.attributes.new(ATTRIBUTE, 'FLOAT_VECTOR', 'POINT')
    attribute.data.foreach_set("vector", np.asarray(shape_coordinates, np.float32).ravel())
    obj.data.materials.append(library_material(name, material))
