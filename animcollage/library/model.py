"""The shape library's data model: a :class:`Shape` is a closed, normalised triangle mesh with tags and looks.

Every shape is watertight, 2-manifold, outward oriented, of positive volume, centred at its
bounding-box centre and scaled so that its longest bounding-box extent is 1, with an upright
axis along z where it has one. Shapes carry category tags (``fruit``, ``vegetable``,
``industrial``, ``fastener``, ``container``, ``thread``, ``hole``, ``curved``) and one form tag
(``round``, ``long`` or ``flat``), so that an artist can pick a subset (:func:`select_shapes`,
the named :data:`STYLES`), and a :class:`Material` that Cycles and POV-Ray can both render.
"""

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import signed_volume
from ..mesh import edge_face_counts, face_edges

PATTERNS = ("seeds", "speckles", "stripes", "staves", "rings")
"""Procedural pattern names, all defined in the shape's own coordinates (z is its axis).

``seeds``: sparse small dots (a strawberry's seeds), ``pattern_scale`` dots per unit length.
``speckles``: dense fine dots (citrus pores), ``pattern_scale`` dots per unit length.
``stripes``: equal bands alternating around the z axis (a watermelon), ``pattern_scale`` band pairs per turn.
``staves``: thin dark lines between wide bands around the z axis (a barrel), ``pattern_scale`` staves per turn.
``rings``: bands alternating along z (a traffic cone), ``pattern_scale`` band pairs per unit length.
"""


@dataclass(frozen=True)
class Material:
    """Surface description shared by the Cycles and POV-Ray renderers.

    Parameters
    ----------
    base_color : (3,) float
        Linear RGB, each 0..1 (Cycles Principled "Base Color"; POV-Ray ``pigment``).
    roughness : float
        0 (mirror) .. 1 (matte).
    metallic : float
        0 (dielectric) .. 1 (metal).
    pattern : str or None
        One of :data:`PATTERNS`, or None for a plain surface.
    pattern_color : (3,) float or None
        Linear RGB of the pattern's marks; required when ``pattern`` is set.
    pattern_scale : float
        Repeat count of the pattern, see :data:`PATTERNS`.
    """

    base_color: tuple[float, float, float]
    roughness: float
    metallic: float = 0.0
    pattern: str | None = None
    pattern_color: tuple[float, float, float] | None = None
    pattern_scale: float = 1.0

    def __post_init__(self):
        colors = [self.base_color] + ([self.pattern_color] if self.pattern_color is not None else [])
        for c in colors:
            if len(c) != 3 or not all(0.0 <= x <= 1.0 for x in c):
                raise InputError(f"material colour {c} is not 3 values in 0..1")
        if not (0.0 <= self.roughness <= 1.0 and 0.0 <= self.metallic <= 1.0):
            raise InputError(f"material roughness {self.roughness} and metallic {self.metallic} must be in 0..1")
        if self.pattern is not None and (self.pattern not in PATTERNS or self.pattern_color is None):
            raise InputError(f"material pattern {self.pattern!r} needs a pattern_color and one of {', '.join(PATTERNS)}")
        if not self.pattern_scale > 0:
            raise InputError(f"material pattern_scale must be positive, got {self.pattern_scale}")


