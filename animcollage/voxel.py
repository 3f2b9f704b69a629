"""Solid voxelisation of triangle meshes on regular grids.

A voxel is *inside* when its centre is inside the surface. Inside-ness is decided by ray
crossings (parity, or a winding number for unions) along each of the three axes, and the
three answers are combined by majority vote, so a small hole or a stray non-manifold spot in
a real scan spoils at most one direction.
Everything is vectorised: triangles are expanded to the grid columns their projection
covers, crossings are counted with ``bincount`` and turned into occupancy by a cumulative
sum along the ray.
"""

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

# Column centres are shifted by this fraction of the pitch so that rays never run exactly
# through the edges or vertices of meshes built on round coordinates.
_JITTER = np.array([1.2345e-4, 2.3456e-4])


@dataclass(frozen=True)
class Grid:
    """A regular grid of voxel centres ``origin + index * pitch``.

    Attributes
    ----------
    origin : (3,) float
        Centre of voxel (0, 0, 0), scene units.
    pitch : float
        Voxel edge length, scene units.
    shape : (3,) int
        Voxels along x, y, z.
    """

    origin: np.ndarray
    pitch: float
    shape: tuple

    @classmethod
    def around(cls, bounds, pitch: float, pad: int = 2) -> "Grid":
        """The grid covering ``bounds`` (2, 3) [min, max] with ``pad`` empty voxels on every side.

        The bounds fall on voxel faces, not centres, so flat sides of a mesh never pass
        exactly through voxel centres.
        """
        lo, hi = np.asarray(bounds, float)
        shape = tuple(int(n) for n in np.maximum(np.ceil((hi - lo) / pitch - 1e-9), 1).astype(int) + 2 * pad)
        return cls(lo - (pad - 0.5) * pitch, float(pitch), shape)

    @classmethod
    def fitting(cls, bounds, resolution: int, pad: int = 2) -> "Grid":
        """The grid over ``bounds`` whose longest side has ``resolution`` voxels (plus padding)."""
        lo, hi = np.asarray(bounds, float)
        pitch = max(float((hi - lo).max()), 1e-12) / max(resolution, 1)
        return cls.around(bounds, pitch, pad)

    def centers(self) -> np.ndarray:
        """(X, Y, Z, 3) float: coordinates of every voxel centre."""
        axes = [self.origin[i] + self.pitch * np.arange(self.shape[i]) for i in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def points(self, mask: np.ndarray, most: int = None) -> np.ndarray:
        """(P, 3) float: centres of the voxels set in ``mask`` (X, Y, Z), in index order; with ``most``,
        at most that many, taken evenly through that order (deterministic)."""
        points = self.origin + self.pitch * np.argwhere(mask)
        if most is not None and len(points) > most:
            points = points[np.linspace(0, len(points) - 1, most).round().astype(int)]
        return points

    @property
    def voxel_volume(self) -> float:
        """Volume of one voxel, cubic scene units."""
        return self.pitch ** 3


def interpolate(values: np.ndarray, index: np.ndarray) -> np.ndarray:
    """(P,) float: ``values`` (X, Y, Z) interpolated trilinearly at ``index`` (P, 3) (voxel index units), 0 beyond.

    The same numbers as :func:`scipy.ndimage.map_coordinates` (order 1, mode "constant", cval 0: 0 at every
    point outside ``[0, n - 1]`` along some axis), which is asked only about the points within the grid:
    quicker where the grid (a shape's) holds a small share of the points asked about (below about half).
    """
    within = np.ones(len(index), bool)
    for axis, n in enumerate(values.shape):
        within &= (index[:, axis] >= 0) & (index[:, axis] <= n - 1)
    out = np.zeros(len(index))
    out[within] = ndimage.map_coordinates(values, index[within].T, order=1, cval=0.0)
    return out


def _along_rays(x, y, z, first, span, origin_z: float, pitch: float, shape, nonzero: bool) -> np.ndarray:
    """Occupancy from the crossings of rays along one axis: their parity, or (``nonzero``) their
    count signed by the triangles' facing (a winding number along the ray).

    ``x``, ``y`` (T, 3): the triangle corners' column coordinates (voxel units, jittered);
    ``first``, ``span`` (T, 2) int: the first column each triangle's box covers along x and y, and
    how many; ``z`` (T, 3): the corners along the ray, scene units, where ``origin_z`` is the first
    voxel centre's. ``shape`` (nx, ny, nz): columns and voxels along the ray.
    Returns (nz, nx, ny) bool: the ray axis first.
    """
    nx, ny, nz = shape
    count = span[:, 0] * span[:, 1]
    t = np.repeat(np.arange(len(x)), count)  # one entry per (triangle, column)
    r = np.arange(len(t)) - np.repeat(np.cumsum(count) - count, count)
    ix = first[t, 0] + r // span[t, 1]
    iy = first[t, 1] + r % span[t, 1]
    px, py = ix.astype(float), iy.astype(float)
    (ax, bx, cx), (ay, by, cy) = x[t].T, y[t].T

    def edge(ux, uy, vx, vy):  # 2D cross product of (v - u) and (p - u)
        return (vx - ux) * (py - uy) - (vy - uy) * (px - ux)

    w0, w1, w2 = edge(bx, by, cx, cy), edge(cx, cy, ax, ay), edge(ax, ay, bx, by)
    area = w0 + w1 + w2
    hit = (np.abs(area) > 1e-18) & (((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0)))
    t, ix, iy = t[hit], ix[hit], iy[hit]
    w = np.stack([w0[hit], w1[hit], w2[hit]], axis=1) / area[hit, None]
    k = np.clip(np.ceil((np.einsum("ij,ij->i", w, z[t]) - origin_z) / pitch), 0, nz).astype(np.int64)
    # the crossing toggles voxels k, k+1, … of its column: count it at k, sum along the ray
    flips = np.bincount((k * nx + ix) * ny + iy, weights=np.sign(area[hit]) if nonzero else None,
                        minlength=(nz + 1) * nx * ny).reshape(nz + 1, nx, ny)[:nz]
    if nonzero:
        return np.cumsum(flips, axis=0) != 0  # sums of ±1 are exact
    return (np.cumsum(flips.astype(np.uint8), axis=0, dtype=np.uint8) & 1).view(bool)  # parity survives the wrap


def ray_votes(vertices: np.ndarray, faces: np.ndarray, grid: Grid, nonzero: bool = False) -> np.ndarray:
    """(X, Y, Z) int8: how many of the three rays through each voxel centre, along x, y and z, find it inside.

    ``nonzero`` as ``union`` of :func:`voxelize`. Only the triangles whose box meets the grid's
    (one voxel beyond) along two axes can cross a ray, and along each axis only those whose box
    covers a column centre and does not lie wholly beyond the grid along the ray: the others cost
    little (a fine mesh on a coarse grid has many).
    """
    vertices, faces = np.asarray(vertices, float), np.asarray(faces)
    units = (vertices - grid.origin) / grid.pitch  # voxel index coordinates
    # Per vertex and axis, bit 1: before the grid's box, bit 2: beyond it (2 bits an axis, x lowest);
    # the bits all three corners share are the axes along which a triangle misses the box.
    side = (units < -1).astype(np.uint8) | (units > np.array(grid.shape)).astype(np.uint8) << 1
    code = side[:, 0] | side[:, 1] << 2 | side[:, 2] << 4
    missed = code[faces[:, 0]] & code[faces[:, 1]] & code[faces[:, 2]]
    meets = ((missed & 3) == 0).astype(np.int8) + ((missed & 12) == 0) + ((missed & 48) == 0) >= 2
    if not meets.all():
        faces = faces[meets]
    corners = units[faces]  # (T, 3 corners, 3)
    lo = np.minimum(np.minimum(corners[:, 0], corners[:, 1]), corners[:, 2])  # (T, 3): each triangle's box
    hi = np.maximum(np.maximum(corners[:, 0], corners[:, 1]), corners[:, 2])
    votes = np.zeros(grid.shape, np.int8)
    for axis in range(3):
        u, w = (axis + 1) % 3, (axis + 2) % 3  # the columns' axes
        shape = (grid.shape[u], grid.shape[w], grid.shape[axis])
        # the columns each box covers (min and max of the jittered corners: the jitter keeps their order)
        first = np.clip(np.ceil(lo[:, [u, w]] - _JITTER), 0, None).astype(np.int64)
        last = np.minimum(np.floor(hi[:, [u, w]] - _JITTER), [shape[0] - 1, shape[1] - 1]).astype(np.int64)
        span = np.maximum(last - first + 1, 0)
        # a triangle wholly beyond the grid along the ray flips no voxel of it
        live = np.flatnonzero((span[:, 0] * span[:, 1] > 0) & (lo[:, axis] < grid.shape[axis]))
        if len(live):
            near = corners[live]
            occ = _along_rays(near[:, :, u] - _JITTER[0], near[:, :, w] - _JITTER[1], vertices[faces[live], axis],
                              first[live], span[live], grid.origin[axis], grid.pitch, shape, nonzero)
            votes += np.moveaxis(occ, [0, 1, 2], [axis, u, w])
    return votes


def voxelize(vertices: np.ndarray, faces: np.ndarray, grid: Grid, union: bool = False) -> np.ndarray:
    """Solid occupancy of a triangle mesh on ``grid``.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (T, 3) int
    grid : Grid
    union : bool
        False: inside where rays cross the surface an odd number of times (any orientation, robust
        to stray flipped triangles). True: inside where the winding number is not zero, so that
        ``faces`` may hold several overlapping, consistently oriented closed meshes whose union
        is wanted.

    Returns
    -------
    (X, Y, Z) bool
        True where the voxel centre is inside (majority of the rays along x, y and z).
    """
    return ray_votes(vertices, faces, grid, union) >= 2


def voxelize_fine(vertices: np.ndarray, faces: np.ndarray, least: int, resolution: int = 16, finer: int = 3):
    """:func:`voxelize` a closed mesh on a grid of its own size, fine enough to hold it.

    ``resolution`` voxels along the mesh's longest side, doubled up to ``finer`` times while fewer
    than ``least`` voxel centres fall inside: a thin shape (a leaf pressed on a feather, 1/30 as
    thick as long) has none at 16 voxels. Returns the ``(grid, occupancy)`` of the last try.
    """
    v = np.asarray(vertices, float)
    bounds = np.array([v.min(0), v.max(0)])
    for level in range(finer + 1):
        grid = Grid.fitting(bounds, resolution * 2 ** level)
        inside = voxelize(v, faces, grid)
        if np.count_nonzero(inside) >= least:
            break
    return grid, inside
