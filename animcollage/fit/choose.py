"""Beyond the paper: which of the best descriptor matches a cell gets, by how well each fits, with variety.

The best ``Settings.candidates`` of the descriptor ranking are fitted and re-ranked by how well
they fit over the representative frames (:func:`fit_quality`: IoU with the cell, share out of
the body, stretch), and the choice over all cells pays a repetition cost
(:func:`assign_with_variety`), so one shape does not take most cells when others fit nearly as well.
"""

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from ..geometry import kabsch
from ..settings import Settings
from ..voxel import Grid, interpolate, voxelize

_QUALITY_RESOLUTION = 16  # voxels along a cell's longest side when candidates are scored
_QUALITY_MARGIN = 0.25  # the scoring grid reaches this fraction of the cell's size beyond it


def _quality_grids(cell_faces, cell_positions, frames, body=None, resolution: int = _QUALITY_RESOLUTION,
                   body_frames=None) -> list:
    """Per frame of ``frames``: (frame, grid, voxel centres (P, 3), cell occupancy (P,), body occupancy (P,) or None).

    The grid covers the cell grown by :data:`_QUALITY_MARGIN` of its size each side, ``resolution``
    voxels along the cell's longest side; shared by all candidates of a cell (:func:`fit_quality`).
    The body is voxelised on that grid itself, so thin limbs are resolved as finely as the cell,
    by signed crossings (a body posed into itself stays solid where it overlaps itself); only at
    ``body_frames`` if given (it is the costly part), elsewhere the body occupancy is None.
    """
    out = []
    for t in frames:
        cur = np.asarray(cell_positions[t], float)
        grid = _scoring_grid(cur, resolution)
        in_body = None
        if body is not None and (body_frames is None or t in body_frames):
            in_body = voxelize(body[1][t], body[0], grid, union=True).ravel()
        out.append((t, grid, grid.centers().reshape(-1, 3), voxelize(cur, cell_faces, grid).ravel(), in_body))
    return out


def _scoring_grid(cell_vertices, resolution: int = _QUALITY_RESOLUTION) -> Grid:
    """The grid of :func:`_quality_grids` around a cell at one frame (its vertices (n, 3))."""
    lo, hi = cell_vertices.min(0), cell_vertices.max(0)
    grow = _QUALITY_MARGIN * (hi - lo).max()
    return Grid.fitting(np.array([lo - grow, hi + grow]), int(round(resolution * (1 + 2 * _QUALITY_MARGIN))))


def _occupancy_lookup(grid, occupancy):
    """``inside(points (P, 3)) -> (P,) float``: ``occupancy`` (grid.shape) bool, trilinear, 0 beyond the grid."""
    values = occupancy.reshape(grid.shape).astype(float)
    return lambda x: ndimage.map_coordinates(values, ((x - grid.origin) / grid.pitch).T, order=1, cval=0.0)


def _body_lookup(grids, frame):
    """The body's :func:`_occupancy_lookup` at ``frame`` from :func:`_quality_grids`, or None."""
    for t, grid, _, _, in_body in grids:
        if t == frame and in_body is not None:
            return _occupancy_lookup(grid, in_body)
    return None


def fit_quality(shape_model, matrix, cell_faces, cell_positions, reference_frame, frames, body=None,
                resolution: int = _QUALITY_RESOLUTION, grids=None):
    """How well a placed shape fits its cell over some frames, carried by the cell's best rigid motion.

    At every frame of ``frames`` the shape, placed by ``matrix`` at ``reference_frame``, is moved by
    the rigid motion (Kabsch) that takes the cell there; on a voxel grid around the cell (its size
    grown by a quarter each side, ``resolution`` voxels along its longest side) it is compared with
    the cell and, if given, the body.

    Parameters
    ----------
    shape_model : dict
        :func:`_shape_model` of the shape.
    matrix : (4, 4) float
        The placement (:func:`fit_shape`).
    cell_faces : (m, 3) int
    cell_positions : (N, n, 3) float
    reference_frame : int
    frames : sequence of int
    body : ((T, 3) int, (N, V, 3) float), optional
        The whole animated surface; without it protrusion is 0.
    resolution : int
    grids : list, optional
        :func:`_quality_grids` of the cell for ``frames`` (shared by the candidates of a cell).

    Returns
    -------
    iou, protrusion, stretch : float
        Mean over ``frames`` of the volumetric IoU of shape and cell and of the share of the shape
        outside the body; largest over smallest axis scale of ``matrix``.
    """
    if grids is None:
        grids = _quality_grids(cell_faces, cell_positions, frames, body, resolution)
    linear = matrix[:3, :3]
    inverse = np.linalg.inv(linear)
    grid_s, occupancy_s = shape_model["grid"], shape_model["occupancy"]
    expected = shape_model["volume"] * abs(np.linalg.det(linear))
    ref = np.asarray(cell_positions[reference_frame], float)
    # the cell's rigid motion from the reference frame to every frame, in one batch
    rots, shifts = kabsch(ref, np.asarray(np.asarray(cell_positions)[[t for t, *_ in grids]], float))
    ious, outside = [], []
    for (t, grid, centres, cell, in_body), rot, shift in zip(grids, rots, shifts):
        # back to the shape's own coordinates, ((centres - shift) @ rot - matrix[:3, 3]) @ inverse.T,
        # in its grid's index units
        to_grid = rot @ inverse.T / grid_s.pitch
        index = centres @ to_grid - ((shift @ rot + matrix[:3, 3]) @ inverse.T + grid_s.origin) / grid_s.pitch
        inside = interpolate(occupancy_s, index)
        voxel = grid.voxel_volume
        held = inside.sum() * voxel
        both = inside[cell].sum() * voxel
        missing = max(expected - held, 0.0)  # beyond the grid: outside the cell, and counted as outside the body
        ious.append(both / max(held + missing + cell.sum() * voxel - both, 1e-30))
        if in_body is not None:
            outside.append((inside[~in_body].sum() * voxel + missing) / max(held + missing, 1e-30))
    scales = np.linalg.svd(linear, compute_uv=False)
    return float(np.mean(ious)), float(np.mean(outside)) if outside else 0.0, float(scales.max() / scales.min())


