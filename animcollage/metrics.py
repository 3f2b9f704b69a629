"""How well a collage rebuilds its input: volumetric coverage and precision per frame."""

import numpy as np

from .voxel import Grid, voxelize


def coverage_precision(vertices, faces, parts, resolution: int = 128):
    """Share of the input's volume inside the parts, and of the parts' volume inside the input.

    Parameters
    ----------
    vertices : (V, 3) float
        The input surface at one frame.
    faces : (T, 3) int
    parts : list of ((n, 3) float, (m, 3) int)
        The parts' surfaces at the same frame; their union is what is measured.
    resolution : int
        Voxels along the longest side of the common grid.

    Returns
    -------
    coverage, precision : float, float
        |input ∩ union| / |input| and |input ∩ union| / |union|, each in 0..1.
    """
    points = np.concatenate([vertices] + [p for p, _ in parts])
    grid = Grid.fitting(np.stack([points.min(axis=0), points.max(axis=0)]), resolution)
    body = voxelize(vertices, faces, grid)
    union = np.zeros_like(body)
    for p, f in parts:
        union |= voxelize(p, f, grid)
    both = (body & union).sum()
    return float(both / max(body.sum(), 1)), float(both / max(union.sum(), 1))
