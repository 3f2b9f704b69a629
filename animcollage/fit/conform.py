"""Beyond the paper: a fitted shape bent part of the way toward its cell's surface, kept inside the body.

:func:`conform_shape` bends the shape ``Settings.conform`` of the way toward its cell (its outline
fills the cell better, its own detail stays); :func:`place` makes a fit's placed vertices: the
affine fit, then the bend, all the way where the shape would stick out of the body, what is still
outside pressed onto the cell, all of it no further than the shape stays itself
(:func:`recognisable`); a sheet's shape is pressed onto it.
"""

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..animate.mvc import closest_points
from ..cells.skeleton import vertex_normals
from ..geometry import thickness
from ..mesh import vertex_adjacency, vertex_face_incidence
from ..settings import DEFAULTS, Settings
from ..voxel import voxelize
from .choose import _QUALITY_RESOLUTION, _occupancy_lookup, _scoring_grid
from .register import _samples


def conform_shape(vertices, faces, cell_vertices, cell_faces, conform: float, settings: Settings = DEFAULTS,
                  inside_body=None) -> np.ndarray:
    """Bend a placed shape toward its cell's surface, keeping the shape's own detail.

    Beyond the paper, whose shapes keep their form up to an affine map: a library shape rarely
    fills a limb or a torso (a round fruit fills about two thirds of a cylinder), so the
    collage loses volume and sticks out. In each of ``settings.conform_steps`` steps, surface samples
    of shape and cell are paired both ways (each shape sample with its nearest cell sample, each
    cell sample with its nearest shape sample, as in ICP), and every shape vertex moves by a
    share of the mean pull of its ``settings.conform_neighbours`` nearest pairs. The motion is
    smooth at the scale of those neighbours, so bumps, grooves and threads ride along: the
    shape's outline moves toward the cell, its detail stays. The moves are then smoothed over the
    shape's edges (``settings.conform_smoothing`` times half its own, half its neighbours' mean),
    which takes out the ripples of the random pairing. With the body (``inside_body``), a shape
    inside it only grows toward its cell (the inward part of a move is dropped: a shape that reaches
    into a neighbouring cell keeps covering it), and where it sticks out of the body it closes the
    whole gap instead: a shape may keep its form inside the body, not beyond it. With the body, no
    vertex moves in all further than its share of its distance to the cell's surface.

    Parameters
    ----------
    vertices : (V, 3) float
        The shape placed in the cell (scene units).
    faces : (F, 3) int
        The shape's triangles.
    cell_vertices : (n, 3) float
    cell_faces : (m, 3) int
        The cell at the same frame.
    conform : float
        Share of the gap to the cell closed over all steps, 0..1 (``Settings.conform``): 0 leaves
        the shape as it is, 1 wraps it onto the cell.
    settings : Settings
        ``conform_steps``, ``conform_samples`` (surface samples of shape and cell per step),
        ``conform_neighbours``, ``conform_smoothing``, and ``seed`` (of the samples).
    inside_body : callable, optional
        ``inside_body(points (P, 3)) -> (P,)`` occupancy (0..1) of the body at that frame. Each
        vertex's share of the gap is ``conform + (1 - conform) * outside``, with ``outside`` its
        share outside the body smoothed over the shape's edges as the moves are (so no crease
        runs along the body's surface).

    Returns
    -------
    (V, 3) float
        The bent shape's vertices.
    """
    moved = np.asarray(vertices, float).copy()
    if conform <= 0:
        return moved
    rng = np.random.default_rng(settings.seed)
    target = _samples(cell_vertices, cell_faces, settings.conform_samples, rng)
    target_tree = cKDTree(target)
    faces = np.asarray(faces)
    neighbours = vertex_adjacency(faces, len(moved)).astype(float)
    mean_of_neighbours = sp.diags(1.0 / np.maximum(np.asarray(neighbours.sum(axis=1)).ravel(), 1.0)) @ neighbours
    incidence = vertex_face_incidence(faces, len(moved))
    outside = np.zeros(len(moved))  # (V,) share of each vertex outside the body, smoothed over the edges
    if inside_body is not None:
        outside = 1.0 - np.clip(inside_body(moved), 0.0, 1.0)
        for _ in range(settings.conform_smoothing):
            outside = 0.5 * (outside + mean_of_neighbours @ outside)
        outside = np.clip(outside, 0.0, 1.0)  # (the smoothing's rounding may pass 1)
    share = conform + (1.0 - conform) * outside  # outside the body, the whole gap
    if inside_body is not None:  # (V,) how far each vertex may move in all: its share of its distance to the cell
        start = moved.copy()
        limit = share * np.linalg.norm(closest_points(moved, cell_vertices, cell_faces, near=_GAP_NEAR) - moved, axis=1)
    step = (1.0 - (1.0 - share) ** (1.0 / settings.conform_steps))[:, None]
    for _ in range(settings.conform_steps):
        source = _samples(moved, faces, settings.conform_samples, rng)
        _, to_cell = target_tree.query(source)
        _, to_shape = cKDTree(source).query(target)
        where = np.concatenate([source, source[to_shape]])
        pull = np.concatenate([target[to_cell] - source, target - source[to_shape]])
        k = min(settings.conform_neighbours, len(where))
        _, near = cKDTree(where).query(moved, k)
        # (V, pairs): the mean over each vertex's k nearest pairs
        mean_of_near = sp.csr_matrix((np.full(near.size, 1.0 / k), near.ravel(), np.arange(0, near.size + 1, k)),
                                     shape=(len(moved), len(where)))
        move = mean_of_near @ pull
        for _ in range(settings.conform_smoothing):
            move = 0.5 * (move + mean_of_neighbours @ move)
        if inside_body is not None:
            # inside the body a shape only grows toward its cell: pulled in there, it would uncover the
            # neighbouring cell it reaches into; out of the body the whole move stays
            normals = vertex_normals(faces, moved, incidence)  # outward: library shapes enclose positive volume
            inward = np.minimum(np.einsum("ij,ij->i", move, normals), 0.0)
            move -= ((1.0 - outside) * inward)[:, None] * normals
        moved += step * move
        if inside_body is not None:
            # in all, no further than its share of the gap: a mean of pulls can be many times a vertex's own
            # gap (a bulge's pull spreads over the shape), and such a move carries the shape through the cell
            shift = moved - start
            length = np.linalg.norm(shift, axis=1)
            moved = start + shift * (np.minimum(length, limit) / np.maximum(length, 1e-300))[:, None]
    return moved


