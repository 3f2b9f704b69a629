"""Spatio-temporal matching of library shapes to animation cells and their fit (paper Sect. 6.2).

For every cell, :func:`representative_frames` picks ``r`` frames that span its range of
deformation; the library shape with the smallest summed descriptor distance over those frames
is chosen (:func:`match_cell`), and the representative frame it resembles most becomes the
reference frame ``t_m``. :func:`fit_shape` places the shape into the cell at ``t_m``: PCA
alignment, ICP, then a volumetric scale search.

Beyond the paper, :func:`fit_cells` does not take the descriptor's first choice blindly: the
best ``Settings.candidates`` of its ranking are all fitted and re-ranked by how well they actually
fit over the representative frames (:func:`fit_quality`: IoU with the cell, share out of the
body, stretch), and the choice over all cells pays a repetition cost
(:func:`assign_with_variety`), so one shape does not take most cells when others fit nearly as
well. Given the body, the fit itself also keeps the shape from bulging out of it.

Last, beyond the paper too, the chosen shape is bent part of the way toward its cell's surface
(:func:`conform_shape`, ``Settings.conform``): its outline fills the cell better, its own detail
stays. The candidates are ranked before this, as the library made them.

Scaling: by default the shape is scaled along each of its principal axes (an affine map,
``scaling="axes"``), not uniformly. The collage wants its parts to fill their cells, which a
similarity does poorly for a round shape in a long cell; on the horse (k=35, ``bench/fit.py``)
per-axis scaling gives a higher IoU with the cell and a higher coverage of the horse at the
same precision. The scale search weighs coverage against precision with ``fill``
(``Settings.fill``; with the conform step after it, 4 was chosen with ``bench/quality.py`` on the
horse, the lion and the dancer: the inflated shape is then pulled back onto its cell).
"""

from dataclasses import dataclass
from itertools import permutations, product

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform
from threadpoolctl import threadpool_limits

from .descriptor import BANDWIDTH, N_SPHERES, RESOLUTION, cached_descriptor, descriptor_distances, shape_descriptor
from .errors import InputError
from .geometry import cross, kabsch, thickness, triangle_areas
from .mesh import vertex_adjacency
from .mvc import closest_points
from .parallel import map_cells
from .settings import DEFAULTS
from .voxel import Grid, voxelize, voxelize_fine

#: Principal axes whose variances differ by less than this factor may be swapped by the fit.
AXIS_TIE = 1.3
_CONVERGED = 1e-3  # ICP stops when an iteration lowers the squared gap by less than this fraction
_PROBES = 2048  # random cell voxel centres that measure the overlap of shape and cell
_INTERIOR = 256  # points inside a shape that measure its protrusion out of the body
_UNIFORM_STEPS = np.linspace(0.8, 1.6, 9)  # factors tried on all scales at once
_AXIS_STEPS = np.array([0.95, 1.0, 1.05])  # then on each principal axis
_CONFORM_STEPS = 3  # steps of conform_shape; each closes the same share of the remaining gap
_CONFORM_SAMPLES = 750  # surface samples of the shape and of the cell per step
_CONFORM_NEIGHBOURS = 16  # samples whose pulls a vertex averages: the bend is smooth at that scale
# (16 of 2 x 750 pairs cover the same share of the surface as 32 of 2 x 1500 did, at 0.57x the time;
# bench/quality gave the same rows to 0.002)
_CONFORM_SMOOTHING = 10  # then this many times, each vertex's move is averaged with its neighbours' (halves)


def representative_frames(positions, r: int, seed: int = 0) -> np.ndarray:
    """Frames that span a cell's range of deformation, by farthest-pose sampling.

    Every frame is rigidly aligned to frame 0 (Kabsch), so rigid motion of the whole cell
    does not count as deformation; the pose distance is the Euclidean distance between the
    aligned (n, 3) vertex arrays. The first frame is the one farthest from a frame drawn with ``seed`` (an
    extreme pose); each next one is the frame farthest from those already taken.

    Parameters
    ----------
    positions : (N, n, 3) float
        The cell's vertices at every frame.
    r : int
        How many frames (at most N).
    seed : int

    Returns
    -------
    (min(r, N),) int
        Distinct frame indices, ascending.
    """
    x = np.asarray(positions, float)
    n = len(x)
    if r < 1:
        raise InputError(f"need at least 1 representative frame, got r={r}")
    rotation, translation = kabsch(x, x[0])
    aligned = (x @ np.swapaxes(rotation, -1, -2) + translation[:, None, :]).reshape(n, -1)
    dist = squareform(pdist(aligned))
    chosen = [int(np.argmax(dist[np.random.default_rng(seed).integers(n)]))]  # an extreme pose
    nearest = dist[chosen[0]].copy()
    for _ in range(min(r, n) - 1):
        nearest[chosen] = -np.inf
        chosen.append(int(np.argmax(nearest)))
        nearest = np.minimum(nearest, dist[chosen[-1]])
    return np.sort(chosen)


