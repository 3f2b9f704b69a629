"""The animation cell (paper Sect. 5): a closed volume mesh per patch, every frame, and how a shape rides it.

A cell knows its binding, decided once from its patch: ``"surface"`` for a sheet (a thin piece of
the body, :func:`is_sheet`), ``"cage"`` otherwise. Cells are saved as ``.npz`` (:func:`save_cells`).
"""

from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix

from ..errors import InputError
from ..geometry import breadth, cross, norm, signed_volume, triangle_normals
from ..io import atomic_output, read_arrays
from ..settings import DEFAULTS
from .skeleton import frame_block

BINDINGS = ("cage", "surface")
"""The values of :attr:`Cell.binding`."""


def is_sheet(volumes, areas, breadths, sheet: float) -> bool:
    """Whether a patch is a thin piece of the body (a feather, a fin, a flap of cloth): a sheet.

    Its thickness, twice its volume closed down to the medial skeleton over its own area (a slab's
    thickness, a limb's radius; ``volumes`` and ``areas`` (N,) per frame), is below ``sheet``
    (``Settings.sheet``) of its :func:`~animcollage.geometry.breadth` (``breadths`` (N,)), in the median
    over the frames (a bending sheet curls up, and its breadth with it). Scene units. The closure's own
    area does not count, so a long cut never makes a limb thin.
    """
    thickness = 2 * np.abs(volumes) / np.maximum(areas, 1e-300)
    return bool(np.median(thickness / np.maximum(breadths, 1e-300)) < sheet)


def group_sums(faces, groups, n_groups, positions):
    """((N, n_groups) float, (N, n_groups) float): the signed volume (cubic scene units) and the area (square scene
    units) of each group's triangles at every frame, a block of frames at a time.

    ``faces`` (T, 3) int on ``positions`` (N, V, 3) float; ``groups`` is (T,) int, each triangle's group
    0..n_groups-1, or (k, T) int for a triangle in k groups at once (its patch and its piece).
    """
    groups = np.atleast_2d(groups)
    n_frames, count = len(positions), len(faces)
    membership = csr_matrix((np.ones(groups.size), (np.tile(np.arange(count), len(groups)), groups.ravel())),
                            shape=(count, n_groups)).T.tocsr()
    volumes, areas = np.zeros((n_frames, n_groups)), np.zeros((n_frames, n_groups))
    block = frame_block(count)
    for start in range(0, n_frames, block):
        x = np.asarray(positions[start:start + block], float)
        a = x[:, faces[:, 0]]
        normal = cross(x[:, faces[:, 1]] - a, x[:, faces[:, 2]] - a)  # (n, T, 3), twice the area
        # the tetrahedron from the origin: a . (b x c) = a . ((b - a) x (c - a))
        volumes[start:start + block] = (membership @ (np.einsum("nti,nti->nt", a, normal) / 6.0).T).T
        areas[start:start + block] = (membership @ (0.5 * norm(normal)).T).T
    return volumes, areas


def sheet_pieces(faces: np.ndarray, positions: np.ndarray, components: np.ndarray, sheet: float,
                 sums=None) -> np.ndarray:
    """(pieces,) bool: the separate pieces of a mesh that are sheets (:func:`is_sheet` below ``sheet``: a feather,
    thin and closed), from their own volume and area in every frame. ``faces`` (T, 3) int, ``positions``
    (N, V, 3), ``components`` (T,) int the piece of every triangle, 0..pieces-1; ``sums``, optional, the pieces'
    signed volumes and areas (both (N, pieces) float) when the caller has them."""
    n = int(components.max()) + 1
    volume, area = group_sums(faces, components, n, positions) if sums is None else sums
    order = np.argsort(components, kind="stable")
    return np.array([is_sheet(volume[:, p], area[:, p], breadth(positions[:, np.unique(faces[f])]), sheet)
                     for p, f in enumerate(np.split(order, np.cumsum(np.bincount(components, minlength=n))[:-1]))])


