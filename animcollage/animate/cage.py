"""Offset cages (paper Sect. 7): a small closed mesh around a cell, about ``radius`` away from it.

The cell is voxelised on a fine grid (its solid, plus every voxel its surface passes
through, so thin parts survive; disconnected pieces are joined by straight bridges), the
distance to it is taken by a Euclidean distance transform, and the level set at ``radius``
is meshed by marching cubes on a coarser grid whose pitch sets the cage's size. The
largest piece is kept, Taubin-smoothed, put back on the level set, and checked to hold the
cell (its voxels with a margin, its vertices exactly); where it does not, only the cage
vertices around the offending spots are lifted (by 1, 2, 4, ... fine voxels), so the rest of
the cage stays at ``radius`` and a larger radius gives a cage further out (a stiffer part);
only if that fails is the level raised by 1, 3, 7, ... fine voxels and the cage remade. The result is one closed, outward-oriented
2-manifold, small enough for Blender's MeshDeform to bind quickly.
"""

import numpy as np
import scipy.sparse as sp
from scipy import ndimage
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import ConvexHull, cKDTree
from skimage.measure import marching_cubes

from ..geometry import tetra_volumes
from ..mesh import face_components, vertex_adjacency
from ..voxel import Grid, voxelize
from .mvc import surface_following, winding_numbers

_TRIES = 8  # cage remakes allowed (coarser pitch or higher level) before giving up
_PUSHES = 4  # local lifts of a cage that cuts into its cell, before it is remade further out


