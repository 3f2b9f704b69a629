"""Spatio-temporal matching of library shapes to animation cells and their fit (paper Sect. 6.2).

For every cell, :func:`representative_frames` picks ``r`` frames that span its range of
deformation; the library shape with the smallest summed descriptor distance over those frames
is chosen (:func:`match_cell`), and the representative frame it resembles most becomes the
reference frame ``t_m``. :func:`fit_shape` places the shape into the cell at ``t_m``: PCA
alignment, ICP, then a volumetric scale search.

Scaling: by default the shape is scaled along each of its principal axes (an affine map,
``scaling="axes"``), not uniformly. The collage wants its parts to fill their cells, which a
similarity does poorly for a round shape in a long cell; on the horse (k=35, ``bench/fit.py``)
per-axis scaling gives a higher IoU with the cell and a higher coverage of the horse at the
same precision. The scale search weighs coverage against precision with ``fill``
(``Settings.fill``, chosen on that benchmark so that coverage >= 0.85 and precision >= 0.75).
"""

from dataclasses import dataclass
from itertools import permutations, product

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform
from threadpoolctl import threadpool_limits

from .descriptor import BANDWIDTH, N_SPHERES, RESOLUTION, cached_descriptor, descriptor_distances, shape_descriptor
from .errors import InputError
from .geometry import cross, kabsch, triangle_areas
from .settings import DEFAULTS
from .voxel import Grid, voxelize