@dataclass
class Cell:
    """The closed volume mesh of one patch over all frames.

    Attributes
    ----------
    patch : int
        Label of the patch it closes.
    faces : (m, 3) int32
        Closed, consistently outward-oriented triangles (the patch's own first).
    positions : (N, n, 3) float32
        Vertex positions in every frame, scene units.
    source_vertex : (n,) int32
        Mesh vertex each cell vertex copies, or -1 for an added vertex (fan centre or shell).
    binding : str
        How a shape follows the cell (:data:`BINDINGS`): ``"cage"``, from inside an offset cage; ``"surface"``
        for a sheet (:func:`is_sheet`), on the cell's own surface. Decided by
        :func:`~.closure.build_cells`; when not given, from the cell itself (its patch is its triangles on
        copied vertices only) with the default ``Settings.sheet``.
    """

    patch: int
    faces: np.ndarray
    positions: np.ndarray
    source_vertex: np.ndarray
    binding: str = None

    def __post_init__(self):
        if self.binding is None:
            x = np.asarray(self.positions, float)
            own = (self.source_vertex[self.faces] >= 0).all(axis=1)
            patch = self.faces[own] if own.any() else self.faces
            area = 0.5 * norm(triangle_normals(patch, x)).sum(axis=-1)
            sheet = is_sheet(signed_volume(self.faces, x), area, breadth(x[:, np.unique(patch)]), DEFAULTS.sheet)
            self.binding = "surface" if sheet else "cage"
        elif self.binding not in BINDINGS:
            raise InputError(f"cell {self.patch}: binding {self.binding!r}, not one of {', '.join(BINDINGS)}")


def save_cells(path, cells: list):
    """Save cells as ``.npz``: ``count`` and, for cell i, ``cell_{i}_faces`` (m, 3) int32,
    ``cell_{i}_positions`` (N, n, 3) float32, ``cell_{i}_patch``, ``cell_{i}_source_vertex`` (n,) int32 and
    ``cell_{i}_binding`` (str, :attr:`Cell.binding`).

    Written atomically.
    """
    arrays = {"count": np.int64(len(cells))}
    for i, c in enumerate(cells):
        arrays[f"cell_{i}_faces"] = np.asarray(c.faces, np.int32)
        arrays[f"cell_{i}_positions"] = np.asarray(c.positions, np.float32)
        arrays[f"cell_{i}_patch"] = np.int64(c.patch)
        arrays[f"cell_{i}_source_vertex"] = np.asarray(c.source_vertex, np.int32)
        arrays[f"cell_{i}_binding"] = c.binding
    with atomic_output(path) as tmp:
        np.savez(tmp, **arrays)


def load_cells(path) -> list:
    """Read cells written by :func:`save_cells`; raises InputError naming the file if it is unusable.

    ``cell_{i}_source_vertex`` is optional (all -1 when missing), and so is ``cell_{i}_binding`` (decided from the
    cell when missing).
    """
    data = read_arrays(path, "cells", ("count",))
    cells = []
    for i in range(int(data["count"])):
        names = [f"cell_{i}_faces", f"cell_{i}_positions", f"cell_{i}_patch"]
        missing = [n for n in names if n not in data]
        if missing:
            raise InputError(f"{path}: missing array(s) {', '.join(missing)}")
        faces, positions = data[names[0]], data[names[1]]
        if faces.ndim != 2 or faces.shape[1:] != (3,) or positions.ndim != 3 or positions.shape[2] != 3:
            raise InputError(f"{path}: cell {i} has faces {faces.shape} and positions {positions.shape}, "
                             f"expected (m, 3) and (N, n, 3)")
        if faces.size and (faces.min() < 0 or faces.max() >= positions.shape[1]):
            raise InputError(f"{path}: cell {i} has a face index outside 0..{positions.shape[1] - 1}")
        source = data.get(f"cell_{i}_source_vertex", np.full(positions.shape[1], -1))
        binding = data.get(f"cell_{i}_binding")
        cells.append(Cell(int(data[names[2]]), faces.astype(np.int32), positions.astype(np.float32),
                          source.astype(np.int32), None if binding is None else str(binding)))
    return cells
