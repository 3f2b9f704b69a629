"""Animation of the fitted shapes (paper Sect. 7) and the collage it makes.

Each fitted shape follows its cell through an offset cage (:func:`animate_part`). A
:class:`Collage` holds, per cell, the shape animated over every frame, plus the offset cage and
its animation that the Blender bake binds a MeshDeform modifier to; :mod:`.pipeline` makes it.
"""

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from .cage import offset_cage
from .errors import InputError
from .io import atomic_output, read_arrays
from .mvc import deform, mean_value_coordinates
from .settings import DEFAULTS, Settings


@dataclass
class Part:
    """One library shape riding one animation cell.

    Attributes
    ----------
    cell : int
        Index of the cell (and of its patch label).
    shape : str
        Library shape name.
    reference_frame : int
        Frame t_m at which the shape was fitted and the cage bound.
    faces : (m, 3) int32
        The shape's triangles.
    positions : (N, n, 3) float32
        The shape's vertices at every frame, scene units.
    cage_faces : (c, 3) int32
        Triangles of the offset cage.
    cage_positions : (N, k, 3) float32
        The offset cage at every frame (it follows the cell by mean value coordinates).
    """

    cell: int
    shape: str
    reference_frame: int
    faces: np.ndarray
    positions: np.ndarray
    cage_faces: np.ndarray
    cage_positions: np.ndarray


@dataclass
class Collage:
    """A rebuilt animation: one part per cell, the face labels it came from, stage timings in seconds."""

    parts: list
    face_labels: np.ndarray
    timings: dict = field(default_factory=dict)


def animate_part(cell, shape_vertices, faces, reference_frame, radius, shape: str = "",
                 settings: Settings = DEFAULTS):
    """Make a fitted shape follow its cell through an offset cage.

    The offset cage is built around the cell and the shape at ``reference_frame``; its vertices
    get mean value coordinates with respect to the cell there, so the cage follows the cell at
    every frame; the shape's vertices get coordinates with respect to the cage, so the shape
    follows the cage. A rigid motion of the cell therefore moves the shape rigidly.

    Parameters
    ----------
    cell : cells.Cell
        ``faces`` (m, 3) and ``positions`` (N, n, 3).
    shape_vertices : (p, 3) float
        The shape placed in the cell at ``reference_frame`` (scene units).
    faces : (q, 3) int
        The shape's triangles.
    reference_frame : int
    radius : float
        Offset of the cage from the cell, scene units.
    shape : str
        Library name of the shape, recorded in the part.
    settings : Settings
        ``cage_resolution`` and ``cage_vertices`` shape the offset cage.

    Returns
    -------
    Part
    """
    rest = cell.positions[reference_frame].astype(float)
    # The cage holds the shape too where it bulges out of its cell: MeshDeform needs it inside.
    cage_vertices, cage_faces = offset_cage(rest, cell.faces, radius, resolution=settings.cage_resolution,
                                            max_vertices=settings.cage_vertices, holds=(shape_vertices, faces))
    cage_positions = deform(mean_value_coordinates(rest, cell.faces, cage_vertices), cell.positions)
    shape_positions = deform(mean_value_coordinates(cage_vertices, cage_faces, shape_vertices), cage_positions)
    return Part(cell.patch, shape, reference_frame, np.asarray(faces, np.int32), shape_positions.astype(np.float32),
                np.asarray(cage_faces, np.int32), cage_positions.astype(np.float32))


def animate_parts(cells, fits, shapes, radius: float, settings: Settings = DEFAULTS) -> list:
    """Place each fit's shape in its cell and animate it (:func:`animate_part`), one thread per core.

    Parameters
    ----------
    cells : list of cells.Cell
    fits : list of fit.Fit
        One per cell, same order: shape name, reference frame, (4, 4) placement matrix.
    shapes : list of library.Shape
        Must hold every shape the fits name.
    radius : float
        Cage offset, scene units.
    settings : Settings
        Cage constants (see :func:`animate_part`).

    Returns
    -------
    list of Part
    """
    by_name = {s.name: s for s in shapes}

    def animate(cell, fit):
        shape = by_name[fit.shape]
        placed = shape.vertices @ fit.matrix[:3, :3].T + fit.matrix[:3, 3]
        return animate_part(cell, placed, shape.faces, fit.reference_frame, radius, fit.shape, settings)

    # numpy releases the GIL in the large array operations of cages and weights
    with ThreadPoolExecutor(max_workers=os.cpu_count()) as pool:
        return list(pool.map(animate, cells, fits))


def save_collage(path, collage: Collage):
    """Write ``COLLAGE.npz`` atomically: ``count``; per part i ``part_{i}_faces``, ``part_{i}_positions``
    (N,n,3) float32, ``part_{i}_shape`` (str), ``part_{i}_reference_frame`` (int), plus the cage
    (``part_{i}_cage_faces``, ``part_{i}_cage_positions``), ``part_{i}_cell`` and ``face_labels``."""
    arrays = {"count": len(collage.parts), "face_labels": collage.face_labels.astype(np.int32)}
    for i, p in enumerate(collage.parts):
        arrays.update({
            f"part_{i}_faces": p.faces, f"part_{i}_positions": p.positions, f"part_{i}_shape": p.shape,
            f"part_{i}_reference_frame": p.reference_frame, f"part_{i}_cell": p.cell,
            f"part_{i}_cage_faces": p.cage_faces, f"part_{i}_cage_positions": p.cage_positions,
        })
    with atomic_output(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def load_collage(path) -> Collage:
    """Read a ``COLLAGE.npz`` written by :func:`save_collage` (timings are not stored)."""
    d = read_arrays(path, "collage", ("count", "face_labels"))
    try:
        parts = [Part(int(d[f"part_{i}_cell"]), str(d[f"part_{i}_shape"]), int(d[f"part_{i}_reference_frame"]),
                      d[f"part_{i}_faces"], d[f"part_{i}_positions"], d[f"part_{i}_cage_faces"],
                      d[f"part_{i}_cage_positions"]) for i in range(int(d["count"]))]
    except KeyError as e:
        raise InputError(f"{path}: missing array {e} (not a collage file)") from None
    return Collage(parts, d["face_labels"])