def offset_cage(vertices, faces, radius: float, resolution: int, max_vertices: int, pitch: float = None,
                smoothing: int = 10, holds=None):
    """A closed cage around a closed mesh, offset outwards by ``radius``.

    Parameters
    ----------
    vertices : (V, 3) float
        The cell's vertices, scene units.
    faces : (T, 3) int
        Its triangles; closed and outward oriented (small holes and self-intersections are
        tolerated).
    radius : float
        Offset from the cell, scene units (> 0). Larger is stiffer: the shape inside then
        follows a smoother average of the cell's motion.
    resolution : int
        Fine voxels along the longest side of the cell's bounding box grown by ``radius``;
        sets the accuracy of the distance field (the offset is good to about one fine voxel).
    max_vertices : int
        Vertex budget for the cage (at least 20); the coarse pitch is chosen to stay within
        it, aiming at about 80 % of it.
    pitch : float, optional
        Coarse (cage) pitch as a fraction of the cell's longest side; overrides
        ``max_vertices``. Features smaller than about a pitch are rounded over.
    smoothing : int
        Taubin smoothing iterations (0 for the raw marching-cubes surface).
    holds : ((n, 3) float, (t, 3) int), optional
        Another closed, outward-oriented mesh the cage must hold too (a shape bulging out of its
        cell): the offset is taken from the union of both solids, and its vertices are held exactly
        as the cell's are (MeshDeform leaves a vertex outside its cage still).

    Returns
    -------
    cage_vertices : (m, 3) float
        Scene units.
    cage_faces : (c, 3) int64
        Outward-oriented triangles of one closed 2-manifold surface holding the cell. Where
        the pitch exceeds about the radius (small radius, tight budget), the coarse cage would
        cut into the cell at sharp features: there only, it is lifted further off; elsewhere it
        stays at ``radius`` (from the cell, or from ``holds`` where that bulges out).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
        raise ValueError(f"need vertices (V,3) and faces (T,3); got {v.shape}, {f.shape}")
    if not radius > 0:
        raise ValueError(f"offset radius must be positive, got {radius}")
    if pitch is None and max_vertices < 20 or pitch is not None and not 0 < pitch <= 1:
        raise ValueError(f"need max_vertices >= 20 or 0 < pitch <= 1, got {max_vertices}, {pitch}")
    if holds is not None:
        v, f = np.concatenate([v, holds[0]]), np.concatenate([f, np.asarray(holds[1], np.int64) + len(v)])
    lo, hi = v.min(axis=0), v.max(axis=0)
    size = max(float((hi - lo).max()), 1e-12)
    h = (size + 2 * radius) / resolution
    samples = _surface_samples(v, f, h)
    reach = radius + 3 * h
    grid, occupied, distance = _distance_field(v, f, samples, h, reach)
    if pitch is not None:
        coarse = pitch * size
    else:  # marching cubes makes about one vertex per voxel face crossing the level set
        crossings = sum(np.count_nonzero(np.diff(distance < radius, axis=a)) for a in range(3))
        coarse = h * np.sqrt(crossings / (0.8 * max_vertices))
    coarse = max(coarse, h)
    signed = False  # whether ``distance`` is negative inside yet
    for attempt in range(_TRIES):
        level = radius + h * (2 ** attempt - 1)  # 0, 1, 3, 7, ... fine voxels further out
        for _ in range(_TRIES):  # coarser until within the budget
            if level + 2 * h > reach:  # the level set must lie inside the grid
                reach = level + 3 * h
                grid, occupied, distance = _distance_field(v, f, samples, h, reach)
                signed = False
            if not signed and coarse > level - 2 * h:  # cubes then reach into the cell
                box, _ = _box(grid, occupied, margin=1)  # the margin is empty: depths inside the box are exact
                distance[box] = np.where(occupied[box], (1 - ndimage.distance_transform_edt(occupied[box])) * h,
                                         distance[box])
                signed = True
            cv, cf = _march(distance, grid, coarse, level)
            if pitch is not None or len(cv) <= max_vertices:
                break
            coarse *= np.sqrt(len(cv) / (0.8 * max_vertices))
        else:
            raise RuntimeError(f"offset cage stays above {max_vertices} vertices (pitch {coarse})")
        smooth = _taubin(cv, cf, smoothing)
        lift = np.zeros(len(smooth))  # extra level per vertex, where the coarse cage cuts into the cell
        for push in range(_PUSHES):
            cv = _project(smooth, distance, grid, level + lift, coarse)
            # the solid's voxels with a margin, and its vertices exactly (sharp corners fall between voxel centres;
            # MeshDeform leaves a vertex outside its cage still)
            outside = distance <= 0.5 * radius
            box, near = _box(grid, outside)
            held = voxelize(cv, cf, near)
            outside[box] &= ~held
            # a vertex whose voxel and its 26 neighbours are held is inside (the cage has no dents smaller
            # than its pitch, >= a fine voxel); the others are checked exactly
            unsure = ~ndimage.binary_erosion(held, np.ones((3, 3, 3), bool))[tuple(_voxel_of(near, v).T)]
            loose = np.zeros(len(v), bool)
            loose[unsure] = winding_numbers(cv, cf, v[unsure]) <= 0.5
            if not outside.any() and not loose.any():
                return cv, cf
            bad = np.concatenate([grid.points(outside), v[loose]])
            # lift only the cage around the offending spots, by 1, 2, 4, ... fine voxels: the rest stays at the radius
            hit = np.unique(np.concatenate(cKDTree(cv).query_ball_point(bad, 1.5 * coarse)).astype(np.int64))
            lift[hit] += h * 2 ** push
    raise RuntimeError(f"no offset cage holding the cell after {_TRIES} tries (radius {radius}, pitch {coarse})")


def hull_cage(positions, reference_frame: int):
    """A coarser cage: the convex hull of a cage at its reference frame, its vertices moving as the cage's do.

    ``positions`` (N, k, 3) float is the cage at every frame. Returns ``faces`` (h, 3) int, outward,
    indexing ``vertices`` (m,) int, the cage vertices on the hull: the coarse cage is
    ``positions[:, vertices]``. It holds all the cage held, with fewer vertices and no dents.
    """
    rest = np.asarray(positions[reference_frame], float)
    hull = ConvexHull(rest)
    faces = hull.simplices.copy()
    normal = np.cross(rest[faces[:, 1]] - rest[faces[:, 0]], rest[faces[:, 2]] - rest[faces[:, 0]])
    inward = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    faces[inward] = faces[inward][:, ::-1]
    vertices, faces = np.unique(faces, return_inverse=True)
    return faces.reshape(-1, 3), vertices


def remeshed_cell(faces, positions, reference_frame: int, resolution: int = 64):
    """A clean closed 2-manifold just around a cell (an offset cage one fine voxel out), following it.

    For binding to a cell whose own surface a binder refuses (slivers, repeated vertices, edges of
    three triangles). ``faces`` (m, 3) int and ``positions`` (N, n, 3) float are the cell; the surface
    is :func:`offset_cage` at ``reference_frame`` with a radius of one voxel of ``resolution`` along
    the cell's longest side, moved through the frames by :func:`~.animate.mvc.surface_following`.

    Returns
    -------
    faces : (c, 3) int64
    positions : (N, k, 3) float
    """
    rest = np.asarray(positions[reference_frame], float)
    size = float(np.ptp(rest, axis=0).max())
    vertices, cage_faces = offset_cage(rest, faces, size / resolution, resolution=resolution,
                                       max_vertices=max(20, len(rest)))
    return cage_faces, surface_following(vertices, rest, faces, np.asarray(positions, float))


def _surface_samples(v, f, spacing):
    """(S, 3) points on every triangle, no further than ``spacing`` apart along its edges."""
    tri = v[f]
    longest = np.linalg.norm(tri - tri[:, [1, 2, 0]], axis=2).max(axis=1)
    n = np.maximum(np.ceil(longest / spacing), 1).astype(np.int64)  # lattice steps per edge
    count = (n + 1) * (n + 2) // 2
    t = np.repeat(np.arange(len(f)), count)
    r = np.arange(len(t)) - np.repeat(np.cumsum(count) - count, count)  # lattice point within its triangle
    i = np.floor((np.sqrt(8 * r + 1) - 1) / 2).astype(np.int64)  # row: r = i (i + 1) / 2 + j, 0 <= j <= i
    i -= i * (i + 1) // 2 > r
    i += (i + 1) * (i + 2) // 2 <= r
    j = r - i * (i + 1) // 2
    a, b = (i / n[t])[:, None], (j / n[t])[:, None]
    return tri[t, 0] * (1 - a) + tri[t, 1] * (a - b) + tri[t, 2] * b


def _box(grid, mask, margin: int = 0):
    """The bounding box of ``mask`` (X, Y, Z) bool grown by ``margin`` voxels: (slices, its Grid)."""
    lo, hi = [], []
    for axis in range(3):
        hit = np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis)))
        lo.append(max(hit[0] - margin, 0))
        hi.append(min(hit[-1] + 1 + margin, mask.shape[axis]))
    return tuple(map(slice, lo, hi)), Grid(grid.origin + grid.pitch * np.array(lo), grid.pitch,
                                           tuple(int(b - a) for a, b in zip(lo, hi)))


def _voxel_of(grid, points):
    """(S, 3) int: index of the voxel holding each point (clipped to the grid)."""
    idx = np.rint((points - grid.origin) / grid.pitch).astype(np.int64)
    return np.clip(idx, 0, np.array(grid.shape) - 1)


def _bridge(occupied):
    """``occupied`` with its 26-connected pieces joined by one-voxel bridges along a minimum spanning tree."""
    labels, n = ndimage.label(occupied, structure=np.ones((3, 3, 3)))
    if n <= 1:
        return occupied
    index = np.arange(1, n + 1)
    gap = np.zeros((n, n))
    ends = {}
    for c in range(n):  # distance from piece c to every other piece, and the closest voxel pair
        d, nearest = ndimage.distance_transform_edt(labels != c + 1, return_indices=True)
        gap[c] = ndimage.minimum(d, labels, index)
        for c2, pos in enumerate(ndimage.minimum_position(d, labels, index)):
            ends[c, c2] = (nearest[(slice(None),) + pos], np.array(pos))
    out = occupied.copy()
    tree = minimum_spanning_tree(np.triu(gap, 1)).tocoo()  # gaps are >= 2 voxels, never 0
    for c, c2 in zip(tree.row, tree.col):
        a, b = ends[c, c2]
        steps = np.linspace(0, 1, 2 * int(np.ceil(np.linalg.norm(b - a))) + 2)[:, None]
        out[tuple(np.rint(a + steps * (b - a)).astype(np.int64).T)] = True
    return out


def _distance_field(v, f, samples, h, reach):
    """Fine grid of pitch ``h`` reaching ``reach`` beyond the cell, its occupancy, the distance outside.

    Returns (grid, (X, Y, Z) bool, (X, Y, Z) float): the occupied voxels (the solid and the
    voxels holding ``samples``, pieces bridged) and the distance in scene units to their
    centres, 0 on them; within about one voxel of the distance to the cell.
    """
    pad = int(np.ceil(reach / h)) + 1
    grid = Grid.around((v.min(axis=0), v.max(axis=0)), h, pad)
    occupied = voxelize(v, f, grid, union=True)
    occupied[tuple(_voxel_of(grid, samples).T)] = True
    occupied = _bridge(occupied)
    return grid, occupied, ndimage.distance_transform_edt(~occupied) * h


def _march(distance, grid, coarse, level):
    """Marching cubes of ``distance`` == ``level`` resampled at pitch ``coarse``; the largest piece, outward."""
    nodes = [np.arange(0, (grid.shape[a] - 1) * grid.pitch + coarse, coarse) / grid.pitch for a in range(3)]
    at = np.stack(np.meshgrid(*nodes, indexing="ij"))
    inner = np.clip(at, 0, (np.array(grid.shape) - 1)[:, None, None, None])
    # beyond the fine grid, extend the field by the distance to it (an upper bound, close enough there)
    field = ndimage.map_coordinates(distance, inner, order=1) + np.linalg.norm(at - inner, axis=0) * grid.pitch
    if field.min() >= level:
        raise ValueError(f"cage pitch {coarse:.3g} is too coarse to see the cell")
    field = np.pad(field, 1, constant_values=level + coarse)  # closes the surface at the border
    cv, cf, _, _ = marching_cubes(field, level, spacing=(coarse,) * 3, allow_degenerate=False)
    cv = cv.astype(float) + grid.origin - coarse
    cf = cf.astype(np.int64)
    piece = face_components(cf)
    volume = np.bincount(piece, tetra_volumes(cf, cv))
    keep = np.abs(volume).argmax()
    cf = cf[piece == keep]
    if volume[keep] < 0:
        cf = cf[:, ::-1]
    used, cf = np.unique(cf, return_inverse=True)
    return cv[used], cf.reshape(-1, 3)


def _taubin(v, f, iterations, lam=0.5, mu=-0.53):
    """Taubin (lambda|mu) smoothing with the uniform Laplacian: removes voxel ripples, barely shrinks."""
    adj = vertex_adjacency(f, len(v)).astype(float)
    step = sp.diags(1 / np.asarray(adj.sum(axis=1)).ravel()) @ adj  # neighbour average
    for _ in range(iterations):
        v = v + lam * (step @ v - v)
        v = v + mu * (step @ v - v)
    return v


def _project(cv, distance, grid, level, coarse, steps=3):
    """Move vertices onto ``distance`` == ``level`` along the field's gradient (steps capped at coarse / 4)."""
    grad = np.gradient(distance, grid.pitch)
    for _ in range(steps):
        at = ((cv - grid.origin) / grid.pitch).T
        phi = ndimage.map_coordinates(distance, at, order=1, mode="nearest")
        g = np.stack([ndimage.map_coordinates(d, at, order=1, mode="nearest") for d in grad], axis=1)
        step = ((level - phi) / np.maximum(np.einsum("ij,ij->i", g, g), 0.25))[:, None] * g
        length = np.linalg.norm(step, axis=1, keepdims=True)
        cv = cv + step * np.minimum(1, 0.25 * coarse / np.maximum(length, 1e-300))
    return cv
