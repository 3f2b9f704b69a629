"""Medial skeleton meshes (paper Sect. 5): one inner medial point per mesh vertex, every frame.

The skeleton mesh has the surface's connectivity; vertex ``v`` sits at the centre of the
largest empty ball touching the surface at ``v`` from inside. Method:

1. **Medial depth once, at the reference frame.** For every vertex the radius ``r_v`` of the
   inner medial ball tangent at ``v`` (centre ``v - r_v n_v``) by the shrinking-ball method
   (Ma, Bai and Chen 2012): start with a huge ball and repeatedly shrink it to the ball
   through ``v`` and the vertex nearest to its centre (a k-d tree query for all vertices at
   once) until it holds no vertex. It is the empty-ball counterpart of the inner Voronoi
   pole of Amenta et al., with the centre kept on the normal line, so ``r_v`` is exactly the
   depth the per-frame formula needs.
2. **Spike filter.** ``r_v <- min(r_v, spike_factor * mean of the neighbours' r)``: it only
   shrinks balls, and a smaller ball tangent at the same point lies inside the larger one,
   so it stays empty.
3. **Every frame, vectorised.** ``S_t(v) = v_t - r_v n_t(v)`` with the area-weighted vertex
   normals of frame ``t``: the ball rides along with the local surface.
4. **Ball-constrained Laplacian smoothing** of ``S_t`` over the mesh edges; after every step a
   point is pulled back into the ball of radius ``ball_fraction * r_v`` around its unsmoothed
   position, so smoothing removes jitter without leaving the medial ball (and thus the shape).
   Unconstrained smoothing, plain or tangential (normal component removed), pushed 80-90
   points of the horse out of thin parts after 5 steps.

Why not a Voronoi diagram per frame: it costs far more per frame than this whole function for
every frame, and it places more skeleton points outside the surface (``bench/cells.py
--compare`` prints both figures).
"""

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .errors import InputError
from .geometry import cross, signed_volume
from .mesh import vertex_adjacency


def vertex_normals(faces: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    faces : (T, 3) int
    positions : (V, 3) or (N, V, 3) float

    Returns
    -------
    (V, 3) or (N, V, 3) float
        Unit normals (zero for vertices used by no triangle or only by degenerate ones).
    """
    # vertex-major (V, ..., 3): gathering whole rows is 2.5x faster than geometry.triangle_normals on (N, V, 3)
    x = np.ascontiguousarray(np.moveaxis(np.asarray(positions, float), -2, 0))
    a = x[faces[:, 0]]
    face_n = cross(x[faces[:, 1]] - a, x[faces[:, 2]] - a)  # (T, ..., 3), twice the area
    t = len(faces)
    incidence = sp.csr_matrix((np.ones(3 * t), (faces.ravel(), np.repeat(np.arange(t), 3))), shape=(x.shape[0], t))
    n = (incidence @ face_n.reshape(t, -1)).reshape(x.shape)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    return np.moveaxis(n, 0, -2)


def outward_faces(anim, frame: int = 0) -> np.ndarray:
    """(T, 3) int: the faces of ``anim``, reversed if they enclose negative volume at ``frame``."""
    if signed_volume(anim.faces, anim.positions[frame]) < 0:
        return anim.faces[:, ::-1].copy()
    return anim.faces


def medial_depth(points: np.ndarray, normals: np.ndarray, max_radius: float, max_iterations: int = 100) -> np.ndarray:
    """Radius of the inner medial ball at every point by the shrinking-ball method.

    Parameters
    ----------
    points : (V, 3) float
        Surface samples (the mesh vertices of one frame).
    normals : (V, 3) float
        Outward unit normals at ``points``.
    max_radius : float
        Starting (and largest) radius, scene units; points with nothing on their inner side
        (an open sheet) keep it.
    max_iterations : int
        Cap on shrinking steps (the horse needs ~14).

    Returns
    -------
    (V,) float
        ``r`` such that the ball of centre ``points - r * normals`` and radius ``r`` holds no
        sample, scene units.
    """
    tree = cKDTree(points)
    r = np.full(len(points), float(max_radius))
    active = np.arange(len(points))
    for _ in range(max_iterations):
        p, n = points[active], normals[active]
        _, nearest = tree.query(p - r[active, None] * n)
        d = p - points[nearest]
        along = 2.0 * np.einsum("ij,ij->i", d, n)
        # the ball through p and q with its centre on the inner normal line
        shrunk = np.einsum("ij,ij->i", d, d) / np.where(along > 0, along, 1.0)
        smaller = (along > 0) & (shrunk < r[active] * (1 - 1e-9))
        r[active[smaller]] = shrunk[smaller]
        active = active[smaller]
        if len(active) == 0:
            break
    return r


def medial_skeleton(anim, reference_frame: int = 0, smoothing_iterations: int = 10, smoothing_step: float = 0.5,
                    ball_fraction: float = 0.5, spike_factor: float = 1.5, spike_iterations: int = 3) -> np.ndarray:
    """Medial skeleton mesh of every frame: one inner medial point per vertex, same connectivity.

    Parameters
    ----------
    anim : MeshAnimation
        Open or slightly non-manifold is fine; inward-oriented faces are flipped first.
    reference_frame : int
        Frame where the medial depths are measured.
    smoothing_iterations : int
        Laplacian smoothing steps on the skeleton mesh (0 = none).
    smoothing_step : float
        Fraction of the way to the neighbours' mean taken per step, in (0, 1].
    ball_fraction : float
        Smoothing may move a point at most this fraction of its ball radius ``r_v``.
    spike_factor : float
        A depth larger than this multiple of the neighbours' mean depth is cut down to it.
    spike_iterations : int
        Passes of the spike filter.

    Returns
    -------
    (N, V, 3) float
        Skeleton positions of every vertex in every frame, scene units. Vertices used by no
        triangle stay on the surface.
    """
    if not 0 <= reference_frame < anim.n_frames:
        raise InputError(f"{anim.name}: reference frame {reference_frame} outside 0..{anim.n_frames - 1}")
    faces = outward_faces(anim, reference_frame)
    normals = vertex_normals(faces, anim.positions)  # (N, V, 3)
    ref = anim.positions[reference_frame]
    r = medial_depth(ref, normals[reference_frame], max_radius=anim.diagonal(reference_frame))
    r[~normals[reference_frame].any(axis=1)] = 0.0
    adjacency = vertex_adjacency(faces, anim.n_vertices).astype(float)
    degree = np.asarray(adjacency.sum(axis=1)).ravel()
    mean = sp.diags(1.0 / np.maximum(degree, 1)) @ adjacency  # (V, V): mean over the 1-ring
    for _ in range(spike_iterations):
        r = np.minimum(r, spike_factor * (mean @ r))

    # (V, N, 3) layout so that the sparse mean acts on one (V, 3N) block for all frames
    centre = np.moveaxis(anim.positions - r[None, :, None] * normals, 1, 0)
    v, n = centre.shape[:2]
    limit = (ball_fraction * r)[:, None, None]
    skeleton = centre.copy()
    for _ in range(smoothing_iterations):
        skeleton += smoothing_step * ((mean @ skeleton.reshape(v, -1)).reshape(v, n, 3) - skeleton)
        offset = skeleton - centre
        length = np.linalg.norm(offset, axis=2, keepdims=True)
        skeleton = centre + offset * np.minimum(1.0, limit / np.maximum(length, 1e-300))
    return np.moveaxis(skeleton, 0, 1)