def match_cell(cell_faces, cell_positions, shape_descriptors, r: int = DEFAULTS.representatives, seed: int = 0,
               n_spheres: int = N_SPHERES, bandwidth: int = BANDWIDTH, resolution: int = RESOLUTION, frames=None):
    """Rank shapes for a cell by their summed descriptor distance over the representative frames.

    Parameters
    ----------
    cell_faces : (m, 3) int
    cell_positions : (N, n, 3) float
    shape_descriptors : (S, q, h) float
        Descriptors of the candidate shapes, made with the same parameters.
    r, seed : int
        Representative frames (:func:`representative_frames`).
    n_spheres, bandwidth, resolution : int
        Descriptor parameters (:func:`~animcollage.descriptor.shape_descriptor`).
    frames : (r,) int, optional
        :func:`representative_frames` of the cell with ``r`` and ``seed``, when the caller has them.

    Returns
    -------
    list of (shape_index, d_glob, t_m)
        Best first. ``d_glob`` is the sum of the distances (radians) over the frames; ``t_m``
        the representative frame whose pose matches that shape best.
    """
    frames = representative_frames(cell_positions, r, seed) if frames is None else np.asarray(frames)
    dist = np.stack([descriptor_distances(shape_descriptor(cell_positions[t], cell_faces, n_spheres, bandwidth,
                                                           resolution), shape_descriptors) for t in frames])
    d_glob = dist.sum(axis=0)
    t_m = frames[dist.argmin(axis=0)]
    return [(int(s), float(d_glob[s]), int(t_m[s])) for s in np.argsort(d_glob, kind="stable")]


def _solid(vertices, faces, resolution):
    """The voxelised solid of a cell: occupied voxel centres (P, 3), one voxel's volume, scene units.

    Voxels rather than exact moments: a cell closed by fans can self-intersect in a bent pose
    (where exact moments count overlaps twice); the voxeliser's majority vote copes. A cell too thin to
    hold 4 voxels is voxelised on a finer grid (up to 8 times).
    """
    vertices = np.asarray(vertices, float)
    grid, inside = voxelize_fine(vertices, faces, 4, resolution)
    points = grid.points(inside)
    if len(points) < 4:
        raise InputError(f"mesh of {len(faces)} triangles encloses no volume at resolution {resolution}; is it closed?")
    return points, grid.voxel_volume


def _exact_solid(vertices, faces):
    """Centre (3,), covariance (3, 3) and volume of a closed, consistently oriented mesh, scene units.

    Exact moments of the signed tetrahedra from the vertex centroid to every triangle
    (divergence theorem), for library shapes, which are clean closed surfaces.
    """
    v = np.asarray(vertices, float)
    origin = v.mean(axis=0)
    tri = (v - origin)[np.asarray(faces)]  # (T, 3 corners, 3)
    # 6 x the signed volume of each tetrahedron (tetra_volumes / 6 would round differently and move the fits)
    six_v = np.einsum("ij,ij->i", tri[:, 0], cross(tri[:, 1], tri[:, 2]))
    volume = six_v.sum() / 6
    if abs(volume) < 1e-12 * np.ptp(v, axis=0).max() ** 3:
        raise InputError(f"shape of {len(faces)} triangles encloses no volume")
    corner_sum = tri.sum(axis=1)
    centre = six_v @ corner_sum / 24 / volume
    corners = tri.reshape(-1, 3)
    second = (np.repeat(six_v, 3)[:, None] * corners).T @ corners + (six_v[:, None] * corner_sum).T @ corner_sum
    return origin + centre, second / 120 / volume - np.outer(centre, centre), abs(volume)


def _principal(cov):
    """Variances (3,) descending and a proper rotation (3, 3) whose columns are the axes."""
    values, axes = np.linalg.eigh(cov)
    values, axes = values[::-1], axes[:, ::-1].copy()
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    return np.maximum(values, 1e-30), axes


