"""Rigid motions of patches: summed moments, Kabsch fits to every frame, and their fit errors.

A group of vertices moves rigidly when one rotation and translation per frame carry its
reference positions onto its positions there. The sums a fit needs (:class:`_Moments`) add
up over groups, so the fit of a union costs O(frames), not O(its vertices).
"""

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

from ..errors import InputError
from ..geometry import best_rotation


def _membership(faces: np.ndarray, face_labels: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(k, V) sparse 0/1: which vertices belong to each patch (a vertex shared by patches is in each)."""
    k = int(face_labels.max()) + 1
    pairs = np.unique(np.repeat(np.asarray(face_labels, np.int64), 3) * n_vertices + faces.ravel())
    indptr = np.searchsorted(pairs, np.arange(k + 1) * n_vertices)
    return sp.csr_matrix((np.ones(len(pairs)), pairs % n_vertices, indptr), shape=(k, n_vertices))


class _Moments(NamedTuple):
    """Sums over the vertices of P groups that their best rigid motions and fit errors follow from.

    count (P,), first0 (P, 3) sum of reference positions, first (P, N, 3) sum of positions per
    frame, cross (P, N, 3, 3) sum of x_ref x_frame^T, square (P,) sum of N |x_ref|^2 + sum_f |x_f|^2.
    Moments of a union of groups are the sums of theirs.
    """

    count: np.ndarray
    first0: np.ndarray
    first: np.ndarray
    cross: np.ndarray
    square: np.ndarray

    def __add__(self, other):
        return _Moments(*(a + b for a, b in zip(self, other)))

    def take(self, rows):
        return _Moments(*(a[rows] for a in self))


def _centred(m: _Moments):
    """Centroids (P, 3) and (P, N, 3) and cross-covariances (P, N, 3, 3) of moments ``m``."""
    count = np.maximum(m.count, 1e-300)[:, None]  # an empty group fits nothing
    c0, c = m.first0 / count, m.first / count[:, :, None]
    return c0, c, m.cross / count[:, :, None, None] - c0[:, None, :, None] * c[:, :, None, :]


def _rigid_fits(m: _Moments):
    """Best rigid motion (Kabsch, least squares) of every group from the reference frame to every frame.

    Returns
    -------
    rotations : (P, N, 3, 3) float
        ``x_frame ≈ rotations @ x_reference + translations``.
    translations : (P, N, 3) float, scene units
    """
    c0, c, h = _centred(m)
    rotations = best_rotation(h)
    return rotations, c - np.einsum("pfij,pj->pfi", rotations, c0)


def _fit_errors(m: _Moments) -> np.ndarray:
    """(P,) float: squared error of every group under its best rigid motion, summed over vertices and frames.

    sum |R (x0 - c0) - (x - c)|^2 = square - n (N |c0|^2 + sum_f |c_f|^2 + 2 sum_f tr(R_f h_f)),
    with h the cross-covariance; exact to about 1e-8 of ``square`` (expanded float64 sums).
    """
    c0, c, h = _centred(m)
    n_frames = h.shape[1]
    gain = n_frames * np.einsum("pi,pi->p", c0, c0) + np.einsum("pfi,pfi->p", c, c)
    gain += 2 * np.einsum("pfij,pfji->p", best_rotation(h), h)
    return np.maximum(m.square - m.count * gain, 0.0)


class _Motion:
    """An animation ready for rigid fits of patches: every frame centred, each vertex's trajectory a row.

    Centring each frame changes no rigid fit error (the translation absorbs it) and keeps the
    expanded sums of :func:`_fit_errors` accurate.

    Attributes
    ----------
    x0 : (V, 3) float, the reference frame
    moving : (V, N*3) float, every vertex's positions in all frames, frame-major
    square : (V,) float, N |x0|^2 + sum over frames of |x|^2
    x0_single, moving_single : float32 copies, for :meth:`costs`
    """

    CHUNK_VALUES = 1 << 22
    """Most numbers of the per-pair moments held at once (32 MB) when merge candidates are priced."""

    def __init__(self, positions: np.ndarray, reference: int = 0):
        self.n_frames = len(positions)
        moving = np.ascontiguousarray(positions.transpose(1, 0, 2))  # (V, N, 3), centred in place: one copy
        moving -= positions.mean(axis=1)
        self.x0 = moving[:, reference].copy()
        self.moving = moving.reshape(len(self.x0), -1)
        self.square = (self.n_frames * np.einsum("vi,vi->v", self.x0, self.x0)
                       + np.einsum("vi,vi->v", self.moving, self.moving))
        self.x0_single, self.moving_single = self.x0.astype(np.float32), self.moving.astype(np.float32)

    def moments(self, members: sp.csr_matrix) -> _Moments:
        """The :class:`_Moments` of groups of vertices, ``members`` (P, V) sparse 0/1 (or weights)."""
        n, p = self.n_frames, members.shape[0]
        members = sp.csr_matrix(members)
        # The weights, then the weights times each coordinate of x0: one product gives the sums of
        # x_frame and of x0_i x_frame.
        stacked = sp.vstack([members] + [members.multiply(self.x0[:, i]) for i in range(3)], format="csr")
        sums = (stacked @ self.moving).reshape(4, p, n, 3)
        return _Moments(np.asarray(members.sum(axis=1)).ravel(), members @ self.x0, sums[0],
                        sums[1:].transpose(1, 2, 0, 3), members @ self.square)

    def costs(self, rotations: np.ndarray, translations: np.ndarray, vertices: np.ndarray,
              patches: np.ndarray) -> np.ndarray:
        """(P,) float: squared error of vertex ``vertices[i]`` under the motion of patch ``patches[i]``, over all frames.

        ``rotations`` (k, N, 3, 3) and ``translations`` (k, N, 3) are :func:`_rigid_fits` of the patches.
        The differences are formed directly (no expanded sums), so single precision is exact
        to about 1e-6 of each error, and halves the memory traffic.
        """
        out = np.empty(len(vertices))
        order = np.argsort(patches, kind="stable")
        ids, starts = np.unique(patches[order], return_index=True)
        turn = rotations.transpose(0, 3, 1, 2).reshape(len(rotations), 3, -1).astype(np.float32)
        shift = translations.reshape(len(translations), -1).astype(np.float32)
        for p, rows in zip(ids, np.split(order, starts[1:])):  # a loop over patches
            v = vertices[rows]
            d = self.x0_single[v] @ turn[p]
            d += shift[p]
            d -= self.moving_single[v]
            out[rows] = np.einsum("ij,ij->i", d, d)
        return out


def _depth_weights(edges: sp.csr_matrix, faces: np.ndarray, labels: np.ndarray, members: sp.csr_matrix) -> np.ndarray:
    """(nnz,) float in 0..1: for each (patch, vertex) entry of ``members`` (k, V) CSR, its vertex's depth in the patch.

    The depth of a vertex is its distance along ``edges`` (V, V) sparse (edge lengths, scene units) to the
    nearest border vertex, one with a triangle in another patch or in none (``labels`` (T,) int, -1: none),
    over the deepest vertex's of the patch: 0 on the border, 1 at the patch's deepest point, so no length
    scale is chosen. A patch without depth (a strip one triangle wide, or no border at all: a whole separate
    piece) keeps weight 1 everywhere.
    """
    own = np.repeat(np.asarray(labels, np.int64), 3)
    low, high = np.full(edges.shape[0], np.iinfo(np.int64).max), np.full(edges.shape[0], -2)
    np.minimum.at(low, faces.ravel(), own)
    np.maximum.at(high, faces.ravel(), own)
    border = np.flatnonzero((high >= -1) & (low != high))
    depth = (dijkstra(edges, indices=border, min_only=True) if len(border)
             else np.full(edges.shape[0], np.inf))[members.indices]
    patch = np.repeat(np.arange(members.shape[0]), np.diff(members.indptr))
    finite = np.isfinite(depth)
    deepest = np.zeros(members.shape[0])
    np.maximum.at(deepest, patch[finite], depth[finite])
    top = deepest[patch]
    return np.where(finite & (top > 0), depth / np.where(top > 0, top, 1.0), 1.0)


class _Costs:
    """Fit cost of triangles under the current patches' robust rigid motions, each (vertex, patch) computed once, when asked.

    ``costs(t, p)`` with int arrays t (triangles) and p (patches), broadcast together, gives the
    squared errors of the corners of t under the best rigid motion of p, summed over frames. The
    costs asked for are kept as a sorted list of (vertex, patch) keys, so memory grows with what is
    asked (a patch boundary), not with vertices times patches (tens of thousands of pieces).
    """

    def __init__(self, motion: _Motion, faces: np.ndarray, labels: np.ndarray, edges: sp.csr_matrix,
                 previous: "_Costs" = None):
        """``labels`` (T,) int: the patch of every triangle, -1 for triangles in none; ``edges`` (V, V) sparse:
        the reference pose's edge lengths (:attr:`~.stage.MotionAnalysis.edges`).

        Each patch's motion is fitted to its vertices weighted by their depth in it (:func:`_depth_weights`):
        skinning blends a vertex between the bones whose joints are near it, so the vertices far inside a
        patch follow its bone and those at its border a mix. A plain fit of a patch that is all blend (a
        sphere's cap) leans towards its neighbour's motion, and the nearer-motion rule then grows the patch
        past the dominant-bone line, more each refinement round.

        With ``previous`` (the costs of the same patches one refinement round earlier) the fits are also
        reweighted (IRLS, Geman-McClure weights): a vertex whose squared error under the previous fit was
        e counts 1 / (1 + e / mean e of its patch)^2, so a blended band between two bones pulls the fit little.
        """
        self.motion, self.faces = motion, faces
        self.n_patches = int(labels.max()) + 1
        members = _membership(faces[labels >= 0], labels[labels >= 0], len(motion.x0))
        if previous is not None:
            pairs = members.tocoo()
            error = previous.known(pairs.col, pairs.row)
            known = ~np.isnan(error)
            mean = np.bincount(pairs.row[known], error[known], len(members.indptr) - 1)
            mean /= np.maximum(np.bincount(pairs.row[known], minlength=len(mean)), 1)
            members.data = np.where(known, 1.0 / (1.0 + error / np.maximum(mean[pairs.row], 1e-300)) ** 2, 1.0)
        members.data *= _depth_weights(edges, faces, labels, members)
        self.fits = _rigid_fits(motion.moments(members))
        self.keys, self.values = np.zeros(0, np.int64), np.zeros(0)

    def known(self, vertices, patches) -> np.ndarray:
        """The costs of (vertex, patch) pairs computed so far, NaN for the others (same shape as the arrays)."""
        key = np.asarray(vertices, np.int64) * self.n_patches + patches
        at = np.minimum(np.searchsorted(self.keys, key), max(len(self.keys) - 1, 0))
        found = self.keys[at] == key if len(self.keys) else np.zeros(key.shape, bool)
        return np.where(found, self.values[at] if len(self.keys) else np.nan, np.nan)

    def __call__(self, t, p) -> np.ndarray:
        t, p = np.broadcast_arrays(t, p)
        v = self.faces[t]
        key = v.astype(np.int64) * self.n_patches + p[..., None]
        at = np.searchsorted(self.keys, key)
        found = np.zeros(key.shape, bool)
        inside = at < len(self.keys)
        found[inside] = self.keys[at[inside]] == key[inside]
        if not found.all():
            new = np.unique(key[~found])
            costs = self.motion.costs(*self.fits, new // self.n_patches, new % self.n_patches)
            where = np.searchsorted(self.keys, new)
            self.keys, self.values = np.insert(self.keys, where, new), np.insert(self.values, where, costs)
            at = np.searchsorted(self.keys, key)
        return self.values[at].sum(axis=-1)


def rigid_residual(anim, face_labels: np.ndarray) -> float:
    """How far a segmentation is from rigid, as a fraction of the bounding-box diagonal of frame 0.

    For every patch, the best rigid transform (Kabsch) from frame 0 to each frame; the RMS of
    the fit error over all (patch, vertex) pairs and frames (a vertex shared by patches counts
    in each), divided by ``anim.diagonal(0)``.

    Parameters
    ----------
    anim : MeshAnimation
    face_labels : (T,) int, labels 0..k-1

    Returns
    -------
    float, dimensionless: 0 for a perfectly rigid segmentation (up to about 1e-8, as the fit
    errors come from expanded float64 sums, see :func:`_fit_errors`)
    """
    labels = np.asarray(face_labels)
    if labels.shape != (anim.n_faces,) or not np.issubdtype(labels.dtype, np.integer) or labels.min() < 0:
        raise InputError(f"face_labels must be {anim.n_faces} non-negative integers, got {labels.dtype} {labels.shape}")
    members = _membership(anim.faces, labels, anim.n_vertices)
    error = _fit_errors(_Motion(anim.positions).moments(members)).sum()
    return float(np.sqrt(error / (anim.n_frames * members.nnz)) / anim.diagonal(0))
