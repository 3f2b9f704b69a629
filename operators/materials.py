"""Cycles materials for library shapes: a Principled BSDF with the shape's procedural pattern or texture.

Patterns are evaluated in the shape's own library coordinates, stored on each part's mesh as
the point attribute :data:`names.SHAPE_COORDINATES`, so they stick to the surface while MeshDeform moves it.
The pattern names and their meaning are those of ``animcollage.library.model.PATTERNS``, the extent
of their marks that of ``animcollage.output.pov.PATTERN_MARK``, so Cycles and POV-Ray agree. Each
Blender material keeps its library material as JSON in the custom property :data:`names.MATERIAL`
(read back by :func:`library_material_of`, e.g. for the POV-Ray export). A user shape's texture is an
image packed into the .blend, so the file renders on its own. Both are made once per shape and found
again by the shape's name in their custom property :data:`names.SHAPE` (an artist's material or image
named like them is left alone).
"""

import dataclasses
import json
import math

import bpy
import numpy as np

from .. import animcollage
from . import compat, names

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

    mark = animcollage.output.pov.PATTERN_MARK[pattern]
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


def _made_for(datablocks, name):
    """The one of ``datablocks`` (materials or images) made for the shape ``name`` (:data:`names.SHAPE`), or None."""
    return next((d for d in datablocks if d.get(names.SHAPE) == name), None)


def library_material(name, material):
    """The Blender material for a library :class:`~animcollage.library.model.Material`, made once per shape name."""
    existing = _made_for(bpy.data.materials, name)
    if existing is not None:
        return existing
    mat = bpy.data.materials.new(names.material_name(name))
    mat[names.SHAPE] = name
    mat[names.MATERIAL] = json.dumps(dataclasses.asdict(material))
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
    coords.attribute_name = names.SHAPE_COORDINATES
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = 'RGBA'
    mix.inputs["A"].default_value = base
    mix.inputs["B"].default_value = (*material.pattern_color, 1.0)
    links.new(_pattern_mask(nodes, links, material.pattern, material.pattern_scale, coords.outputs["Vector"]),
              mix.inputs["Factor"])
    links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
    return mat


def library_material_of(mat):
    """The :class:`~animcollage.library.model.Material` behind a Blender material.

    That of :func:`library_material` when ``mat`` is one; otherwise a plain surface from the
    material's Principled BSDF (its unlinked Base Color, Roughness and Metallic; an image's mean
    colour where one gives the Base Color) or, without one, its viewport colour, roughness and
    metallic; a light grey for None.
    """
    if mat is None:
        return animcollage.library.model.Material((0.8, 0.8, 0.8), 0.5)
    if names.MATERIAL in mat:
        fields = json.loads(mat[names.MATERIAL])
        return animcollage.library.model.Material(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})
    bsdf = next((n for n in mat.node_tree.nodes if n.bl_idname == "ShaderNodeBsdfPrincipled"), None) \
        if mat.node_tree else None
    if bsdf is None:
        return animcollage.library.model.Material(tuple(mat.diffuse_color[:3]), mat.roughness, mat.metallic)
    color = np.array(bsdf.inputs["Base Color"].default_value[:3])
    pixels = image_pixels(image_of(mat)) if bsdf.inputs["Base Color"].is_linked else None
    if pixels is not None:
        color = animcollage.library.colour.srgb_to_linear(pixels[..., :3].reshape(-1, 3).mean(axis=0) / 255)
    return animcollage.library.model.Material(tuple(float(c) for c in np.clip(color, 0, 1)),
                                        float(np.clip(bsdf.inputs["Roughness"].default_value, 0, 1)),
                                        float(np.clip(bsdf.inputs["Metallic"].default_value, 0, 1)))


def texture_image(name, texture):
    """A Blender image (packed into the .blend, sRGB) of a shape's (H, W, 4) uint8 texture, made once per name."""
    image = _made_for(bpy.data.images, name)
    if image is None:
        rows, cols = texture.shape[:2]
        image = bpy.data.images.new(names.material_name(name), cols, rows, alpha=True)
        image[names.SHAPE] = name
        image.pixels.foreach_set((np.flipud(texture).astype(np.float32) / 255).ravel())  # Blender's rows go up
        image.pack()
    return image


def _textured(name, material, texture):
    """:func:`library_material` with the Base Color from the image of ``texture`` through the mesh's UV map."""
    mat = library_material(name, material)
    tree = compat.node_tree(mat)
    if not any(n.bl_idname == "ShaderNodeTexImage" for n in tree.nodes):
        node = tree.nodes.new("ShaderNodeTexImage")
        node.image = texture_image(name, texture)
        tree.links.new(node.outputs["Color"], tree.nodes["Principled BSDF"].inputs["Base Color"])
    return mat


def image_of(mat):
    """The image of the first Image Texture node of material ``mat`` (None without one)."""
    tree = mat.node_tree if mat is not None else None
    node = next((n for n in tree.nodes if n.bl_idname == "ShaderNodeTexImage" and n.image), None) if tree else None
    return node.image if node is not None else None


_pixels = {}  # (image name, size, edited) -> its pixels, so panel redraws read an image once


def image_pixels(image):
    """The (H, W, 3 or 4) uint8 sRGB pixels of a Blender image, row 0 at the top; None without pixels."""
    if image is None or not image.size[0] * image.size[1]:
        return None
    key = (image.name_full, tuple(image.size), image.is_dirty, image.filepath_raw)
    if key not in _pixels:
        if len(_pixels) > 64:
            _pixels.clear()
        pixels = np.empty(len(image.pixels), np.float32)
        image.pixels.foreach_get(pixels)
        rgba = pixels.reshape(image.size[1], image.size[0], image.channels)[::-1]
        if image.is_float:  # float images hold linear values, byte images sRGB ones
            rgba[..., :3] = animcollage.library.colour.linear_to_srgb(rgba[..., :3])
        _pixels[key] = np.round(255 * np.clip(rgba, 0, 1)).astype(np.uint8)
    return _pixels[key]


def assign(obj, shape):
    """Give part ``obj`` (the mesh of ``shape``, triangle for triangle) the looks of a library ``Shape``.

    Its (V, 3) library coordinates become the point attribute :data:`names.SHAPE_COORDINATES`; corner texture
    coordinates (``shape.uv``) the UV map "UVMap". The material is the library material of the
    shape, with its texture when it has one; a shape with materials of its own (a User Shapes
    object's: ``shape.material_names``, and ``shape.slots`` (T,) its triangles' slots) keeps those. The mesh
    shades smooth except across edges sharper than :data:`SHARP_ANGLE`.
    """
    mesh = obj.data
    mesh.set_sharp_from_angle(angle=SHARP_ANGLE)
    attribute = mesh.attributes.new(names.SHAPE_COORDINATES, 'FLOAT_VECTOR', 'POINT')
    attribute.data.foreach_set("vector", np.asarray(shape.vertices, np.float32).ravel())
    if shape.uv is not None and len(mesh.polygons) == len(shape.faces):
        mesh.uv_layers.new(name="UVMap").data.foreach_set("uv", np.asarray(shape.uv, np.float32).ravel())
    own = getattr(shape, "material_names", ())
    if own and len(mesh.polygons) == len(shape.faces):
        for name in own:
            mesh.materials.append(bpy.data.materials.get(name) if name else None)
        mesh.polygons.foreach_set("material_index", np.asarray(shape.slots, np.int32))
    elif shape.texture is not None and shape.uv is not None:
        mesh.materials.append(_textured(shape.name, shape.material, shape.texture))
    else:
        mesh.materials.append(library_material(shape.name, shape.material))
