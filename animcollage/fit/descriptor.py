"""Rotation-invariant spherical-harmonic shape descriptors (Kazhdan, Funkhouser, Rusinkiewicz 2003).

A closed mesh is voxelised (:func:`animcollage.voxel.voxelize`) and the occupancy is read on
``q`` concentric spheres around the centre of gravity of the occupied voxels. The spheres reach
out to twice the RMS distance of the occupied voxels from that centre, so the descriptor does
not depend on translation or uniform scale. Each sphere's occupancy, a function on the sphere,
is expanded in spherical harmonics; the L2 norm of each frequency band ``l`` does not change
under rotation. The descriptor is the (q, h) array of band norms, and the distance between two
shapes is the angle between their descriptors seen as vectors.

Sampling: Gauss-Legendre nodes in cos(theta) times uniform phi, trilinear interpolation of the
(lightly smoothed) occupancy. The phi sum is an FFT, the theta sum a small matrix product with
the precomputed associated-Legendre part of ``Y_l^m`` (:func:`scipy.special.sph_harm_y`).
"""

import functools
import hashlib
import os
from collections import OrderedDict
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.special import sph_harm_y

from ..errors import InputError
from ..voxel import voxelize_fine

N_SPHERES = 32
BANDWIDTH = 16
RESOLUTION = 32
LEAST_VOXELS = 8
"""Voxels a mesh must fill for a descriptor; a thinner one is voxelised on a grid up to 2 ** :data:`FINER` finer."""
FINER = 3
_SMOOTH = 0.7  # Gaussian blur of the occupancy, voxels: softens the staircase of the voxel surface
_REACH = 2.0  # outermost sphere radius, in RMS distances of the occupied voxels from the centre
_VERSION = 2  # bump when the descriptor's definition changes, so cached files are not reused


@functools.lru_cache(maxsize=8)
def _sphere_basis(bandwidth: int):
    """The quadrature grid and the theta part of the spherical harmonics for bands 0..h-1.

    Returns
    -------
    directions : (3, n_theta, n_phi) float
        Unit vectors of the sample grid: n_theta = 2h Gauss-Legendre nodes in cos(theta),
        n_phi = 2h uniform azimuths (enough for orders |m| < h).
    legendre : (h, h, n_theta) float
        ``w_i * 2pi / n_phi * Y_l^m(theta_i, 0)`` for m <= l (zero for m > l) at ``[m, l, i]``, so that
        the coefficient ``c_lm = sum_i legendre[m, l, i] * rfft_phi(f)[i, m]``.
    """
    n_theta, n_phi = 2 * bandwidth, 2 * bandwidth
    x, w = np.polynomial.legendre.leggauss(n_theta)
    theta = np.arccos(x)
    phi = 2 * np.pi * np.arange(n_phi) / n_phi
    st = np.sin(theta)[:, None]
    directions = np.stack(np.broadcast_arrays(st * np.cos(phi), st * np.sin(phi), np.cos(theta)[:, None]))
    m, l = np.meshgrid(np.arange(bandwidth), np.arange(bandwidth), indexing="ij")
    y = sph_harm_y(l[..., None], np.minimum(m, l)[..., None], theta, 0.0).real
    legendre = np.where((m <= l)[..., None], y * w * (2 * np.pi / n_phi), 0.0)
    directions.setflags(write=False)
    legendre.setflags(write=False)
    return directions, legendre


def shape_descriptor(vertices, faces, n_spheres: int = N_SPHERES, bandwidth: int = BANDWIDTH,
                     resolution: int = RESOLUTION) -> np.ndarray:
    """Rotation-, translation- and scale-invariant descriptor of a closed mesh.

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (T, 3) int
    n_spheres : int
        q, the number of concentric spheres.
    bandwidth : int
        h, the number of frequency bands l = 0..h-1 kept.
    resolution : int
        Voxels along the longest side of the bounding box.

    Returns
    -------
    (q, h) float
        Norm of frequency band l of the occupancy on sphere k (innermost first).

    Raises
    ------
    InputError
        When the mesh encloses fewer than :data:`LEAST_VOXELS` voxels even on a grid :data:`FINER` times finer
        (open or flat).
    """
    vertices = np.asarray(vertices, float)
    grid, occ = voxelize_fine(vertices, faces, LEAST_VOXELS, resolution, FINER)  # finer for a thin cell
    idx = np.argwhere(occ)
    if len(idx) < LEAST_VOXELS:
        raise InputError(f"mesh of {len(faces)} triangles encloses {len(idx)} voxels at resolution "
                         f"{grid.shape and max(grid.shape)}; is it closed?")
    centre = idx.mean(axis=0)  # voxel index units, so the spheres are measured in voxels too
    reach = _REACH * np.sqrt(((idx - centre) ** 2).sum(axis=1).mean())
    directions, legendre = _sphere_basis(bandwidth)
    radii = reach * (np.arange(n_spheres) + 0.5) / n_spheres
    points = centre[:, None, None, None] + radii[:, None, None] * directions[:, None]  # (3, q, n_theta, n_phi)
    field = ndimage.gaussian_filter(occ.astype(float), _SMOOTH)
    values = ndimage.map_coordinates(field, points.reshape(3, -1), order=1, cval=0.0).reshape(points.shape[1:])
    # (h, n_theta, q): sum over phi of f e^{-i m phi}, at [m, theta, sphere]
    spectrum = np.fft.rfft(values, axis=2)[:, :, :bandwidth].transpose(2, 1, 0)
    coeffs = legendre @ spectrum.real + 1j * (legendre @ spectrum.imag)  # (h, h, q): c_lm (m, l, sphere) for m >= 0
    power = np.abs(coeffs.transpose(2, 1, 0)) ** 2  # (q, h, h): sphere, l, m
    power[:, :, 1:] *= 2  # a real function has |c_l,-m| = |c_l,m|
    return np.sqrt(power.sum(axis=2))