def place(shape, fit, cell, settings: Settings = DEFAULTS, body=None) -> np.ndarray:
    """(V, 3) float: ``shape``'s vertices as ``fit`` places them in ``cell``: the affine fit, then :func:`conform_shape`
    and the press, as far as the shape stays itself (:func:`recognisable`).

    ``shape`` has ``vertices`` (V, 3) and ``faces``; ``cell`` has ``faces`` and ``positions``
    (N, n, 3); the cell is taken at ``fit.reference_frame``. ``body`` ((T, 3) int, (N, V, 3)
    float), optional, is the animated surface: where the shape sticks out of it, it is bent
    fully onto the cell (:func:`conform_shape`), and the vertices still outside are pressed onto
    the cell's surface (:func:`~animcollage.animate.mvc.closest_points`; not at ``settings.conform`` 0, which
    keeps the library shape as the paper does). The body is
    voxelised around the cell as the candidates' scoring grid is (:func:`_scoring_grid`: the cell
    and a quarter of its size around it), with at least :data:`_BODY_VOXELS` voxels across the
    cell's :func:`~animcollage.geometry.thickness` (a strap, a flap) up to :data:`_BODY_RESOLUTION`; beyond
    that grid a shape counts as outside. The shape of a sheet (a cell whose binding is "surface", a
    feather: :func:`~animcollage.cells.cell.is_sheet`) is bent all the way onto it and pressed onto it
    whole, ``settings.press_inset`` of the sheet's thickness beneath its surface, whatever
    ``settings.conform``: nothing with volume fits in a sheet, and the shape's outline then covers the
    sheet's.
    """
    placed = np.asarray(shape.vertices, float) @ fit.matrix[:3, :3].T + fit.matrix[:3, 3]
    t, inside = fit.reference_frame, None
    cell_vertices = np.asarray(cell.positions[t], float)
    thick = float(thickness(cell.faces, cell_vertices))
    if cell.binding == "surface":  # a sheet: bent all the way, then pressed; no form with volume fits in it
        moved = conform_shape(placed, shape.faces, cell_vertices, cell.faces, 1.0, settings)
        return closest_points(moved, cell_vertices, cell.faces, settings.press_inset * thick)
    if body is not None:  # the body alone, on a grid fine enough to hold the cell's thickness
        longest = np.ptp(cell_vertices, axis=0).max()
        resolution = int(np.clip(np.ceil(_BODY_VOXELS * longest / max(thick, 1e-300)),
                                 _QUALITY_RESOLUTION, _BODY_RESOLUTION))
        grid = _scoring_grid(cell_vertices, resolution)
        inside = _occupancy_lookup(grid, voxelize(body[1][t], body[0], grid, union=True))
    moved = conform_shape(placed, shape.faces, cell_vertices, cell.faces, settings.conform, settings, inside)
    if inside is not None and settings.conform > 0:  # what the bending left outside the body is pressed onto it
        out = inside(moved) < 0.5
        if out.any():
            moved[out] = closest_points(moved[out], cell_vertices, cell.faces)
    return recognisable(shape.vertices, placed, moved, settings)


