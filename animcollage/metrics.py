"""How well a collage rebuilds its input: coverage and precision, solid occupancy of real meshes, non-rigidity."""

import numpy as np

from .animate.mvc import fast_winding_numbers, winding_numbers
from .geometry import kabsch
from .mesh import face_components

EXACT_PAIRS = 10 ** 8
"""Point-triangle pairs up to which :func:`solid_occupancy` takes winding numbers exactly; beyond (an open face of
57k triangles), with the far field approximated (:func:`~.animate.mvc.fast_winding_numbers`)."""
from .voxel import Grid, ray_votes, voxelize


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


def solid_occupancy(vertices, faces, grid) -> np.ndarray:
    """Inside-ness of voxel centres for real meshes: open, in many pieces, not quite manifold.

    Every edge-connected piece counts on its own (pieces that overlap, such as a leg pushed into
    a body, stay solid where they overlap) and the union is returned. Per piece: the signed ray
    crossings along x, y and z (inside where they do not cancel, so a piece that passes through
    itself, such as a limb posed into the body, stays solid where it overlaps itself: ray parity
    would call that outside); where the three disagree (a ray through a hole, a flipped patch) the
    generalised winding number decides (inside where its magnitude is at least 1/2, so
    inward-oriented pieces count too).

    Parameters
    ----------
    vertices : (V, 3) float
    faces : (T, 3) int
    grid : voxel.Grid

    Returns
    -------
    (X, Y, Z) bool
    """
    faces = np.asarray(faces)
    pieces = face_components(faces)
    inside = np.zeros(grid.shape, bool)
    for piece in range(int(pieces.max()) + 1 if len(faces) else 0):
        inside |= _piece_occupancy(vertices, faces[pieces == piece], grid)
    return inside


def _piece_occupancy(vertices, faces, grid) -> np.ndarray:
    """:func:`solid_occupancy` of one piece."""
    votes = ray_votes(vertices, faces, grid, nonzero=True)
    inside = votes >= 2
    unsure = np.argwhere((votes == 1) | (votes == 2))
    if len(unsure):
        exact = len(unsure) * len(faces) <= EXACT_PAIRS
        w = (winding_numbers if exact else fast_winding_numbers)(vertices, faces, grid.origin + grid.pitch * unsure)
        inside[tuple(unsure.T)] = np.abs(w) >= 0.5
    return inside


def non_rigidity(positions) -> float:
    """How far a point set is from moving rigidly: RMS residual of the best rigid fit (Kabsch) from
    frame 0 to every frame, over the bounding-box diagonal of frame 0.

    Parameters
    ----------
    positions : (N, n, 3) float

    Returns
    -------
    float
    """
    x = np.asarray(positions, float)
    rotation, translation = kabsch(x[0], x)
    fitted = x[0] @ np.swapaxes(rotation, -1, -2) + translation[:, None, :]
    rms = np.sqrt(((fitted - x) ** 2).sum(axis=-1).mean())
    return float(rms / max(np.linalg.norm(np.ptp(x[0], axis=0)), 1e-30))