def descriptor_distance(a, b) -> float:
    """Angle between two descriptors as flattened vectors, radians in [0, pi/2] (0 = same shape)."""
    return float(descriptor_distances(a, np.asarray(b)[None])[0])


def descriptor_distances(query, descriptors) -> np.ndarray:
    """(S,) float: :func:`descriptor_distance` from one (q, h) ``query`` to each of (S, q, h) ``descriptors``.

    The angle comes from the chord between the unit vectors, ``2 asin(|u - v| / 2)``, which
    stays exact for nearly equal shapes (where ``acos`` of the dot product loses precision).
    """
    d = np.asarray(descriptors, float).reshape(len(descriptors), -1)
    q = np.ravel(query).astype(float)
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    v = q / max(np.linalg.norm(q), 1e-300)
    return 2 * np.arcsin(np.minimum(np.linalg.norm(u - v, axis=1) / 2, 1.0))


def user_cache_dir() -> Path:
    """The per-user cache folder the entry points pass on (CLI, Blender): $ANIMCOLLAGE_CACHE or ~/.cache/animcollage."""
    return Path(os.environ.get("ANIMCOLLAGE_CACHE") or Path.home() / ".cache" / "animcollage")


MEMORY_SIZE = 256
"""Descriptors remembered in memory (least recently used dropped first): the built-in library is 34."""
_MEMORY: OrderedDict = OrderedDict()  # (content key, cache file) -> (q, h) descriptor (read-only)


def cached_descriptor(vertices, faces, cache_dir=None, n_spheres: int = N_SPHERES, bandwidth: int = BANDWIDTH,
                      resolution: int = RESOLUTION) -> np.ndarray:
    """:func:`shape_descriptor`, remembered in memory (the last :data:`MEMORY_SIZE`) and, with ``cache_dir``, on disk.

    The key is a hash of the mesh arrays and the parameters, so a changed shape or parameter
    never reads a stale file. Files are ``<cache_dir>/descriptors/<key>.npy`` (written
    atomically); without ``cache_dir`` nothing is written.

    Returns
    -------
    (q, h) float, read-only
    """
    from ..io import atomic_output

    vertices = np.ascontiguousarray(vertices, np.float64)
    faces = np.ascontiguousarray(faces, np.int64)
    h = hashlib.sha1(f"{_VERSION} {n_spheres} {bandwidth} {resolution} {_SMOOTH} {_REACH}".encode())
    h.update(vertices.tobytes())
    h.update(faces.tobytes())
    path = Path(cache_dir) / "descriptors" / f"{h.hexdigest()}.npy" if cache_dir is not None else None
    key = (h.hexdigest(), path)
    if key in _MEMORY:
        _MEMORY.move_to_end(key)
        return _MEMORY[key]
    desc = None
    if path is not None and path.is_file():
        try:
            desc = np.load(path, allow_pickle=False)
            if desc.shape != (n_spheres, bandwidth):
                desc = None
        except (OSError, ValueError):
            desc = None  # a damaged cache file is recomputed and replaced
    if desc is None:
        desc = shape_descriptor(vertices, faces, n_spheres, bandwidth, resolution)
        if path is not None:
            try:
                with atomic_output(path) as tmp:
                    np.save(tmp, desc)
            except OSError:
                pass  # an unwritable cache only costs time
    desc.setflags(write=False)
    _MEMORY[key] = desc
    if len(_MEMORY) > MEMORY_SIZE:
        _MEMORY.popitem(last=False)
    return desc