def _axis_maps(var_shape, var_cell):
    """Signed permutations (k, 3, 3), det +1, from shape-axis to cell-axis coordinates: the choices PCA leaves open.

    ``m[j, order[j]] = ±1`` sends shape axis ``order[j]`` to cell axis ``j``. All four proper
    sign patterns of the identity order, plus orders that swap axes whose variances tie within
    :data:`AXIS_TIE` in the shape or in the cell (there PCA cannot tell the axes apart).
    """
    def tie(var, i, j):
        return max(var[i], var[j]) < AXIS_TIE * min(var[i], var[j])

    maps = []
    for order in permutations(range(3)):
        if all(o == j or tie(var_shape, j, o) or tie(var_cell, j, o) for j, o in enumerate(order)):
            for signs in product((1.0, -1.0), repeat=3):
                m = np.zeros((3, 3))
                m[np.arange(3), order] = signs
                if np.linalg.det(m) > 0:
                    maps.append(m)
    return np.array(maps)


def _samples(vertices, faces, count, rng):
    """(count, 3) float: area-weighted random points on the surface."""
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    area = triangle_areas(np.asarray(faces), vertices)
    pick = rng.choice(len(tri), count, p=area / area.sum())
    u, v = rng.random((2, count, 1))
    flip = u + v > 1  # fold the far half of the parallelogram back into the triangle
    u, v = np.where(flip, 1 - u, u), np.where(flip, 1 - v, v)
    t = tri[pick]
    return t[:, 0] + u * (t[:, 1] - t[:, 0]) + v * (t[:, 2] - t[:, 0])


def _limit(d, stretch):
    """Per-axis scales ``d`` (3,) pulled towards their geometric mean so that max/min <= ``stretch``."""
    g, r = np.cbrt(np.prod(d)), np.sqrt(stretch)
    return np.clip(d, g / r, g * r)


def _shape_model(vertices, faces, resolution: int = 40) -> dict:
    """What :func:`fit_shape` needs of a shape, whatever the cell: exact moments, principal axes, occupancy.

    ``grid`` and ``occupancy`` ((X, Y, Z) float, 1 inside) are in the shape's own coordinates.
    """
    v = np.asarray(vertices, float)
    centre, cov, volume = _exact_solid(v, faces)
    variances, axes = _principal(cov)
    grid = Grid.fitting(np.array([v.min(0), v.max(0)]), resolution)
    occupancy = voxelize(v, faces, grid)
    interior = grid.points(occupancy, _INTERIOR)
    return {"centre": centre, "volume": volume, "variances": variances, "axes": axes, "grid": grid,
            "occupancy": occupancy.astype(float), "interior": interior}


def _cell_model(vertices, faces, resolution: int = 40) -> dict:
    """What :func:`fit_shape` needs of a cell at one frame, whatever the shape: its voxel solid and moments."""
    points, voxel_volume = _solid(vertices, faces, resolution)
    variances, axes = _principal(np.cov(points.T, bias=True))
    return {"points": points, "volume": len(points) * voxel_volume, "centre": points.mean(axis=0),
            "variances": variances, "axes": axes}