#: Principal axes whose variances differ by less than this factor may be swapped by the fit.
AXIS_TIE = 1.3
_CONVERGED = 1e-3  # ICP stops when an iteration lowers the squared gap by less than this fraction
_PROBES = 2048  # random cell voxel centres that measure the overlap of shape and cell
_UNIFORM_STEPS = np.linspace(0.8, 1.6, 9)  # factors tried on all scales at once
_AXIS_STEPS = np.array([0.95, 1.0, 1.05])  # then on each principal axis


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
               n_spheres: int = N_SPHERES, bandwidth: int = BANDWIDTH, resolution: int = RESOLUTION):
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

    Returns
    -------
    list of (shape_index, d_glob, t_m)
        Best first. ``d_glob`` is the sum of the distances (radians) over the frames; ``t_m``
        the representative frame whose pose matches that shape best.
    """
    frames = representative_frames(cell_positions, r, seed)
    dist = np.stack([descriptor_distances(shape_descriptor(cell_positions[t], cell_faces, n_spheres, bandwidth,
                                                           resolution), shape_descriptors) for t in frames])
    d_glob = dist.sum(axis=0)
    t_m = frames[dist.argmin(axis=0)]
    return [(int(s), float(d_glob[s]), int(t_m[s])) for s in np.argsort(d_glob, kind="stable")]


def _solid(vertices, faces, resolution):
    """The voxelised solid of a cell: occupied voxel centres (P, 3), one voxel's volume, scene units.

    Voxels rather than exact moments: a cell closed by fans can self-intersect in a bent pose
    (where exact moments count overlaps twice); the voxeliser's majority vote copes.
    """
    vertices = np.asarray(vertices, float)
    grid = Grid.fitting(np.array([vertices.min(0), vertices.max(0)]), resolution)
    points = grid.origin + grid.pitch * np.argwhere(voxelize(vertices, faces, grid))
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


def fit_shape(shape_vertices, shape_faces, cell_vertices, cell_faces, scaling: str = "axes",
              fill: float = DEFAULTS.fill, iterations: int = 10, n_samples: int = 600, resolution: int = 40,
              seed: int = 0, max_stretch: float = DEFAULTS.max_stretch) -> np.ndarray:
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
        Most ICP iterations (it stops earlier once converged).
    n_samples : int
        Surface samples of each mesh for ICP.
    resolution : int
        Voxels along the longest side for the cell's solid and the shape's occupancy.
    seed : int
    max_stretch : float
        With ``"axes"``: the largest per-axis scale is at most this times the smallest, so a
        shape stays recognisable (an apple is not squashed into a disc).

    Returns
    -------
    (4, 4) float
        Homogeneous matrix: ``placed = shape_vertices @ M[:3, :3].T + M[:3, 3]``.
    """
    if scaling not in ("axes", "uniform"):
        raise InputError(f"scaling must be 'axes' or 'uniform', got {scaling!r}")
    rng = np.random.default_rng(seed)
    shape_vertices = np.asarray(shape_vertices, float)
    c_s, cov_s, vol_s = _exact_solid(shape_vertices, shape_faces)
    cell_points, voxel_volume = _solid(cell_vertices, cell_faces, resolution)
    vol_c = len(cell_points) * voxel_volume
    var_s, axes_s = _principal(cov_s)
    c_c = cell_points.mean(axis=0)
    var_c, axes_c = _principal(np.cov(cell_points.T, bias=True))
    grid_s = Grid.fitting(np.array([shape_vertices.min(0), shape_vertices.max(0)]), resolution)
    occupancy_s = voxelize(shape_vertices, shape_faces, grid_s).astype(float)
    weight = 1.0 + fill ** 2

    # The fit is x = rot @ (d * p) + t for p in the shape's principal frame around c_s.
    probes = cell_points[rng.permutation(len(cell_points))[:_PROBES]]

    def score(rot, d, t):
        local = c_s + (((probes - t) @ rot) / d) @ axes_s.T  # cell voxel centres in shape coordinates
        coverage = ndimage.map_coordinates(occupancy_s, ((local - grid_s.origin) / grid_s.pitch).T, order=1).mean()
        precision = coverage * vol_c / (vol_s * np.prod(d))
        return weight * coverage * precision / max(fill ** 2 * precision + coverage, 1e-30)

    candidates = []
    for m in _axis_maps(var_s, var_c):
        order = np.abs(m).argmax(axis=1)  # cell axis j takes shape axis order[j]
        if scaling == "axes":
            d = _limit(np.sqrt(var_c / var_s[order])[np.argsort(order)], max_stretch)  # scale per shape axis
        else:
            d = np.full(3, np.cbrt(vol_c / vol_s))
        rot = axes_c @ m
        candidates.append((score(rot, d, c_c), rot, d))
    _, rot, d = max(candidates, key=lambda c: c[0])
    t = c_c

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
    d = d * max(_UNIFORM_STEPS, key=lambda f: score(rot, d * f, t))
    if scaling == "axes":
        for k in range(3):
            steps = np.ones((len(_AXIS_STEPS), 3))
            steps[:, k] = _AXIS_STEPS
            d = max((_limit(d * f, max_stretch) for f in steps), key=lambda e: score(rot, e, t))
    linear = rot @ np.diag(d) @ axes_s.T
    matrix = np.eye(4)
    matrix[:3, :3] = linear
    matrix[:3, 3] = t - linear @ c_s
    return matrix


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
        Volumetric IoU of the placed shape and the cell at ``reference_frame``.
    """

    cell: int
    shape: str
    reference_frame: int
    matrix: np.ndarray
    distance: float
    iou: float


def fit_cells(cells, shapes, r: int = DEFAULTS.representatives, seed: int = DEFAULTS.seed, assignments=None,
              cache_dir=None, scaling: str = "axes", fill: float = DEFAULTS.fill,
              max_stretch: float = DEFAULTS.max_stretch, iou_resolution: int = 32) -> list:
    """Match and fit a shape into every cell.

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
    fits = []
    with threadpool_limits(1, user_api="blas"):  # the matrices are tiny: BLAS threads only cost time
        descriptors = np.stack([cached_descriptor(s.vertices, s.faces, cache_dir) for s in shapes])
        for cell in cells:
            chosen = names.index(assignments[cell.patch]) if cell.patch in assignments else None
            pool = descriptors if chosen is None else descriptors[chosen:chosen + 1]
            try:
                best, d_glob, t_m = match_cell(cell.faces, cell.positions, pool, r=r, seed=seed)[0]
                shape = shapes[best if chosen is None else chosen]
                matrix = fit_shape(shape.vertices, shape.faces, cell.positions[t_m], cell.faces, scaling=scaling,
                                   fill=fill, seed=seed, max_stretch=max_stretch)
            except InputError as e:
                raise InputError(f"cell {cell.patch}: {e}") from None
            placed = shape.vertices @ matrix[:3, :3].T + matrix[:3, 3]
            iou = volume_iou(placed, shape.faces, cell.positions[t_m], cell.faces, iou_resolution)
            fits.append(Fit(cell.patch, shape.name, t_m, matrix, d_glob, iou))
    return fits
