"""Cycles materials for library shapes: a Principled BSDF with the shape's procedural pattern.

Patterns are evaluated in the shape's own library coordinates, stored on each part's mesh as
the point attribute ``shape_co``, so they stick to the surface while MeshDeform moves it.
The pattern names and their meaning are those of ``animcollage.library.PATTERNS``, the extent
of their marks that of ``animcollage.pov.PATTERN_MARK``, so Cycles and POV-Ray agree. Each
Blender material keeps its library material as JSON in the custom property ``animcollage_material``
(read back by :func:`library_material_of`, e.g. for the POV-Ray export).
"""

import dataclasses
import json
import math

import bpy
import numpy as np

from .. import animcollage
from . import compat

ATTRIBUTE = "shape_co"
PROPERTY = "animcollage_material"
SHARP_ANGLE = math.radians(40)
"""Edges whose faces meet at a sharper angle than this shade sharp (gear teeth, nut edges); the rest smooth."""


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

    mark = animcollage.pov.PATTERN_MARK[pattern]
    xyz = nodes.new("ShaderNodeSeparateXYZ")
    links.new(coords, xyz.inputs[0])
    if pattern in ("seeds", "speckles"):  # dots: distance to the nearest random cell point
        cells = nodes.new("ShaderNodeTexVoronoi")
        cells.inputs["Scale"].default_value = scale
        links.new(coords, cells.inputs["Vector"])
        return math('LESS_THAN', cells.outputs["Distance"], mark)
    if pattern == "rings":
        return math('LESS_THAN', math('FRACT', math('MULTIPLY', xyz.outputs["Z"], scale)), mark)
    # stripes and staves run around the z axis: the azimuth in turns, times the count
    turns = math('DIVIDE', math('ARCTAN2', xyz.outputs["Y"], xyz.outputs["X"]), 2 * np.pi)
    return math('LESS_THAN', math('FRACT', math('MULTIPLY', turns, scale)), mark)


def library_material(name, material):
    """The Blender material for a library :class:`~animcollage.library.Material`, made once per shape name."""
    full = f"AC {name}"
    existing = bpy.data.materials.get(full)
    if existing is not None:
        return existing
    mat = bpy.data.materials.new(full)
    mat[PROPERTY] = json.dumps(dataclasses.asdict(material))
    tree = compat.node_tree(mat)
    nodes, links = tree.nodes, tree.links
    bsdf = nodes.get("Principled BSDF")
    bsdf.inputs["Roughness"].default_value = material.roughness
    bsdf.inputs["Metallic"].default_value = material.metallic
    base = (*material.base_color, 1.0)
    mat.diffuse_color = base  # solid-mode viewport colour
    mat.roughness, mat.metallic = material.roughness, material.metallic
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


def library_material_of(mat):
    """The :class:`~animcollage.library.Material` behind a Blender material.

    That of :func:`library_material` when ``mat`` is one; otherwise a plain surface from the
    material's viewport colour, roughness and metallic; a light grey for None.
    """
    if mat is None:
        return animcollage.library.Material((0.8, 0.8, 0.8), 0.5)
    if PROPERTY in mat:
        fields = json.loads(mat[PROPERTY])
        return animcollage.library.Material(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
    return animcollage.library.Material(tuple(mat.diffuse_color[:3]), mat.roughness, mat.metallic)


def assign(obj, name, material, shape_coordinates):
    """Give ``obj`` the library material of shape ``name`` and its (V, 3) library coordinates as ``shape_co``.

    The mesh shades smooth except across edges sharper than :data:`SHARP_ANGLE`.
    """
    obj.data.set_sharp_from_angle(angle=SHARP_ANGLE)
    attribute = obj.data.attributes.new(ATTRIBUTE, 'FLOAT_VECTOR', 'POINT')
    attribute.data.foreach_set("vector", np.asarray(shape_coordinates, np.float32).ravel())
    obj.data.materials.append(library_material(name, material))