def fit_shape(shape_vertices, shape_faces, cell_vertices, cell_faces, scaling: str = "axes",
              fill: float = DEFAULTS.fill,
              iterations: int = 8, n_samples: int = 400, resolution: int = 40, seed: int = 0,
              max_stretch: float = DEFAULTS.max_stretch, shape_model=None, cell_model=None,
              inside_body=None) -> np.ndarray:
    """Affine placement of a shape into a cell: PCA alignment, ICP, then a volumetric scale search.

    1. Centres and principal axes of the two solids are aligned and the shape scaled so its
       second moments match the cell's; of the axis choices PCA leaves open (:func:`_axis_maps`)
       the one with the best volumetric score is kept.
    2. ICP on surface samples, with correspondences both ways, refines rotation, translation
       and scales.
    3. The scales are searched (uniformly, then per axis) for the best score
       ``F_fill = (1 + fill²) C P / (fill² P + C)`` of coverage ``C`` (share of the cell inside
       the shape) and precision ``P`` (share of the shape inside the cell).

    Parameters
    ----------
    shape_vertices : (V, 3) float
    shape_faces : (T, 3) int
        A closed, consistently oriented mesh (a library shape).
    cell_vertices : (n, 3) float
        The cell at the reference frame.
    cell_faces : (m, 3) int
    scaling : {"axes", "uniform"}
        ``"axes"``: the shape is scaled along each of its principal axes, then rotated (an
        affine map); ``"uniform"``: a similarity.
    fill : float
        Weight of coverage against precision in the score; 1 is the Dice overlap (IoU order),
        larger values inflate the shape to cover more of its cell.
    iterations : int
        Most ICP iterations (it stops earlier once converged). 8: on the horse two thirds of the
        fits were still lowering the gap by 0.4-1 % per iteration at 10; bench/quality keeps every
        goal at 8 (at 6, horse/vegetable's coverage fell below its goal).
    n_samples : int
        Surface samples of each mesh for ICP (400: 0.6x the k-d tree work of 600, the same
        bench/quality rows to about 0.01, every goal kept).
    resolution : int
        Voxels along the longest side for the cell's solid and the shape's occupancy.
    seed : int
    max_stretch : float
        With ``"axes"``: the largest per-axis scale is at most this times the smallest, so a
        shape stays recognisable (an apple is not squashed into a disc).
    shape_model, cell_model : dict, optional
        :func:`_shape_model` of the shape and :func:`_cell_model` of the cell at ``resolution``,
        when the caller fits several shapes into one cell (or one shape into several cells).
    inside_body : callable, optional
        ``inside_body(points (P, 3)) -> (P,)`` occupancy (0..1) of the whole body the cell belongs
        to. Given, the score of steps 1 and 3 loses :data:`PROTRUSION_WEIGHT` times the share of
        the shape outside the body beyond :data:`PROTRUSION_TOLERANCE`: a shape may spill into the
        neighbouring cells, hardly out of the body.

    Returns
    -------
    (4, 4) float
        Homogeneous matrix: ``placed = shape_vertices @ M[:3, :3].T + M[:3, 3]``.
    """
    if scaling not in ("axes", "uniform"):
        raise InputError(f"scaling must be 'axes' or 'uniform', got {scaling!r}")
    rng = np.random.default_rng(seed)
    shape_vertices = np.asarray(shape_vertices, float)
    sm = shape_model or _shape_model(shape_vertices, shape_faces, resolution)
    cm = cell_model or _cell_model(cell_vertices, cell_faces, resolution)
    c_s, vol_s, var_s, axes_s, grid_s, occupancy_s = (sm[k] for k in ("centre", "volume", "variances", "axes",
                                                                      "grid", "occupancy"))
    cell_points, vol_c, c_c, var_c, axes_c = (cm[k] for k in ("points", "volume", "centre", "variances", "axes"))
    interior = (sm["interior"] - c_s) @ axes_s  # shape interior points in its principal frame
    weight = 1.0 + fill ** 2

    # The fit is x = rot @ (d * p) + t for p in the shape's principal frame around c_s.
    probes = cell_points[rng.permutation(len(cell_points))[:_PROBES]]

    def scores(rot, d, t):
        """(k,) float: the score of each placement ``rot`` (k, 3, 3) or (3, 3), ``d`` (k, 3), ``t`` (3,).

        Each placement's points are computed on their own, as for one placement, so that equal
        placements (a symmetric shape turned about an axis) score exactly equal and the first wins.
        """
        centred = probes - t
        if rot.ndim == 2:  # one rotation: turn the probes once
            turned = centred @ rot
            local = [c_s + (turned / e) @ axes_s.T for e in d]  # cell voxel centres in shape coordinates
        else:
            local = [c_s + ((centred @ r) / e) @ axes_s.T for r, e in zip(rot, d)]
        index = (np.concatenate(local) - grid_s.origin) / grid_s.pitch
        coverage = ndimage.map_coordinates(occupancy_s, index.T, order=1).reshape(len(d), -1).mean(axis=1)
        precision = coverage * vol_c / (vol_s * np.prod(d, axis=1))
        f = weight * coverage * precision / np.maximum(fill ** 2 * precision + coverage, 1e-30)
        if inside_body is not None:
            rots = np.broadcast_to(rot, (len(d), 3, 3))
            placed = np.concatenate([(interior * e) @ r.T + t for r, e in zip(rots, d)])
            outside = 1.0 - inside_body(placed).reshape(len(d), -1).mean(axis=1)
            f -= PROTRUSION_WEIGHT * np.maximum(outside - PROTRUSION_TOLERANCE, 0.0)
        return f

    maps = _axis_maps(var_s, var_c)
    order = np.abs(maps).argmax(axis=2)  # (k, 3): cell axis j takes shape axis order[:, j]
    if scaling == "axes":  # scale per shape axis
        d = np.array([_limit(np.sqrt(var_c / var_s[o])[np.argsort(o)], max_stretch) for o in order])
    else:
        d = np.full((len(maps), 3), np.cbrt(vol_c / vol_s))
    rots = axes_c @ maps
    best = int(np.argmax(scores(rots, d, c_c)))
    rot, d, t = rots[best], d[best], c_c

    p = (_samples(shape_vertices, shape_faces, n_samples, rng) - c_s) @ axes_s
    q = _samples(cell_vertices, cell_faces, n_samples, rng)
    tree_q = cKDTree(q)
    energy = np.inf
    for _ in range(iterations):
        moved = (p * d) @ rot.T + t
        # Correspondences both ways, so the shape can neither shrink onto part of the cell nor swell past it.
        gap_p, near_q = tree_q.query(moved)
        gap_q, near_p = cKDTree(moved).query(q)
        previous, energy = energy, (gap_p ** 2).mean() + (gap_q ** 2).mean()
        if energy > (1 - _CONVERGED) * previous:
            break
        src = np.concatenate([p, p[near_p]])
        dst = np.concatenate([q[near_q], q])
        if scaling == "axes":  # alternate: rotation for fixed scales, then scales for that rotation
            rot, t = kabsch(src * d, dst)
            local = (dst - t) @ rot
            d = _limit(np.maximum((local * src).sum(0) / np.maximum((src ** 2).sum(0), 1e-30), 1e-3 * d.max()),
                       max_stretch)
            t = (dst - (src * d) @ rot.T).mean(0)
        else:  # Umeyama similarity
            rot, t = kabsch(src, dst)
            local = (dst - dst.mean(0)) @ rot
            centred = src - src.mean(0)
            d = np.full(3, (local * centred).sum() / max((centred ** 2).sum(), 1e-30))
            t = dst.mean(0) - (src.mean(0) * d) @ rot.T

    # Scale search about the shape's centre (p = 0 sits at t): uniform, then each axis.
    d = d * _UNIFORM_STEPS[np.argmax(scores(rot, d * _UNIFORM_STEPS[:, None], t))]
    if scaling == "axes":
        for k in range(3):
            steps = np.ones((len(_AXIS_STEPS), 3))
            steps[:, k] = _AXIS_STEPS
            tried = np.array([_limit(d * f, max_stretch) for f in steps])
            d = tried[np.argmax(scores(rot, tried, t))]
    linear = rot @ np.diag(d) @ axes_s.T
    matrix = np.eye(4)
    matrix[:3, :3] = linear
    matrix[:3, 3] = t - linear @ c_s
    return matrix


