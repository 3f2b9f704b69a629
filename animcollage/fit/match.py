"""Spatio-temporal matching (paper Sect. 6.2): the library shape a cell resembles over its representative frames.

:func:`representative_frames` picks ``r`` frames that span a cell's range of deformation; the
shape with the smallest summed descriptor distance over them ranks first (:func:`match_cell`),
and the representative frame it resembles most becomes its reference frame ``t_m``.
"""

import numpy as np
from scipy.spatial.distance import pdist, squareform

from ..errors import InputError
from ..geometry import kabsch
from ..settings import DEFAULTS, Settings
from .descriptor import BANDWIDTH, N_SPHERES, RESOLUTION, descriptor_distances, shape_descriptor


def representative_frames(positions, r: int, seed: int) -> np.ndarray:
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


def match_cell(cell_faces, cell_positions, shape_descriptors, settings: Settings = DEFAULTS, frames=None,
               n_spheres: int = N_SPHERES, bandwidth: int = BANDWIDTH, resolution: int = RESOLUTION):
    """Rank shapes for a cell by their summed descriptor distance over the representative frames.

    Parameters
    ----------
    cell_faces : (m, 3) int
    cell_positions : (N, n, 3) float
    shape_descriptors : (S, q, h) float
        Descriptors of the candidate shapes, made with the same parameters.
    settings : Settings
        ``representatives`` and ``seed``: the representative frames (:func:`representative_frames`).
    frames : (r,) int, optional
        :func:`representative_frames` of the cell, when the caller has them.
    n_spheres, bandwidth, resolution : int
        Descriptor parameters (:func:`~animcollage.fit.descriptor.shape_descriptor`).

    Returns
    -------
    list of (shape_index, d_glob, t_m)
        Best first. ``d_glob`` is the sum of the distances (radians) over the frames; ``t_m``
        the representative frame whose pose matches that shape best.
    """
    if frames is None:
        frames = representative_frames(cell_positions, settings.representatives, settings.seed)
    frames = np.asarray(frames)
    dist = np.stack([descriptor_distances(shape_descriptor(cell_positions[t], cell_faces, n_spheres, bandwidth,
                                                           resolution), shape_descriptors) for t in frames])
    d_glob = dist.sum(axis=0)
    t_m = frames[dist.argmin(axis=0)]
    return [(int(s), float(d_glob[s]), int(t_m[s])) for s in np.argsort(d_glob, kind="stable")]
