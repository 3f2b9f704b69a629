"""Animation of the fitted shapes (paper Sect. 7) and the collage it makes.

Each fitted shape follows its cell through an offset cage, or, on a sheet, the cell's own surface
(:func:`animate_part`). A :class:`Collage` holds, per cell, the shape placed at its reference frame
and the cage's animation, which the Blender bake binds a MeshDeform (or Surface Deform) modifier to;
the shape's own frames (:attr:`Part.positions`) are computed from the cage when asked for.
:mod:`.pipeline` makes it.
"""

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import ConvexHull, cKDTree
from threadpoolctl import threadpool_limits

from ..cells.cell import BINDINGS
from ..errors import InputError
from ..fit.conform import place
from ..geometry import breadth, kabsch, signed_volume, thickness, triangle_normals
from ..io import atomic_output, read_arrays
from ..parallel import map_cells
from ..settings import DEFAULTS, Settings
from ..voxel import voxelize_fine
from .cage import offset_cage
from .mvc import attached, deform, mean_value_coordinates, surface_attachment, surface_following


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
    vertices : (n, 3) float32
        The shape's vertices at ``reference_frame``, scene units.
    cage_faces : (c, 3) int32
        Triangles of the offset cage (of the cell, for a "surface" ``binding``).
    cage_positions : (N, k, 3) float32
        The offset cage at every frame (it follows the cell: :func:`~.animate.mvc.surface_following`; the
        cell's own positions for a "surface" ``binding``).
    iou : (N,) float32 or None
        Volumetric IoU of the shape and its cell at every frame (:func:`part_iou`); None when unknown.
    binding : str
        How the shape follows its cage: ``"cage"``, by mean value coordinates from inside an offset
        cage (Blender: MeshDeform); ``"surface"``, for a sheet, riding the cage's surface by local
        frames (:func:`~.animate.mvc.surface_attachment`; Blender: Surface Deform), the cage then being the
        cell itself.

    :attr:`positions`, the shape at every frame (:meth:`follow`), is computed on first use only:
    Blender's modifier does that job in a bake.
    """

    cell: int
    shape: str
    reference_frame: int
    faces: np.ndarray
    vertices: np.ndarray
    cage_faces: np.ndarray
    cage_positions: np.ndarray
    iou: np.ndarray = None
    binding: str = "cage"
    _positions: np.ndarray = field(default=None, repr=False, compare=False)

    def follow(self, points) -> np.ndarray:
        """(N, p, 3) float: ``points`` (p, 3), given at the reference frame, carried by the cage to every frame."""
        return follow(points, self.cage_faces, self.cage_positions, self.reference_frame, self.binding)

    @property
    def positions(self) -> np.ndarray:
        """(N, n, 3) float32: the shape's vertices at every frame, scene units (computed once)."""
        if self._positions is None:
            self._positions = self.follow(self.vertices).astype(np.float32)
        return self._positions

    def bounds(self) -> np.ndarray:
        """(N, 2, 3) float: the shape's bounding box (min, max corners) at every frame.

        From :attr:`positions` when known, else from the vertices of the shape's convex hull
        alone: exact for a rigid or affine motion of the cage, close for a bending one.
        """
        if self._positions is None:
            hull = self.vertices[ConvexHull(self.vertices, qhull_options="QJ").vertices]  # QJ: flat shapes too
            moved = self.follow(hull)
        else:
            moved = self._positions
        return np.stack([moved.min(axis=1), moved.max(axis=1)], axis=1)


def follow(points, cage_faces, cage_positions, reference_frame: int, binding: str = "cage") -> np.ndarray:
    """(N, p, 3) float: ``points`` (p, 3), placed at ``reference_frame``, carried to every frame by a cage
    ``cage_faces`` (c, 3) moving through ``cage_positions`` (N, k, 3), as :attr:`Part.binding` says: from
    inside by mean value coordinates ("cage"), on its surface by local frames ("surface"). Scene units."""
    rest = np.asarray(cage_positions[reference_frame], float)  # the cage at rest there
    points = np.asarray(points, float)
    if binding == "surface":
        return attached(surface_attachment(points, rest, cage_faces), cage_positions)
    return deform(mean_value_coordinates(rest, cage_faces, points), cage_positions)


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
    follow the cell from there (:func:`~.animate.mvc.surface_following`: mean value coordinates, local
    frames where those are ill-conditioned), so the cage follows the cell at every frame; the
    shape's vertices get mean value coordinates with respect to the cage, so the shape follows
    the cage. A rigid motion of the cell therefore moves the shape rigidly.

    Stiffness (paper Sect. 7, Fig. 6): a larger ``radius`` should make the part move more
    rigidly, but coordinates reproduce every affine motion exactly, so a far cage still
    stretches and shears with its cell. The cage therefore moves by the cell's best rigid motion plus the
    :func:`kept_share` of the rest of the cell's motion: a cage as far out as its cell is broad
    keeps half of the cell's bending, but a part does not leave a thin cell that squashes.

    A sheet (a cell whose binding is "surface", :func:`~.cells.cell.is_sheet`: a feather, bending by tens of
    thicknesses) holds no cage and no shape with volume: its shape was pressed onto it
    (:func:`~.fit.conform.place`) and rides the cell's own surface by local frames (binding "surface",
    the cell as the part's cage; ``radius`` does not stiffen it).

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
    positions = cell.positions.astype(float)
    rest = positions[reference_frame]
    shape_vertices = np.asarray(shape_vertices, float)
    if cell.binding == "surface":  # a sheet: its shape lies on it (fit.place) and rides the cell's own surface
        cage_faces, cage_positions, binding = cell.faces, positions, "surface"
    else:
        # The cage holds the shape too where it bulges out of its cell: MeshDeform needs it inside.
        cage_vertices, cage_faces = offset_cage(rest, cell.faces, radius, resolution=settings.cage_resolution,
                                                max_vertices=settings.cage_vertices, holds=(shape_vertices, faces))
        following = surface_following(cage_vertices, rest, cell.faces, positions)
        rot, shift = kabsch(rest, positions)  # the cell's best rigid motion to every frame
        rigid = cage_vertices @ np.swapaxes(rot, -1, -2) + shift[:, None]
        share = kept_share(rest, cell.faces, positions, rot, shift, radius, settings.stray)
        cage_positions, binding = rigid + share[:, None, None] * (following - rigid), "cage"
    part = Part(cell.patch, shape, reference_frame, np.asarray(faces, np.int32), shape_vertices.astype(np.float32),
                np.asarray(cage_faces, np.int32), cage_positions.astype(np.float32), binding=binding)
    probes = _interior_points(shape_vertices, faces)  # ride with the shape: they measure its overlap with the cell
    # the shape's volume follows its cage's (exact at the reference frame, where the cage is at rest)
    cage_volume = np.abs(signed_volume(cage_faces, cage_positions))
    shape_volume = abs(signed_volume(faces, shape_vertices)) * cage_volume / cage_volume[reference_frame]
    part.iou = part_iou(shape_volume, part.follow(probes), cell.faces, positions, reference_frame).astype(np.float32)
    return part


def bend_share(cell_vertices, radius: float) -> float:
    """Share of its cell's non-rigid motion that an offset cage of ``radius`` keeps, in (0, 1].

    ``size / (size + radius)``, with ``size`` twice the RMS spread of the cell's vertices (n, 3)
    along their middle principal axis (scene units, like ``radius``): the breadth across which a
    cage of that radius averages the cell's bending. A limb's is its thickness; a sheet's (an
    ear, a wing, a feather, 1/100 as thick as long) is its width, so a sheet is as floppy as a
    limb as wide, not stiffer than its thickness would make it (which kept 12-33 % of a
    feather's bending at the default offset). A cage as far out as that breadth keeps half of
    the cell's bending; a close one nearly all of it.
    """
    size = breadth(cell_vertices)
    return size / (size + radius) if size > 0 else 1.0


def kept_share(rest, faces, positions, rot, shift, radius: float, stray: float) -> np.ndarray:
    """(N,) float: share of its cell's non-rigid motion an offset cage of ``radius`` keeps at each frame.

    :func:`bend_share`, raised at the frames where the motion it leaves out would carry the part away
    from its cell by more than ``stray`` (``Settings.stray``) times the cell's
    :func:`~animcollage.geometry.thickness` plus ``radius`` (RMS over the cell's vertices of their gap to its best rigid motion ``rot`` (N, 3, 3),
    ``shift`` (N, 3)): a stiff part does not leave a thin body that bends or squashes under it, and a
    larger offset still makes a stiffer part. ``rest`` (n, 3) and ``positions`` (N, n, 3) are the cell
    with ``faces``.
    """
    rigid = rest @ np.swapaxes(rot, -1, -2) + shift[:, None]
    gap = np.sqrt(((positions - rigid) ** 2).sum(axis=-1).mean(axis=-1))  # (N,)
    limit = stray * (float(thickness(faces, rest)) + radius)
    floor = 1.0 - limit / np.maximum(gap, 1e-300)
    return np.clip(np.maximum(bend_share(rest, radius), floor), 0.0, 1.0)


IOU_PROBES = 256
"""Interior points of a shape that follow it through the frames to measure its IoU with the cell."""
_SAMPLE_WEIGHTS = np.array([[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4]]) / np.array([[3.0], [6.0], [6.0], [6.0]])
# barycentric weights of the four surface samples per cell triangle that tell a probe's side


def _interior_points(vertices, faces, most: int = IOU_PROBES):
    """Up to ``most`` voxel centres inside a closed mesh, on its own grid (:func:`~.voxel.voxelize_fine`: a
    thin shape has none at 16 voxels, and its part's IoU would read 0 at every frame)."""
    grid, inside = voxelize_fine(vertices, faces, most)
    return grid.points(inside, most)


def part_iou(shape_volume, probe_positions, cell_faces, cell_positions, reference_frame: int = 0, near: int = 8):
    """Volumetric IoU of a moving shape and its moving cell at every frame, cheaply.

    ``probe_positions`` are points inside the shape carried by the shape's own deformation, so
    they stay inside it; the share of them inside the cell at a frame times the shape's volume
    there is the intersection. A probe is inside where it lies behind the nearest of the cell's
    surface samples (four per triangle) that were nearest to it at ``reference_frame``; the
    cell's volume comes from the divergence theorem.

    Parameters
    ----------
    shape_volume : (N,) float
        The shape's volume at every frame.
    probe_positions : (N, s, 3) float
    cell_faces : (m, 3) int
    cell_positions : (N, n, 3) float
    reference_frame : int
    near : int
        Surface samples considered per probe.

    Returns
    -------
    (N,) float
    """
    n_frames = len(cell_positions)
    if probe_positions.shape[1] == 0:
        return np.zeros(n_frames)
    cells = np.asarray(cell_positions, float)
    faces = np.asarray(cell_faces)
    per = len(_SAMPLE_WEIGHTS)
    samples = np.einsum("sk,mkd->msd", _SAMPLE_WEIGHTS, cells[reference_frame][faces]).reshape(-1, 3)
    k = min(near, len(samples))
    _, idx = cKDTree(samples).query(probe_positions[reference_frame], k=k)
    # only the triangles near some probe are followed through the frames
    used, local = np.unique(idx.reshape(len(idx), k) // per, return_inverse=True)
    idx = (local.reshape(-1, k) * per + idx.reshape(-1, k) % per)  # (s, k) into the used triangles' samples
    tri = cells[:, faces[used]]  # (N, u, 3 corners, 3)
    normal = triangle_normals(faces[used], cells)  # (N, u, 3)
    samples = np.einsum("sk,nmkd->nmsd", _SAMPLE_WEIGHTS, tri).reshape(n_frames, -1, 3)
    gap = probe_positions[:, :, None, :] - samples[:, idx]  # (N, s, k, 3)
    nearest = np.argmin(np.einsum("nskd,nskd->nsk", gap, gap), axis=2)  # (N, s)
    pick = np.take_along_axis(idx[None], nearest[..., None], axis=2)[..., 0]  # sample index per frame and probe
    side = np.einsum("nsd,nsd->ns", np.take_along_axis(gap, nearest[..., None, None], axis=2)[:, :, 0],
                     normal[np.arange(n_frames)[:, None], pick // per])
    cell_volume = np.abs(signed_volume(faces, cells))
    both = np.minimum((side <= 0).mean(axis=1) * shape_volume, cell_volume)  # the overlap is in both
    return both / np.maximum(shape_volume + cell_volume - both, 1e-30)


def animate_parts(cells, fits, shapes, radius: float, settings: Settings = DEFAULTS, body=None) -> list:
    """Place each fit's shape in its cell and animate it (:func:`animate_part`), on every core
    (:func:`.parallel.map_cells`).

    Parameters
    ----------
    cells : list of cells.Cell
    fits : list of fit.Fit
        One per cell, same order: shape name, reference frame, (4, 4) placement matrix, and the
        placed vertices if known (else :func:`~.fit.conform.place` makes them).
    shapes : list of library.Shape
        Must hold every shape the fits name.
    radius : float
        Cage offset, scene units.
    settings : Settings
        Cage constants (see :func:`animate_part`); ``conform`` and ``seed`` place fits without vertices.
    body : ((T, 3) int, (N, V, 3) float), optional
        The animated surface, with which fits without vertices are placed (as
        :func:`~.fit.stage.fit_cells` placed them: :func:`~.fit.conform.place`).

    Returns
    -------
    list of Part
    """
    by_name = {s.name: s for s in shapes}

    def animate(cell, fit):
        shape = by_name[fit.shape]
        placed = fit.vertices
        if placed is None:
            placed = place(shape, fit, cell, settings, body)
        return animate_part(cell, placed, shape.faces, fit.reference_frame, radius, fit.shape, settings)

    with threadpool_limits(1, user_api="blas"):  # BLAS threads on top of the workers only cost time
        return map_cells(animate, cells, fits, cost=lambda cell, fit: len(cell.faces))


def save_collage(path, collage: Collage):
    """Write ``COLLAGE.npz`` atomically: ``count``; per part i ``part_{i}_faces``, ``part_{i}_positions``
    (N,n,3) float32, ``part_{i}_shape`` (str), ``part_{i}_reference_frame`` (int), plus the cage
    (``part_{i}_cage_faces``, ``part_{i}_cage_positions``), ``part_{i}_cell``, ``part_{i}_iou`` (N,) float32
    (the part's IoU with its cell at every frame, when known), ``part_{i}_binding`` (str, :attr:`Part.binding`;
    a file without it reads as "cage") and ``face_labels``."""
    arrays = {"count": len(collage.parts), "face_labels": collage.face_labels.astype(np.int32)}
    for i, p in enumerate(collage.parts):
        arrays.update({
            f"part_{i}_faces": p.faces, f"part_{i}_positions": p.positions, f"part_{i}_shape": p.shape,
            f"part_{i}_reference_frame": p.reference_frame, f"part_{i}_cell": p.cell,
            f"part_{i}_cage_faces": p.cage_faces, f"part_{i}_cage_positions": p.cage_positions,
            f"part_{i}_binding": p.binding,
        })
        if p.iou is not None:
            arrays[f"part_{i}_iou"] = np.asarray(p.iou, np.float32)
    with atomic_output(path) as tmp:
        np.savez_compressed(tmp, **arrays)


def load_collage(path) -> Collage:
    """Read a ``COLLAGE.npz`` written by :func:`save_collage` (timings are not stored)."""
    d = read_arrays(path, "collage", ("count", "face_labels"))
    try:
        parts = []
        for i in range(int(d["count"])):
            reference_frame, positions = int(d[f"part_{i}_reference_frame"]), d[f"part_{i}_positions"]
            binding = str(d.get(f"part_{i}_binding", "cage"))
            if binding not in BINDINGS:
                raise InputError(f"{path}: part {i} has binding {binding!r}, not one of {', '.join(BINDINGS)}")
            parts.append(Part(int(d[f"part_{i}_cell"]), str(d[f"part_{i}_shape"]), reference_frame,
                              d[f"part_{i}_faces"], positions[reference_frame], d[f"part_{i}_cage_faces"],
                              d[f"part_{i}_cage_positions"], d.get(f"part_{i}_iou"),
                              binding, _positions=positions))
    except KeyError as e:
        raise InputError(f"{path}: missing array {e} (not a collage file)") from None
    return Collage(parts, d["face_labels"])