def conform_shape(vertices, faces, cell_vertices, cell_faces, strength: float = DEFAULTS.conform,
                  seed: int = DEFAULTS.seed, inside_body=None) -> np.ndarray:
    """Bend a placed shape toward its cell's surface, keeping the shape's own detail.

    Beyond the paper, whose shapes keep their form up to an affine map: a library shape rarely
    fills a limb or a torso (a round fruit fills about two thirds of a cylinder), so the
    collage loses volume and sticks out. In each of :data:`_CONFORM_STEPS` steps, surface samples
    of shape and cell are paired both ways (each shape sample with its nearest cell sample, each
    cell sample with its nearest shape sample, as in ICP), and every shape vertex moves by a
    share of the mean pull of its :data:`_CONFORM_NEIGHBOURS` nearest pairs. The motion is
    smooth at the scale of those neighbours, so bumps, grooves and threads ride along: the
    shape's outline moves toward the cell, its detail stays. The moves are then smoothed over the
    shape's edges (:data:`_CONFORM_SMOOTHING` times half its own, half its neighbours' mean),
    which takes out the ripples of the random pairing. Where the shape sticks out of the body
    (``inside_body``), it closes the whole gap instead: a shape may keep its form inside the
    body, not beyond it (on pdance the two parts that stuck out went from 69 and 74 % inside
    to 85 and 82 %).

    Parameters
    ----------
    vertices : (V, 3) float
        The shape placed in the cell (scene units).
    faces : (F, 3) int
        The shape's triangles.
    cell_vertices : (n, 3) float
    cell_faces : (m, 3) int
        The cell at the same frame.
    strength : float
        Share of the gap to the cell closed over all steps, 0..1 (``Settings.conform``): 0 leaves
        the shape as it is, 1 wraps it onto the cell.
    seed : int
        Seeds the surface samples.
    inside_body : callable, optional
        ``inside_body(points (P, 3)) -> (P,)`` occupancy (0..1) of the body at that frame. Each
        vertex's share of the gap is ``strength + (1 - strength) * outside``, with ``outside`` its
        share outside the body smoothed over the shape's edges as the moves are (so no crease
        runs along the body's surface).

    Returns
    -------
    (V, 3) float
        The bent shape's vertices.
    """
    moved = np.asarray(vertices, float).copy()
    if strength <= 0:
        return moved
    rng = np.random.default_rng(seed)
    target = _samples(cell_vertices, cell_faces, _CONFORM_SAMPLES, rng)
    target_tree = cKDTree(target)
    neighbours = vertex_adjacency(np.asarray(faces), len(moved)).astype(float)
    mean_of_neighbours = sp.diags(1.0 / np.maximum(np.asarray(neighbours.sum(axis=1)).ravel(), 1.0)) @ neighbours
    share = np.full(len(moved), min(strength, 1.0))
    if inside_body is not None:  # outside the body, the whole gap
        outside = 1.0 - np.clip(inside_body(moved), 0.0, 1.0)
        for _ in range(_CONFORM_SMOOTHING):
            outside = 0.5 * (outside + mean_of_neighbours @ outside)
        share += (1.0 - share) * np.clip(outside, 0.0, 1.0)  # (the smoothing's rounding may pass 1)
    step = (1.0 - (1.0 - share) ** (1.0 / _CONFORM_STEPS))[:, None]
    for _ in range(_CONFORM_STEPS):
        source = _samples(moved, faces, _CONFORM_SAMPLES, rng)
        _, to_cell = target_tree.query(source)
        _, to_shape = cKDTree(source).query(target)
        where = np.concatenate([source, source[to_shape]])
        pull = np.concatenate([target[to_cell] - source, target - source[to_shape]])
        k = min(_CONFORM_NEIGHBOURS, len(where))
        _, near = cKDTree(where).query(moved, k)
        # (V, pairs): the mean over each vertex's k nearest pairs
        mean_of_near = sp.csr_matrix((np.full(near.size, 1.0 / k), near.ravel(), np.arange(0, near.size + 1, k)),
                                     shape=(len(moved), len(where)))
        move = mean_of_near @ pull
        for _ in range(_CONFORM_SMOOTHING):
            move = 0.5 * (move + mean_of_neighbours @ move)
        moved += step * move
    return moved


