"""Registration of a shape in a cell (paper Sect. 6.2): principal axes, ICP, then a volumetric scale search.

Scaling: by default the shape is scaled along each of its principal axes (an affine map,
``scaling="axes"``), not uniformly: the collage wants its parts to fill their cells, which a
similarity does poorly for a round shape in a long cell. The scale search weighs coverage
against precision with ``fill`` (``Settings.fill``).
"""

from itertools import permutations, product

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from ..errors import InputError
from ..geometry import cross, kabsch, triangle_areas
from ..settings import DEFAULTS, Settings
from ..voxel import Grid, voxelize, voxelize_fine

#: Principal axes whose variances differ by less than this factor may be swapped by the fit.
AXIS_TIE = 1.3
_CONVERGED = 1e-3  # ICP stops when an iteration lowers the squared gap by less than this fraction
_PROBES = 2048  # random cell voxel centres that measure the overlap of shape and cell
_INTERIOR = 256  # points inside a shape that measure its protrusion out of the body
_UNIFORM_STEPS = np.linspace(0.8, 1.6, 9)  # factors tried on all scales at once
_AXIS_STEPS = np.array([0.95, 1.0, 1.05])  # then on each principal axis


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


def fit_shape(shape_vertices, shape_faces, cell_vertices, cell_faces, settings: Settings = DEFAULTS,
              scaling: str = "axes", resolution: int = 40, shape_model=None, cell_model=None,
              inside_body=None) -> np.ndarray:
    """Affine placement of a shape into a cell: PCA alignment, ICP, then a volumetric scale search.

    1. Centres and principal axes of the two solids are aligned and the shape scaled so its
       second moments match the cell's; of the axis choices PCA leaves open (:func:`_axis_maps`)
       the one with the best volumetric score is kept.
    2. ICP on surface samples, with correspondences both ways, refines rotation, translation
       and scales.
    3. The scales are searched (uniformly, then per axis) for the best score
       ``F_fill = (1 + fill²) C P / (fill² P + C)`` of coverage ``C`` (share of the cell inside
       the shape) and precision ``P`` (share of the shape inside the cell; with the body,
       ``spill`` of it is the share inside the body instead, so the shape grows until it fills
       its cell, reaching into the neighbouring cells rather than out of the body).

    Parameters
    ----------
    shape_vertices : (V, 3) float
    shape_faces : (T, 3) int
        A closed, consistently oriented mesh (a library shape).
    cell_vertices : (n, 3) float
        The cell at the reference frame.
    cell_faces : (m, 3) int
    settings : Settings
        ``fill`` (weight of coverage against precision in the score; 1 is the Dice overlap, larger
        values inflate the shape to cover more of its cell), ``icp_iterations`` (most ICP iterations; it
        stops earlier once converged), ``icp_samples`` (surface samples of each mesh for ICP),
        ``max_stretch`` (with ``"axes"``: the largest per-axis scale is at most this times the smallest,
        so a shape stays recognisable), ``spill``, ``protrusion_weight`` and ``protrusion_tolerance`` (with
        ``inside_body``), ``seed``.
    scaling : {"axes", "uniform"}
        ``"axes"``: the shape is scaled along each of its principal axes, then rotated (an
        affine map); ``"uniform"``: a similarity.
    resolution : int
        Voxels along the longest side for the cell's solid and the shape's occupancy.
    shape_model, cell_model : dict, optional
        :func:`_shape_model` of the shape and :func:`_cell_model` of the cell at ``resolution``,
        when the caller fits several shapes into one cell (or one shape into several cells).
    inside_body : callable, optional
        ``inside_body(points (P, 3)) -> (P,)`` occupancy (0..1) of the whole body the cell belongs
        to. Given, precision counts the body (``spill``), and the score of steps 1 and 3 loses
        ``protrusion_weight`` times the share of the shape outside the body beyond
        ``protrusion_tolerance``: a shape may spill into the neighbouring cells, hardly out of the body.

    Returns
    -------
    (4, 4) float
        Homogeneous matrix: ``placed = shape_vertices @ M[:3, :3].T + M[:3, 3]``.
    """
    if scaling not in ("axes", "uniform"):
        raise InputError(f"scaling must be 'axes' or 'uniform', got {scaling!r}")
    fill, max_stretch = settings.fill, settings.max_stretch
    rng = np.random.default_rng(settings.seed)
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
        outside = 0.0
        if inside_body is not None:
            rots = np.broadcast_to(rot, (len(d), 3, 3))
            placed = np.concatenate([(interior * e) @ r.T + t for r, e in zip(rots, d)])
            outside = 1.0 - inside_body(placed).reshape(len(d), -1).mean(axis=1)
            precision = (1 - settings.spill) * precision + settings.spill * (1.0 - outside)
        f = weight * coverage * precision / np.maximum(fill ** 2 * precision + coverage, 1e-30)
        return f - settings.protrusion_weight * np.maximum(outside - settings.protrusion_tolerance, 0.0)

    maps = _axis_maps(var_s, var_c)
    order = np.abs(maps).argmax(axis=2)  # (k, 3): cell axis j takes shape axis order[:, j]
    if scaling == "axes":  # scale per shape axis
        d = np.array([_limit(np.sqrt(var_c / var_s[o])[np.argsort(o)], max_stretch) for o in order])
    else:
        d = np.full((len(maps), 3), np.cbrt(vol_c / vol_s))
    rots = axes_c @ maps
    best = int(np.argmax(scores(rots, d, c_c)))
    rot, d, t = rots[best], d[best], c_c

    p = (_samples(shape_vertices, shape_faces, settings.icp_samples, rng) - c_s) @ axes_s
    q = _samples(cell_vertices, cell_faces, settings.icp_samples, rng)
    tree_q = cKDTree(q)
    energy = np.inf
    for _ in range(settings.icp_iterations):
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