def _quality_score(iou, protrusion, stretch, settings: Settings):
    """One number per candidate, larger is better: its IoU less ``settings.protrusion_weight`` times its share out
    of the body and ``settings.stretch_weight`` times its stretch's log over that of ``settings.max_stretch``."""
    return (iou - settings.protrusion_weight * protrusion
            - settings.stretch_weight * np.log(stretch) / np.log(settings.max_stretch))


def assign_with_variety(scores, shape_of, repetition: float, max_share: float, locked=()):
    """Choose one candidate per cell: best fit, less a cost for shapes that many other cells use.

    Minimises ``sum over cells (best score - chosen score) + sum over shapes of their use costs``,
    exactly, as an assignment of cells to copies of shapes (:func:`scipy.optimize.linear_sum_assignment`).
    The j-th cell (from 0) that uses a shape costs ``repetition * j / (cells - 1)``, at most
    ``repetition``: a shape that fits nearly as well as the one most cells use thus takes some of its
    cells; one that fits worse by more than ``repetition`` never does. Beyond :func:`share_bound` cells
    a further use costs 1 more (a whole IoU, the scores' unit): a shape exceeds its share only where
    every other candidate of the cell fits worse than not at all, or where the cell has no other candidate.

    Parameters
    ----------
    scores : list of (c_i,) float
        Per cell, the scores of its candidates (larger is better).
    shape_of : list of (c_i,) int
        Per cell, the shape of each candidate.
    repetition : float
    max_share : float
        Share of the cells one shape may take before its uses cost a whole IoU each (1: no bound).
    locked : set of int
        Cells (indices into ``scores``) whose choice is fixed to their candidate 0.

    Returns
    -------
    (cells,) int
        The chosen candidate of each cell.
    """
    n = len(scores)
    shapes = sorted({shape for row in shape_of for shape in row})
    column = {shape: i for i, shape in enumerate(shapes)}
    cap = share_bound(n, max_share)
    uses = np.arange(n)
    use_cost = repetition * uses / max(n - 1, 1) + (uses >= cap)  # (n,) the j-th use of a shape
    big = 1e6  # a candidate the cell does not have
    cost = np.full((n, len(shapes), n), big)
    for i, (row, shape_row) in enumerate(zip(scores, shape_of)):
        row = np.asarray(row, float)
        options = [0] if i in locked else range(len(row))
        for c in options:
            j = column[shape_row[c]]
            cost[i, j] = np.minimum(cost[i, j], row.max() - row[c] + use_cost)
    cells, copies = linear_sum_assignment(cost.reshape(n, -1))
    choice = np.zeros(n, int)
    for i, flat in zip(cells, copies):
        shape = shapes[flat // n]
        row = np.asarray(scores[i], float)
        options = [0] if i in locked else range(len(row))
        choice[i] = max((c for c in options if shape_of[i][c] == shape), key=lambda c: row[c])
    return choice


def share_bound(cells: int, max_share: float) -> int:
    """The most cells one shape may take: ``max(1, floor(max_share * cells))``."""
    return max(1, int(np.floor(max_share * cells + 1e-9)))


def over_share(choice, shape_of, max_share: float) -> list:
    """Cells (indices) whose chosen shape more than :func:`share_bound` cells use.

    ``choice`` (cells,) int and ``shape_of`` as :func:`assign_with_variety` takes and returns them.
    """
    used = [shape_of[i][c] for i, c in enumerate(choice)]
    cap = share_bound(len(choice), max_share)
    return [i for i, shape in enumerate(used) if used.count(shape) > cap]