def place(shape, fit, cell, strength: float = DEFAULTS.conform, seed: int = DEFAULTS.seed, body=None) -> np.ndarray:
    """(V, 3) float: ``shape``'s vertices as ``fit`` places them in ``cell``: the affine fit, then :func:`conform_shape`.

    ``shape`` has ``vertices`` (V, 3) and ``faces``; ``cell`` has ``faces`` and ``positions``
    (N, n, 3); the cell is taken at ``fit.reference_frame``. ``body`` ((T, 3) int, (N, V, 3)
    float), optional, is the animated surface: where the shape sticks out of it, it is bent
    fully onto the cell (:func:`conform_shape`), and the vertices still outside are pressed onto
    the cell's surface (:func:`~.mvc.closest_points`; not at ``strength`` 0, which keeps the
    library shape as the paper does). The body is
    voxelised around the cell as the candidates' scoring grid is (:func:`_scoring_grid`: the cell
    and a quarter of its size around it), with at least :data:`_BODY_VOXELS` voxels across the
    cell's :func:`~.geometry.thickness` (a strap, a flap) up to :data:`_BODY_RESOLUTION`; beyond
    that grid a shape counts as outside. The shape of a sheet (a cell whose binding is "surface", a
    feather: :func:`~.cells.is_sheet`) is bent all the way onto it and pressed onto it whole, :data:`PRESS_INSET` beneath
    its surface, whatever ``strength``: nothing with volume fits in a sheet, and the shape's
    outline then covers the sheet's (on the chicken's 18 sheets, mean :attr:`~.collage.Part.iou`
    0.75; bent as other shapes are, 0.72).
    """
    placed = np.asarray(shape.vertices, float) @ fit.matrix[:3, :3].T + fit.matrix[:3, 3]
    t, inside = fit.reference_frame, None
    cell_vertices = np.asarray(cell.positions[t], float)
    thick = float(thickness(cell.faces, cell_vertices))
    if cell.binding == "surface":  # a sheet: bent all the way, then pressed; no form with volume fits in it
        moved = conform_shape(placed, shape.faces, cell_vertices, cell.faces, 1.0, seed)
        return closest_points(moved, cell_vertices, cell.faces, PRESS_INSET * thick)
    if body is not None:  # the body alone, on a grid fine enough to hold the cell's thickness
        longest = np.ptp(cell_vertices, axis=0).max()
        resolution = int(np.clip(np.ceil(_BODY_VOXELS * longest / max(thick, 1e-300)),
                                 _QUALITY_RESOLUTION, _BODY_RESOLUTION))
        grid = _scoring_grid(cell_vertices, resolution)
        inside = _occupancy_lookup(grid, voxelize(body[1][t], body[0], grid, union=True))
    moved = conform_shape(placed, shape.faces, cell_vertices, cell.faces, strength, seed, inside)
    if inside is not None and strength > 0:  # what the bending left outside the body is pressed onto the cell
        out = inside(moved) < 0.5
        if out.any():
            moved[out] = closest_points(moved[out], cell_vertices, cell.faces)
    return moved


