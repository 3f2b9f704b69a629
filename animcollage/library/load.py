"""User shapes from files (OBJ, glTF, PLY, STL, OFF) with their looks, and the whole library.
"""

from pathlib import Path

import numpy as np

from ..errors import InputError
from .catalogue import builtin_shapes
from .colour import linear_to_srgb, srgb_to_linear
from .model import DEFAULT_MATERIAL, Material, Shape, user_shape

SHAPE_FILES = (".obj", ".glb", ".gltf", ".ply", ".stl", ".off")
"""Mesh formats a shapes folder may hold (read by trimesh)."""


def _looks(visual):
    """Keyword arguments of :func:`user_shape` (material, and uv (V, 2) per vertex with a texture) of a trimesh visual.

    The base colour factor (glTF ``baseColorFactor``, MTL ``Kd``) multiplies the texture, as both formats
    define it; a texture's mean colour is the material's base colour.
    """
    if visual.kind == "texture" and visual.material is not None:
        pbr = visual.material.to_pbr() if hasattr(visual.material, "to_pbr") else visual.material
        factor = np.ones(4) if pbr.baseColorFactor is None else np.asarray(pbr.baseColorFactor, float)
        factor = factor / 255 if factor.max() > 1 else factor
        roughness = 0.5 if pbr.roughnessFactor is None else float(np.clip(pbr.roughnessFactor, 0, 1))
        metallic = 0.0 if pbr.metallicFactor is None else float(np.clip(pbr.metallicFactor, 0, 1))
        image = pbr.baseColorTexture
        if image is None or visual.uv is None:
            return dict(material=Material(tuple(factor[:3]), roughness, metallic))
        rgba = np.asarray(image.convert("RGBA"), float) / 255
        rgba[..., :3] = srgb_to_linear(rgba[..., :3]) * factor[:3]
        base = tuple(float(c) for c in rgba[..., :3].reshape(-1, 3).mean(axis=0))
        rgba[..., :3], rgba[..., 3] = linear_to_srgb(rgba[..., :3]), rgba[..., 3] * factor[3]
        return dict(material=Material(base, roughness, metallic), uv=np.asarray(visual.uv, float),
                    texture=np.round(rgba * 255).astype(np.uint8))
    if visual.kind in ("face", "vertex"):
        color = srgb_to_linear(np.asarray(visual.main_color[:3], float) / 255)
        return dict(material=Material(tuple(float(c) for c in color), DEFAULT_MATERIAL.roughness))
    return dict(material=DEFAULT_MATERIAL)


def read_shape_file(path):
    """The surface of a mesh file (any of :data:`SHAPE_FILES`) and its looks.

    trimesh reads it (every mesh of a glTF scene, placed by its node transforms, joined; the
    materials of an OBJ's MTL or a glTF packed into one texture); vertices split only by
    texture or normal seams are merged back, so a closed textured mesh stays closed, and
    its texture coordinates are kept per corner. Raises :class:`InputError` naming the file.

    Returns
    -------
    vertices : (V, 3) float
    faces : (T, 3) int
    looks : dict
        Keyword arguments of :func:`user_shape`: ``material``, and with a texture ``uv``
        (T, 3, 2) and ``texture`` (H, W, 4) uint8.
    """
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh's readers raise many types for broken files
        raise InputError(f"{path}: not a readable mesh ({type(e).__name__}: {e})") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise InputError(f"{path}: holds no triangles")
    looks = _looks(mesh.visual)
    if "uv" in looks:
        looks["uv"] = looks["uv"][mesh.faces]  # per corner, before the seams are merged
    mesh.merge_vertices(merge_tex=True, merge_norm=True)
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), looks


def load_shapes_dir(folder, taken=()) -> list[Shape]:
    """User shapes from every mesh file in ``folder`` (:data:`SHAPE_FILES`; name = file stem), sorted by name.

    Each file must hold one closed mesh (see :func:`user_shape`), named unlike the shapes in
    ``taken`` (lower-case names) and the other files; raises :class:`InputError` naming the
    folder or the bad file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"{folder}: shapes folder not found")
    files = sorted((p for p in folder.iterdir() if p.suffix.lower() in SHAPE_FILES and p.is_file()),
                   key=lambda p: p.name.lower())
    if not files:
        raise InputError(f"{folder}: no mesh files ({', '.join(SHAPE_FILES)}) in the shapes folder")
    shapes, names = [], set(taken)
    for path in files:
        if path.stem.lower() in names:
            raise InputError(f"{path}: a shape named {path.stem!r} already exists; rename the file")
        names.add(path.stem.lower())
        vertices, faces, looks = read_shape_file(path)
        shapes.append(user_shape(path.stem, vertices, faces, where=str(path), **looks))
    return shapes


def library_shapes(shapes_dir=None) -> list[Shape]:
    """The built-in shapes followed by the user shapes of ``shapes_dir`` (None: built-in only).

    Raises :class:`InputError` when a user shape has the name of another shape.
    """
    shapes = builtin_shapes()
    if shapes_dir is not None:
        shapes += load_shapes_dir(shapes_dir, {s.name.lower() for s in shapes})
    return shapes