@dataclass
class Shape:
    """One library shape.

    Parameters
    ----------
    name : str
        Unique name; also the OBJ file stem on export.
    vertices : (V, 3) float
        Centred at the origin, longest bounding-box extent 1. Built-in shapes' arrays are read-only
        (they are shared constants): copy before changing them.
    faces : (T, 3) int
        Outward-oriented triangles of a closed 2-manifold surface.
    tags : tuple of str
        Category and form tags, see the module docstring.
    material : Material
        With a ``texture``, ``base_color`` is the texture's mean colour.
    uv : (T, 3, 2) float or None
        Texture coordinates of each corner of each triangle (0, 0 at the image's lower left).
    texture : (H, W, 4) uint8 or None
        Base-colour image, sRGB and alpha, row 0 at the top, mapped by ``uv``.
    face_colors : (T, 3) float or None
        Linear RGB of each triangle where the shape has several plain surfaces (a Blender
        object's material slots), for pictures of it.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    tags: tuple[str, ...]
    material: Material
    uv: np.ndarray | None = None
    texture: np.ndarray | None = None
    face_colors: np.ndarray | None = None


DEFAULT_MATERIAL = Material(base_color=(0.5, 0.5, 0.5), roughness=0.5)
"""Material of user shapes: mid grey, half rough."""


def _normalised(vertices, faces, uv=None):
    """Outward orientation, bounding-box centre at the origin, longest extent 1: vertices (V, 3) float,
    faces (T, 3) int and, when given, the corner texture coordinates ``uv`` (T, 3, 2) turned with their faces."""
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    if signed_volume(faces, vertices) < 0:
        faces = faces[:, ::-1]
        uv = None if uv is None else uv[:, ::-1]
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return (vertices - 0.5 * (lo + hi)) / (hi - lo).max(), np.ascontiguousarray(faces), uv


def user_shape(name, vertices, faces, where=None, material=DEFAULT_MATERIAL, uv=None, texture=None,
               face_colors=None) -> Shape:
    """Check and normalise an artist's closed mesh into a :class:`Shape` with tag ``user``.

    Parameters
    ----------
    name : str
    vertices : (V, 3) float
    faces : (T, 3) int, 0-based
    where : str, optional
        Where the mesh came from (a file, a Blender object), for error messages; default ``name``.
    material, uv, texture, face_colors
        Its looks, as the :class:`Shape` fields: ``uv`` (T, 3, 2), ``texture`` (H, W, 4) uint8,
        ``face_colors`` (T, 3).

    Unused vertices are dropped and an inside-out mesh is flipped (its corner ``uv`` with it).
    Raises :class:`InputError` when the surface is not closed and 2-manifold, is inconsistently
    oriented, or has no volume.
    """
    where = where or name
    vertices = np.asarray(vertices, np.float64)
    faces = np.asarray(faces, np.int64)
    used, faces = np.unique(faces, return_inverse=True)
    vertices, faces = vertices[used], faces.reshape(-1, 3)
    counts = edge_face_counts(faces)
    if (counts != 2).any():
        raise InputError(f"{where}: not a closed surface ({int((counts == 1).sum())} boundary and "
                         f"{int((counts > 2).sum())} non-manifold edges); a shape must be a closed solid")
    if len(np.unique(face_edges(faces), axis=0)) != 3 * len(faces):
        raise InputError(f"{where}: triangles are not consistently oriented (some normals point inwards)")
    extent = np.ptp(vertices, axis=0).max()
    if not np.isfinite(vertices).all() or abs(signed_volume(faces, vertices)) <= 1e-9 * extent ** 3:
        raise InputError(f"{where}: the surface encloses no volume")
    v, f, uv = _normalised(vertices, faces, None if uv is None else np.asarray(uv, np.float64))
    return Shape(name, v, f, ("user",), material, uv, texture, face_colors)


STYLES = {"fruit": "fruit", "vegetable": "vegetable", "industrial": "industrial", "fruit+vegetable": "fruit,vegetable"}
"""Named styles: a name for a choice of shapes (a :func:`select_shapes` spec), as the Blender panel's Shapes offers
them and batch job lists take them."""


def select_shapes(shapes, spec: str | None) -> list[Shape]:
    """The shapes whose name or one of whose tags is listed in ``spec``, in library order.

    Parameters
    ----------
    shapes : list of Shape
    spec : str or None
        Comma-separated names and/or tags, case-insensitive (``"fruit,screw"``); None selects all.

    Raises :class:`InputError` for an empty spec or an unknown word, listing the valid names and tags.
    """
    if spec is None:
        return list(shapes)
    words = {w.strip().lower() for w in spec.split(",") if w.strip()}
    names = {s.name.lower() for s in shapes}
    tags = {t for s in shapes for t in s.tags}
    unknown = sorted(words - names - tags)
    if unknown or not words:
        what = f"unknown shape or tag {', '.join(map(repr, unknown))}" if unknown else "no shape names or tags given"
        raise InputError(f"{what}; names: {', '.join(sorted(names))}; tags: {', '.join(sorted(tags))}")
    return [s for s in shapes if s.name.lower() in words or words.intersection(s.tags)]