def volume_iou(vertices_a, faces_a, vertices_b, faces_b, resolution: int = 64) -> float:
    """Volumetric intersection over union of two closed meshes, voxelised on one common grid.

    ``resolution`` voxels span the longest side of the union of the bounding boxes.
    """
    va, vb = np.asarray(vertices_a, float), np.asarray(vertices_b, float)
    both = np.concatenate([va, vb])
    grid = Grid.fitting(np.array([both.min(0), both.max(0)]), resolution)
    a, b = voxelize(va, faces_a, grid), voxelize(vb, faces_b, grid)
    union = np.count_nonzero(a | b)
    return np.count_nonzero(a & b) / union if union else 0.0


@dataclass
class Fit:
    """A library shape placed into one cell.

    Attributes
    ----------
    cell : int
        Patch label of the cell.
    shape : str
        Name of the shape.
    reference_frame : int
        t_m, the frame the shape was fitted at.
    matrix : (4, 4) float
        Affine placement of the shape's vertices at ``reference_frame`` (:func:`fit_shape`).
    distance : float
        d_glob, summed descriptor distance over the representative frames, radians.
    iou : float
        Volumetric IoU of the placed shape (:func:`place`) and the cell at ``reference_frame``.
    vertices : (V, 3) float or None
        The placed shape, as :func:`fit_cells` made it; None for a fit read back from a file or a
        scene (:func:`place` remakes it).
    """

    cell: int
    shape: str
    reference_frame: int
    matrix: np.ndarray
    distance: float
    iou: float
    vertices: np.ndarray = None


#: Weight of a candidate's protrusion out of the body (share of its volume) against its IoU with the cell.
PROTRUSION_WEIGHT = 0.5
#: Share of a shape that may lie outside the body before the fit's scale search counts it against the shape.
PROTRUSION_TOLERANCE = 0.15
#: Weight of a candidate's stretch (log of largest / smallest axis scale, over log ``Settings.max_stretch``).
STRETCH_WEIGHT = 0.05
_QUALITY_RESOLUTION = 16  # voxels along a cell's longest side when candidates are scored
_QUALITY_MARGIN = 0.25  # the scoring grid reaches this fraction of the cell's size beyond it
#: Depth beneath a sheet's surface of the shape pressed onto it (:func:`place`), a share of the sheet's
#: thickness: the shape lies in the sheet, not on its surface. With the shapes bent as other shapes are before
#: they were pressed, the chicken's 18 sheet parts had a mean Part.iou of 0.72 and 4 of its 45 parts stuck out
#: (bench/quality.py); at 0.15, 0.62 and 5. Pressing the parts of other shapes that stick out of the body
#: 0.05 deep, not onto the surface, lowered the coverage 0.015 on the horse and the lion.
PRESS_INSET = 0.05
_BODY_VOXELS = 4  # place() looks the body up on a grid with this many voxels across the cell's thickness
_BODY_RESOLUTION = 64  # ... but at most this many along the cell's longest side (as the scoring grid counts)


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


def _quality_score(iou, protrusion, stretch):
    """One number per candidate, larger is better (see :data:`PROTRUSION_WEIGHT`, :data:`STRETCH_WEIGHT`)."""
    return iou - PROTRUSION_WEIGHT * protrusion - STRETCH_WEIGHT * np.log(stretch) / np.log(DEFAULTS.max_stretch)


def assign_with_variety(scores, shape_of, locked=(), repetition: float = DEFAULTS.repetition, passes: int = 20):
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


