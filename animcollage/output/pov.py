"""POV-Ray 3.7 scenes of a collage: every part a ``mesh2`` with its library texture, plus an animation .ini.

Input geometry is in the scene's right-handed, z-up coordinates (Blender's). POV-Ray is
left-handed with y up; every point and vector is written as (x, z, y). Swapping two axes maps
one convention onto the other without mirroring the picture: the camera is written with
explicit direction, right and up vectors swapped the same way, so each scene point lands on
the pixel it has in Blender.

A textured part is a ``mesh2`` with ``uv_vectors`` and an ``image_map`` of its PNG (uv mapping).

An animation is written compactly (:func:`write_pov_include`, ``includes`` of
:func:`write_pov_scene`): what does not change, a part's faces and UVs, is written once in an
include file, with the SDL that builds its ``mesh2``; each frame holds only the part's vertex
positions, as integers (4 digits over the part's extent, exact to 1/10⁴ of it) with the scale and
offset that place them. POV-Ray computes the shading normals from them on every frame: the sum of
each vertex's face normals weighted by area (vertices split at Blender's sharp edges keep them
sharp).

Library patterns (:data:`animcollage.library.model.PATTERNS`) live in the shape's own coordinates.
A part's vertices are in scene space and may be deformed, so the texture is carried by the
least-squares affine map from the part's library coordinates to its current vertices
(:func:`pattern_transform`): exact for a rigidly moved or uniformly scaled part, close for a
mildly deformed one.

Lights follow Cycles' units (checked on a white diffuse plane: a sun of strength S gives it
radiance S/π, a point light of power P at distance d gives P/(4π² d²)): a sun becomes a parallel
light of colour S/π, a point light one whose colour falls off to P/(4π² d²). Spot and area lights
are written as point lights. The world colour is the background and the ambient light (no
global illumination: shadowed sides come out darker than in Cycles).
"""

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..io import atomic_output
from ..library.model import Material

_FADE = 0.01
"""POV-Ray ``fade_distance`` of point lights, scene units: their fall-off is inverse-square beyond it."""

PATTERN_MARK = {"seeds": 0.12, "speckles": 0.2, "stripes": 0.5, "staves": 0.06, "rings": 0.5}
"""Extent of each pattern's mark colour: the share of its period (stripes, staves, rings) or the dot
radius in cells (seeds, speckles). The Cycles materials (``operators/materials.py``) use the same values."""


