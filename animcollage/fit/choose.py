"""Beyond the paper: which of the best descriptor matches a cell gets, by how well each fits, with variety.

The best ``Settings.candidates`` of the descriptor ranking are fitted and re-ranked by how well
they fit over the representative frames (:func:`fit_quality`: IoU with the cell, share out of
the body, stretch), and the choice over all cells pays a repetition cost
(:func:`assign_with_variety`), so one shape does not take most cells when others fit nearly as well.
"""

import numpy as np
from scipy import ndimage

from ..geometry import kabsch
from ..settings import Settings
from ..voxel import Grid, voxelize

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
    ious, outside = [], []
    for t, grid, centres, cell, in_body in grids:
        rot, shift = kabsch(ref, np.asarray(cell_positions[t], float))
        # back to the shape's own coordinates, ((centres - shift) @ rot - matrix[:3, 3]) @ inverse.T,
        # in its grid's index units
        to_grid = rot @ inverse.T / grid_s.pitch
        index = centres @ to_grid - ((shift @ rot + matrix[:3, 3]) @ inverse.T + grid_s.origin) / grid_s.pitch
        inside = ndimage.map_coordinates(occupancy_s, index.T, order=1, cval=0.0)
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


def assign_with_variety(scores, shape_of, repetition: float, locked=(), passes: int = 20):
    """Choose one candidate per cell: best fit, less a cost for shapes that many other cells use.

    Minimises ``sum over cells (best score - chosen score) + repetition * sum over cells of the share
    of the other cells using the same shape`` by coordinate descent (cells in order, until no cell
    changes), starting from every cell's best. A shape that fits nearly as well as the one most
    cells use thus takes some of its cells; a much worse one never does.

    Parameters
    ----------
    scores : list of (c_i,) float
        Per cell, the scores of its candidates (larger is better).
    shape_of : list of (c_i,) int
        Per cell, the shape of each candidate.
    locked : set of int
        Cells (indices into ``scores``) whose choice is fixed to their candidate 0.
    repetition : float
    passes : int
        Most sweeps over the cells.

    Returns
    -------
    (cells,) int
        The chosen candidate of each cell.
    """
    n = len(scores)
    choice = np.array([0 if i in locked else int(np.argmax(s)) for i, s in enumerate(scores)])
    if n < 2 or repetition <= 0:
        return choice
    counts = {}
    for i in range(n):
        counts[shape_of[i][choice[i]]] = counts.get(shape_of[i][choice[i]], 0) + 1
    for _ in range(passes):
        changed = False
        for i in range(n):
            if i in locked or len(scores[i]) < 2:
                continue
            counts[shape_of[i][choice[i]]] -= 1
            cost = [max(scores[i]) - s + repetition * counts.get(shape, 0) / (n - 1)
                    for s, shape in zip(scores[i], shape_of[i])]
            best = int(np.argmin(cost))
            changed |= best != choice[i]
            choice[i] = best
            counts[shape_of[i][best]] = counts.get(shape_of[i][best], 0) + 1
        if not changed:
            break
    return choice