def fit_cells(cells, shapes, r: int = DEFAULTS.representatives, seed: int = DEFAULTS.seed, assignments=None,
              cache_dir=None, scaling: str = "axes", fill: float = DEFAULTS.fill,
              max_stretch: float = DEFAULTS.max_stretch, iou_resolution: int = 32, body=None,
              candidates: int = DEFAULTS.candidates, repetition: float = DEFAULTS.repetition,
              conform: float = DEFAULTS.conform) -> list:
    """Match and fit a shape into every cell.

    The ``candidates`` best shapes of the descriptor ranking (:func:`match_cell`) are each fitted
    (:func:`fit_shape`) and scored by how well they actually fit over the cell's representative
    frames (:func:`fit_quality`: IoU with the cell, protrusion out of ``body``, stretch); the
    choice over all cells then weighs those scores against repetition
    (:func:`assign_with_variety`). Cells with a hand-picked shape keep it.

    Parameters
    ----------
    cells : list of cells.Cell
        Each with ``patch`` (int), ``faces`` (m, 3) and ``positions`` (N, n, 3).
    shapes : list of library.Shape
        Candidates (``name``, ``vertices``, ``faces``); their descriptors are cached.
    r, seed : int
        Representative frames per cell and the seed of every random choice.
    assignments : dict[int, str], optional
        Shape name chosen by hand per cell patch; those cells skip the ranking (their
        reference frame is still the representative frame closest to that shape).
    cache_dir : path, optional
        Descriptor cache (:func:`~animcollage.descriptor.cached_descriptor`).
    scaling : {"axes", "uniform"}
    fill, max_stretch : float
        See :func:`fit_shape`.
    iou_resolution : int
        Voxels along the longest side for :attr:`Fit.iou`.
    body : ((T, 3) int, (N, V, 3) float), optional
        The animated surface the cells come from: candidates that stick out of it score lower.
    candidates : int
        Descriptor candidates fitted per cell (1: the descriptor's choice, as in the paper).
    repetition : float
        Cost of reusing a shape (:func:`assign_with_variety`); 0 for none.
    conform : float
        How far the chosen shape is bent toward its cell (:func:`conform_shape`; fully where it
        sticks out of ``body``); the candidates are ranked as the library made them.

    Returns
    -------
    list of Fit
        One per cell, in the order of ``cells``.
    """
    if not shapes:
        raise InputError("no shapes to match against")
    names = [s.name for s in shapes]
    assignments = dict(assignments or {})
    patches = {c.patch for c in cells}
    for patch, name in assignments.items():
        if patch not in patches:
            raise InputError(f"assignment for cell {patch}: there is no such cell (cells: {sorted(patches)})")
        if name not in names:
            raise InputError(f"assignment for cell {patch}: no shape named {name!r} (shapes: {', '.join(names)})")
    models = {}

    def model(index):
        if index not in models:
            models[index] = _shape_model(shapes[index].vertices, shapes[index].faces)
        return models[index]

    def candidates_of(cell):
        """The fitted candidates of one cell and their scores; whether the cell is locked."""
        chosen = names.index(assignments[cell.patch]) if cell.patch in assignments else None
        pool = descriptors if chosen is None else descriptors[chosen:chosen + 1]
        try:
            frames = representative_frames(cell.positions, r, seed)
            ranking = match_cell(cell.faces, cell.positions, pool, frames=frames)
            if chosen is not None:
                ranking = [(chosen, ranking[0][1], ranking[0][2])]
            ranking = ranking[:max(int(candidates), 1)]
            if len(ranking) == 1 and body is None:
                frames = ()  # nothing to score
            # the body where the candidates are fitted (their reference frames), the cell at every frame
            grids = _quality_grids(cell.faces, cell.positions, frames, body, body_frames={t for _, _, t in ranking})
            cell_models, cell_options, cell_scores = {}, [], []
            for best, d_glob, t_m in ranking:
                if t_m not in cell_models:
                    cell_models[t_m] = _cell_model(cell.positions[t_m], cell.faces)
                shape = shapes[best]
                matrix = fit_shape(shape.vertices, shape.faces, cell.positions[t_m], cell.faces, scaling=scaling,
                                   fill=fill, seed=seed, max_stretch=max_stretch, shape_model=model(best),
                                   cell_model=cell_models[t_m], inside_body=_body_lookup(grids, t_m))
                cell_options.append((best, d_glob, t_m, matrix))
                if len(ranking) > 1:
                    cell_scores.append(_quality_score(*fit_quality(model(best), matrix, cell.faces, cell.positions,
                                                                   t_m, frames, body, grids=grids)))
                else:
                    cell_scores.append(0.0)
        except InputError as e:
            raise InputError(f"cell {cell.patch}: {e}") from None
        return cell_options, np.array(cell_scores), chosen is not None

    def placed(cell, pick):
        best, d_glob, t_m, matrix = pick
        fit = Fit(cell.patch, shapes[best].name, t_m, matrix, d_glob, 0.0)
        fit.vertices = place(shapes[best], fit, cell, conform, seed, body)
        fit.iou = volume_iou(fit.vertices, shapes[best].faces, cell.positions[t_m], cell.faces, iou_resolution)
        return fit

    with threadpool_limits(1, user_api="blas"):  # the matrices are tiny: BLAS threads only cost time
        # here, not in worker processes: the memory cache keeps them for the next fit
        descriptors = np.stack([cached_descriptor(s.vertices, s.faces, cache_dir) for s in shapes])
        results = map_cells(candidates_of, cells, cost=lambda cell: len(cell.faces))
        options = [o for o, _, _ in results]
        scores = [sc for _, sc, _ in results]
        shape_of = [[o[0] for o in opts] for opts in options]
        locked = {i for i, (_, _, lock) in enumerate(results) if lock}
        picks = assign_with_variety(scores, shape_of, locked, repetition)
        return map_cells(placed, cells, [o[p] for o, p in zip(options, picks)], cost=lambda cell, pick: len(cell.faces))