class PovMesh(NamedTuple):
    """One part of a POV-Ray scene.

    Attributes
    ----------
    name : str
        Written as a comment above the part.
    vertices : (n, 3) float
        Scene units, right-handed z-up.
    faces : (m, 3) int
        Triangles indexing ``vertices``.
    normals : (n, 3) float
        Unit shading normal per vertex (split vertices where the shading is sharp, see :func:`split_corners`).
    material : library.Material
    shape_coordinates : (n, 3) float or None
        Each vertex in the library shape's own coordinates, where its pattern is defined;
        None applies the pattern in scene coordinates.
    uv : (m, 3, 2) float or None
        Texture coordinates of each triangle's corners (0, 0 at the image's lower left), for ``image``.
    image : str or None
        PNG file (relative to the scene's folder) mapped by ``uv`` as the colour, instead of the
        material's colour and pattern.
    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    material: Material
    shape_coordinates: np.ndarray | None = None
    uv: np.ndarray | None = None
    image: str | None = None


def split_corners(corner_vertices, corner_normals, decimals: int = 4):
    """Merge triangle corners that share a vertex and a normal into one POV-Ray vertex.

    Parameters
    ----------
    corner_vertices : (m, 3) int
        Vertex index of each corner of each triangle.
    corner_normals : (m, 3, 3) float
        Shading normal of each corner (Blender's corner normals: smooth, flat or split at sharp edges).
    decimals : int
        Normals equal to this many decimals are merged.

    Returns
    -------
    vertex_index : (n,) int
        For each output vertex, the input vertex it copies.
    normals : (n, 3) float
        Unit normal of each output vertex.
    faces : (m, 3) int
        Triangles indexing the output vertices.
    """
    corner_vertices = np.asarray(corner_vertices, np.int64).reshape(-1)
    normals = np.asarray(corner_normals, float).reshape(-1, 3)
    key = np.column_stack([corner_vertices, np.round(normals, decimals)])
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    out = normals[first]
    out /= np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
    return corner_vertices[first], out, inverse.reshape(-1, 3)


def pattern_transform(shape_coordinates, vertices):
    """Least-squares affine map from library coordinates to scene coordinates.

    Parameters
    ----------
    shape_coordinates : (n, 3) float
        Points in the library shape's coordinates.
    vertices : (n, 3) float
        The same points in scene space.

    Returns
    -------
    (4, 3) float
        ``A`` with ``[s, 1] @ A ≈ v`` for each row pair, POV-Ray's ``matrix`` layout.
    """
    s = np.asarray(shape_coordinates, float)
    v = np.asarray(vertices, float)
    if s.shape != v.shape or s.ndim != 2 or s.shape[1] != 3 or len(s) < 4:
        raise InputError(f"pattern transform needs two matching (n>=4, 3) point sets, got {s.shape} and {v.shape}")
    return np.linalg.lstsq(np.column_stack([s, np.ones(len(s))]), v, rcond=None)[0]


def _pov(v):
    """Right-handed z-up vectors (..., 3) as POV-Ray's left-handed y-up ones."""
    return np.asarray(v, float)[..., [0, 2, 1]]


def _vec(v) -> str:
    return "<{:.6g}, {:.6g}, {:.6g}>".format(*np.asarray(v, float))


def _rgb(c) -> str:
    return "rgb " + _vec(c)


def _vectors(v, number="%.6g", size: int = 3) -> str:
    """POV-Ray list body of (n, size) values: ``n,`` then one ``<x,y[,z]>`` per line, each written as ``number``."""
    v = np.asarray(v, float).reshape(-1, size)
    rows = (f"<{','.join([number] * size)}>,\n" * len(v)) % tuple(v.ravel())
    return f"{len(v)},\n{rows[:-2]}\n"


def _indices(f) -> str:
    f = np.asarray(f, np.int64).reshape(-1, 3)
    rows = ("<%d,%d,%d>,\n" * len(f)) % tuple(f.ravel())
    return f"{len(f)},\n{rows[:-2]}\n"


def _pigment(material: Material) -> str:
    base = _rgb(material.base_color)
    if material.pattern is None:
        return f"pigment {{ {base} }}"
    mark, t = _rgb(material.pattern_color), PATTERN_MARK[material.pattern]
    colors = f"color_map {{ [0 {mark}] [{t} {mark}] [{t} {base}] [1 {base}] }}"
    s = material.pattern_scale
    if material.pattern in ("seeds", "speckles"):  # dots: distance to the nearest random cell point
        return f"pigment {{ crackle form <1, 0, 0> metric 2 {colors} scale {1 / s:.6g} }}"
    if material.pattern == "rings":  # bands along the shape's z
        return f"pigment {{ gradient z frequency {s:.6g} {colors} }}"
    # stripes and staves run around the shape's z axis; radial turns about y, rotated onto z
    return f"pigment {{ radial frequency {s:.6g} {colors} rotate 90*x }}"


def _finish(material: Material) -> str:
    r, m = material.roughness, material.metallic
    diffuse = 0.9 * (1 - m) + 0.3 * m
    specular = (1 - r) * (0.3 + 0.7 * m)
    reflection = f" reflection {{ {0.6 * m * (1 - r):.4g} metallic }}" if m > 0 else ""
    return (f"finish {{ ambient 1 diffuse {diffuse:.4g} specular {specular:.4g} "
            f"roughness {max(0.1 * r * r, 0.001):.4g}{' metallic' if m > 0 else ''}{reflection} }}")


def _texture(mesh: PovMesh) -> str:
    if mesh.image is not None and mesh.uv is not None:
        return (f'texture {{ uv_mapping pigment {{ image_map {{ png "{mesh.image}" interpolate 2 }} }} '
                f"{_finish(mesh.material)} }}")
    transform = ""
    if mesh.material.pattern is not None and mesh.shape_coordinates is not None:
        a = pattern_transform(mesh.shape_coordinates, mesh.vertices)
        a = a[:, [0, 2, 1]]  # into POV-Ray coordinates
        transform = " matrix <" + ", ".join(f"{x:.7g}" for x in a.ravel()) + ">"
    return f"texture {{ {_pigment(mesh.material)} {_finish(mesh.material)}{transform} }}"


def _camera(camera) -> str:
    location = np.asarray(camera["location"], float)
    forward = np.asarray(camera["look_at"], float) - location
    up = np.asarray(camera.get("up", (0, 0, 1)), float)
    right = np.cross(forward, up)
    if np.linalg.norm(forward) == 0 or np.linalg.norm(right) == 0:
        raise InputError("camera look_at must differ from its location and not lie along its up vector")
    forward /= np.linalg.norm(forward)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    width = 2 * np.tan(np.radians(camera["angle_deg"]) / 2)
    height = width / camera["aspect"]
    return (f"camera {{\n  perspective\n  location {_vec(_pov(location))}\n  direction {_vec(_pov(forward))}\n"
            f"  right {_vec(_pov(right) * width)}\n  up {_vec(_pov(up) * height)}\n}}\n")


def _light(light) -> str:
    color = np.asarray(light.get("color", (1, 1, 1)), float)
    energy = float(light["energy"])
    location = np.asarray(light["location"], float)
    if light.get("direction") is not None:  # a sun: parallel rays along direction
        target = location + np.asarray(light["direction"], float)
        return (f"light_source {{ {_vec(_pov(location))} {_rgb(color * energy / np.pi)} "
                f"parallel point_at {_vec(_pov(target))} }}\n")
    # POV-Ray fades by 2 / (1 + (d / f)^2): with f = _FADE that is 2 f^2 / d^2 to within (f / d)^2
    return (f"light_source {{ {_vec(_pov(location))} {_rgb(color * energy / (8 * np.pi ** 2 * _FADE ** 2))} "
            f"fade_distance {_FADE} fade_power 2 }}\n")


def _check(mesh: PovMesh):
    n = len(mesh.vertices)
    if np.shape(mesh.normals) != (n, 3) or (mesh.shape_coordinates is not None
                                           and np.shape(mesh.shape_coordinates) != (n, 3)):
        raise InputError(f"{mesh.name}: normals and shape coordinates must be ({n}, 3) like the vertices")
    mapped = mesh.image is not None and mesh.uv is not None
    if mapped and np.shape(mesh.uv) != (len(mesh.faces), 3, 2):
        raise InputError(f"{mesh.name}: uv must be ({len(mesh.faces)}, 3, 2), one pair per triangle corner")
    return mapped


def _uv(mesh: PovMesh, mapped: bool):
    """The ``uv_vectors`` and ``uv_indices`` blocks of a part's ``mesh2`` (empty unless ``mapped``)."""
    if not mapped:
        return "", ""
    return ("uv_vectors {\n" + _vectors(mesh.uv, size=2) + "}\n",
            "uv_indices {\n" + _indices(np.arange(3 * len(mesh.faces))) + "}\n")


_PART = """#declare NV = dimension_size(P, 1);
#declare N = array[NV];
#for (K, 0, NV - 1) #declare N[K] = <0, 0, 1e-9>; #end
#for (K, 0, dimension_size(F, 1) - 1)  // area-weighted vertex normals
  #declare C = vcross(P[F[K].y] - P[F[K].x], P[F[K].z] - P[F[K].x]);
  #declare N[F[K].x] = N[F[K].x] + C; #declare N[F[K].y] = N[F[K].y] + C; #declare N[F[K].z] = N[F[K].z] + C;
#end
mesh2 {
  vertex_vectors { NV, #for (K, 0, NV - 1) P[K] #end }
  normal_vectors { NV, #for (K, 0, NV - 1) N[K] #end }
"""


def write_pov_include(path, mesh):
    """Write what stays of one part over an animation, for :func:`write_pov_scene`'s ``includes`` (atomically).

    The include holds the part's faces (and UVs) and builds its ``mesh2`` from the frame's
    ``P`` (array of its vertices), ``Placement`` (transform) and ``Texture``. ``mesh`` as in
    :func:`write_pov_scene` (its vertices and normals are not written).
    """
    mesh = PovMesh(*mesh)
    uv, uv_indices = _uv(mesh, _check(mesh))
    faces = np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    with atomic_output(path) as tmp:
        tmp.write_text("".join([f"// {mesh.name}: faces and UVs; the frame declares P, Placement, Texture\n",
                                f"#declare F = array[{len(faces)}] {{\n", ("<%d,%d,%d>,\n" * len(faces)
                                                                           % tuple(faces.ravel()))[:-2], "}\n",
                                _PART, uv, "  face_indices { dimension_size(F, 1), #for (K, 0, dimension_size(F, 1) - 1) "
                                "F[K] #end }\n", uv_indices,
                                "  transform { Placement }\n  texture { Texture }\n}\n"]))


def _positions(vertices) -> str:
    """The SDL of one frame's vertices (n, 3) for a part's include: ``P`` as integers and the ``Placement`` of them."""
    v = _pov(vertices)
    origin = v.min(axis=0)
    step = max(float((v.max(axis=0) - origin).max()) / 9999, 1e-12)
    q = np.rint((v - origin) / step).astype(np.int64)
    return (f"#declare P = array[{len(q)}] {{\n" + ("<%d,%d,%d>,\n" * len(q) % tuple(q.ravel()))[:-2] + "}\n"
            f"#declare Placement = transform {{ scale {step:.7g} translate {_vec(origin)} }}\n")


def write_pov_scene(path, meshes, camera, lights, background=(0.05, 0.05, 0.06), includes=None):
    """Write one POV-Ray 3.7 scene (a frame): the parts as ``mesh2`` objects, camera, lights.

    Parameters
    ----------
    path : str or Path
        The .pov file (written atomically).
    meshes : list of PovMesh or equal tuples
        ``(name, vertices (n, 3), faces (m, 3), normals (n, 3), Material[, shape_coordinates (n, 3)[, uv
        (m, 3, 2), image]])``.
    camera : dict
        ``location`` (3,), ``look_at`` (3,), ``up`` (3,) (default +z), ``angle_deg``: horizontal
        field of view in degrees, ``aspect``: image width / height. Perspective only.
    lights : list of dict
        ``location`` (3,), ``color`` (3,) linear RGB, ``energy`` (Blender's W or, for suns, W/m²),
        ``direction`` (3,) for a sun (parallel light), absent or None for a point light.
    background : (3,) float
        Linear RGB of the background, also the ambient light.
    includes : list of str, optional
        Per mesh, the include file :func:`write_pov_include` wrote for it (relative to the scene's
        folder). Each mesh is then written compactly: its vertices and texture, the rest included
        (its normals computed by POV-Ray).
    """
    out = ["// Animation Collage frame for POV-Ray 3.7; coordinates are Blender's (x, z, y)\n",
           "#version 3.7;\n",
           f"global_settings {{ assumed_gamma 1.0 ambient_light {_rgb(background)} }}\n",
           f"background {{ {_rgb(background)} }}\n",
           _camera(camera)]
    out += [_light(light) for light in lights]
    meshes = [PovMesh(*m) for m in meshes]
    for mesh, shared in zip(meshes, includes or [None] * len(meshes)):
        uv, uv_indices = _uv(mesh, _check(mesh))
        if shared is None:
            out += [f"// {mesh.name}\nmesh2 {{\n", "vertex_vectors {\n", _vectors(_pov(mesh.vertices)), "}\n",
                    "normal_vectors {\n", _vectors(_pov(mesh.normals), "%.4f"), "}\n", uv,
                    "face_indices {\n", _indices(mesh.faces), "}\n", uv_indices, _texture(mesh), "\n}\n"]
        else:
            out += [f"// {mesh.name}\n", _positions(mesh.vertices), f"#declare Texture = {_texture(mesh)}\n",
                    f'#include "{shared}"\n']
    with atomic_output(path) as tmp:
        tmp.write_text("".join(out))


def _pov_filename(pattern: str):
    """(prefix, digits, suffix) of a file name pattern with one run of ``#`` for the frame number."""
    head, run, tail = pattern.partition("#")
    digits = 1 + len(tail) - len(tail.lstrip("#"))
    tail = tail.lstrip("#")
    if not run or "#" in tail or '"' in pattern:
        raise InputError(f"scene pattern {pattern!r} needs exactly one run of '#' for the frame number")
    return head, digits, tail


def write_pov_ini(path, scene_pattern, frames, width, height, antialias: float | None = 0.3):
    """Write an .ini (and its driver .pov beside it) that renders the per-frame scenes as an animation.

    POV-Ray 3.7 renders one input file per frame; the driver ``<ini stem>.pov`` includes the
    frame's scene by ``frame_number``. Run it from the ini's folder (POV-Ray resolves relative
    names against the working directory): ``cd FOLDER && povray NAME.ini``. Images are
    ``<ini stem>_<frame>.png``, the frame number zero-padded by POV-Ray to the width of the last.

    Parameters
    ----------
    path : str or Path
        The .ini to write.
    scene_pattern : str
        File name of the frame scenes relative to the ini's folder, one run of ``#`` standing
        for the zero-padded frame number, e.g. ``"frame_####.pov"``.
    frames : sequence of int
        Consecutive frame numbers to render.
    width, height : int
        Image size in pixels.
    antialias : float or None
        POV-Ray's adaptive anti-aliasing threshold; None turns anti-aliasing off.
    """
    path = Path(path)
    frames = [int(f) for f in frames]
    if not frames or frames != list(range(frames[0], frames[0] + len(frames))):
        raise InputError(f"POV-Ray renders consecutive frames; got {frames[:5]}{'…' if len(frames) > 5 else ''}")
    if width < 1 or height < 1:
        raise InputError(f"image size must be positive, got {width}x{height}")
    head, digits, tail = _pov_filename(scene_pattern)
    driver = path.with_suffix(".pov")
    aa = f"Antialias=on\nAntialias_Threshold={antialias}\n" if antialias is not None else "Antialias=off\n"
    ini = (f"; Animation Collage: render with  cd <this folder> && povray {path.name}\n"
           f"Input_File_Name={driver.name}\nOutput_File_Name={path.stem}_\nOutput_File_Type=N\n"
           f"Initial_Frame={frames[0]}\nFinal_Frame={frames[-1]}\n"
           f"Width={int(width)}\nHeight={int(height)}\n{aa}Display=off\n")
    pov = (f"// Includes the scene of the current frame ({path.name} sets the frame range)\n#version 3.7;\n"
           f'#include concat("{head}", str(frame_number, -{digits}, 0), "{tail}")\n')
    with atomic_output(driver) as tmp:
        tmp.write_text(pov)
    with atomic_output(path) as tmp:
        tmp.write_text(ini)
