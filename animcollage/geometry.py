"""Geometry helpers shared by the stages: one function per idea (triangle normals, areas, volumes,
rigid fits, smooth minimum). Scene units throughout; ``faces`` is (T, 3) int.
"""

import numpy as np

from .mesh import face_edges


def cross(u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Cross product over the last axis of two (..., 3) arrays (np.cross is ~8x slower on large stacks)."""
    out = np.empty(np.broadcast_shapes(u.shape, w.shape), np.result_type(u, w))
    out[..., 0] = u[..., 1] * w[..., 2] - u[..., 2] * w[..., 1]
    out[..., 1] = u[..., 2] * w[..., 0] - u[..., 0] * w[..., 2]
    out[..., 2] = u[..., 0] * w[..., 1] - u[..., 1] * w[..., 0]
    return out


def norm(u: np.ndarray) -> np.ndarray:
    """Euclidean length over the last axis of a (..., 3) array: (...) float (np.linalg.norm is ~5x slower)."""
    squared = u * u
    out = squared[..., 0] + squared[..., 1]
    out += squared[..., 2]
    return np.sqrt(out)


def triangle_normals(faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Unnormalised triangle normals, (b - a) x (c - a): length twice the area.

    Parameters
    ----------
    faces : (T, 3) int
    points : (V, 3) or (N, V, 3) float

    Returns
    -------
    (T, 3) or (N, T, 3) float
    """
    p = np.asarray(points, float)
    a = p[..., faces[:, 0], :]
    return cross(p[..., faces[:, 1], :] - a, p[..., faces[:, 2], :] - a)


def triangle_areas(faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(T,) float: area of every triangle of ``faces`` on ``points`` (V, 3), square scene units."""
    return 0.5 * np.linalg.norm(triangle_normals(faces, points), axis=1)


def breadth(points: np.ndarray):
    """Twice the RMS spread of ``points`` (n, 3) along their middle principal axis, scene units: a limb's
    thickness, a sheet's width. ``points`` (N, n, 3) gives (N,) float, one per frame."""
    p = np.asarray(points, float)
    centred = p - p.mean(axis=-2, keepdims=True)
    cov = np.swapaxes(centred, -1, -2) @ centred / p.shape[-2]
    return 2 * np.sqrt(np.maximum(np.linalg.eigvalsh(cov)[..., 1], 0.0))


def thickness(faces: np.ndarray, points: np.ndarray):
    """Twice the volume over the area of the closed surface ``faces`` on ``points`` (V, 3), scene units: a
    slab's thickness, a limb's radius. ``points`` (N, V, 3) gives (N,) float, one per frame."""
    p = np.asarray(points, float)
    area = np.linalg.norm(triangle_normals(faces, p), axis=-1).sum(axis=-1) / 2
    return 2 * np.abs(signed_volume(faces, p)) / np.maximum(area, 1e-300)


def tetra_volumes(faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Signed volume of the tetrahedron from the origin to every triangle, cubic scene units.

    ``points`` is (V, 3) or (N, V, 3); returns (T,) or (N, T). Their sum is the volume a closed,
    outward-oriented surface encloses (divergence theorem). Frames are done a block at a time, about
    2**17 triangles each: a (N, T, 3) gather of many frames leaves the cache, one frame of a small
    mesh (a cage) is all call overhead.
    """
    p = np.asarray(points)
    if p.ndim == 2:
        a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
        return np.einsum("ti,ti->t", a, cross(b, c)) / 6.0
    out = np.empty((len(p), len(faces)))
    block = max(1, 2 ** 17 // max(len(faces), 1))
    for start in range(0, len(p), block):
        q = p[start:start + block]
        a, b, c = q[:, faces[:, 0]], q[:, faces[:, 1]], q[:, faces[:, 2]]
        out[start:start + block] = np.einsum("nti,nti->nt", a, cross(b, c)) / 6.0
    return out


def signed_volume(faces: np.ndarray, points: np.ndarray):
    """Signed volume enclosed by a triangle mesh; positive when outward-oriented.

    ``points`` is (V, 3) or (N, V, 3); returns a float or (N,) float, cubic scene units.
    """
    return tetra_volumes(faces, points).sum(axis=-1)


def best_rotation(covariance: np.ndarray) -> np.ndarray:
    """The proper rotation R maximising trace(R H) for cross-covariances H = sum p q^T (Kabsch).

    Parameters
    ----------
    covariance : (..., 3, 3) float
        H of centred point pairs (p from the source, q from the target).

    Returns
    -------
    (..., 3, 3) float
        R with q ≈ R p; a rotation, never a reflection.
    """
    u, _, vt = np.linalg.svd(covariance)
    v, ut = np.swapaxes(vt, -1, -2), np.swapaxes(u, -1, -2)
    v[..., :, 2] *= np.sign(np.linalg.det(v @ ut))[..., None]
    return v @ ut


def kabsch(p, q):
    """Rigid motion taking points ``p`` onto ``q`` in the least-squares sense.

    Parameters
    ----------
    p : (..., n, 3) float
    q : (..., n, 3) float (broadcast against ``p``)

    Returns
    -------
    rotation : (..., 3, 3) float, proper
    translation : (..., 3) float
        ``q ~ p @ rotation.T + translation``.
    """
    cp, cq = p.mean(axis=-2), q.mean(axis=-2)
    rotation = best_rotation(np.swapaxes(p - cp[..., None, :], -1, -2) @ (q - cq[..., None, :]))
    return rotation, cq - (rotation @ cp[..., None])[..., 0]


def smooth_min(a, b, k: float):
    """Polynomial smooth minimum of two distance fields with blend radius ``k`` (``k <= 0``: plain minimum).

    Equal to ``min(a, b)`` where ``|a - b| >= k``; below it by at most ``k / 4`` where they meet.
    """
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def inflate(faces: np.ndarray, points: np.ndarray, normals: np.ndarray, volume: float) -> np.ndarray:
    """(V, 3) float: ``points`` moved by one distance along their unit ``normals`` (V, 3) so that the closed
    surface ``faces`` encloses ``volume`` (to first order: the volume grows by the area times the distance), by
    at most the surface's mean edge length: as far as collapsing edges moves a surface. A thin or folded
    surface's volume says little about where it went (a flattened shape decimated to a few hundred vertices
    encloses next to nothing), and moving it by what the volume asks would blow it up many times over."""
    gap = (volume - signed_volume(faces, points)) / triangle_areas(faces, points).sum()
    edges = face_edges(faces)
    reach = float(np.linalg.norm(points[edges[:, 1]] - points[edges[:, 0]], axis=1).mean())
    return points + np.clip(gap, -reach, reach) * normals
