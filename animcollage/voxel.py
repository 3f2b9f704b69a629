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


def _along_rays(tri: np.ndarray, origin: np.ndarray, pitch: float, shape, nonzero: bool) -> np.ndarray:
    """Occupancy from the crossings of rays along the last axis: their parity, or (``nonzero``)
    their count signed by the triangles' facing (a winding number along the ray).

    ``tri`` (T, 3, 3): triangle corners with the ray axis last; returns (X, Y, Z) bool.
    """
    nx, ny, nz = shape
    xy = (tri[:, :, :2] - origin[:2]) / pitch - _JITTER  # column coordinates, jittered
    lo = np.clip(np.ceil(xy.min(axis=1)), 0, None).astype(np.int64)
    hi = np.minimum(np.floor(xy.max(axis=1)), [nx - 1, ny - 1]).astype(np.int64)
    span = np.maximum(hi - lo + 1, 0)
    count = span[:, 0] * span[:, 1]
    t = np.repeat(np.arange(len(tri)), count)
    if len(t) == 0:
        return np.zeros(shape, bool)
    r = np.arange(len(t)) - np.repeat(np.cumsum(count) - count, count)
    ix = lo[t, 0] + r // span[t, 1]
    iy = lo[t, 1] + r % span[t, 1]
    p = np.stack([ix, iy], axis=1).astype(float)
    a, b, c = xy[t, 0], xy[t, 1], xy[t, 2]

    def edge(u, v):  # 2D cross product of (v - u) and (p - u)
        return (v[:, 0] - u[:, 0]) * (p[:, 1] - u[:, 1]) - (v[:, 1] - u[:, 1]) * (p[:, 0] - u[:, 0])

    w0, w1, w2 = edge(b, c), edge(c, a), edge(a, b)
    area = w0 + w1 + w2
    hit = (np.abs(area) > 1e-18) & (((w0 >= 0) & (w1 >= 0) & (w2 >= 0)) | ((w0 <= 0) & (w1 <= 0) & (w2 <= 0)))
    t, ix, iy = t[hit], ix[hit], iy[hit]
    w = np.stack([w0[hit], w1[hit], w2[hit]], axis=1) / area[hit, None]
    z = (np.einsum("ij,ij->i", w, tri[t, :, 2]) - origin[2]) / pitch
    k = np.clip(np.ceil(z), 0, nz).astype(np.int64)  # the crossing toggles voxels k, k+1, …
    flips = np.bincount((ix * ny + iy) * (nz + 1) + k, weights=np.sign(area[hit]) if nonzero else None,
                        minlength=nx * ny * (nz + 1))
    crossed = np.cumsum(flips.reshape(nx, ny, nz + 1), axis=2)[:, :, :nz]
    return np.rint(crossed).astype(np.int64) != 0 if nonzero else (crossed % 2).astype(bool)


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
    tri = np.asarray(vertices, float)[np.asarray(faces)]
    votes = np.zeros(grid.shape, np.int8)
    for axis in range(3):
        order = [(axis + 1) % 3, (axis + 2) % 3, axis]  # ray along `axis`
        occ = _along_rays(tri[:, :, order], grid.origin[order], grid.pitch, tuple(grid.shape[i] for i in order), union)
        votes += np.moveaxis(occ, [0, 1, 2], order)
    return votes >= 2