def deviation(library, placed):
    """(R, kappa) of ``placed`` (V, 3) against the ``library`` vertices (V, 3) it was made from.

    With ``q = A s + b`` the least-squares affine image of the library vertices ``s``, R is
    RMS ``|placed - q|`` over RMS ``|q - mean(q)|`` (0 for an affine placement) and kappa is
    ``sigma_max(A) / sigma_min(A)`` (1 for a similarity).
    """
    s = np.column_stack([np.asarray(library, float), np.ones(len(library))])
    solution = np.linalg.lstsq(s, placed, rcond=None)[0]
    q = s @ solution
    spread = np.sqrt(((q - q.mean(axis=0)) ** 2).sum(axis=1).mean())
    sigma = np.linalg.svd(solution[:3], compute_uv=False)
    return np.sqrt(((placed - q) ** 2).sum(axis=1).mean()) / max(spread, 1e-300), sigma[0] / max(sigma[-1], 1e-300)


def recognisable(library, affine, bent, settings: Settings = DEFAULTS, steps: int = 8) -> np.ndarray:
    """(V, 3) float: ``affine + t (bent - affine)`` with the largest ``t`` in 0..1 (to 1/2**``steps``) whose
    :func:`deviation` from the ``library`` vertices is within ``settings.max_deviation`` and ``max_anisotropy``.

    ``affine`` (V, 3) is the library shape under its fit's affine map, ``bent`` (V, 3) the same
    vertices after :func:`conform_shape`; a bend that would make the shape another shape is taken
    back part of the way, all of it at worst (where the affine fit's own stretch passes the bound).
    """
    def holds(t):
        r, kappa = deviation(library, affine + t * (bent - affine))
        return r <= settings.max_deviation and kappa <= settings.max_anisotropy

    if holds(1.0):
        return bent
    low, high = 0.0, 1.0
    for _ in range(steps):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if holds(middle) else (low, middle)
    return affine + low * (bent - affine)


_GAP_NEAR = 2  # conform_shape finds a vertex's distance to its cell on the triangles of its 4 * this nearest samples
_BODY_VOXELS = 4  # place() looks the body up on a grid with this many voxels across the cell's thickness
_BODY_RESOLUTION = 64  # ... but at most this many along the cell's longest side (as the scoring grid counts)
