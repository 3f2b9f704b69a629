"""Rigid segmentation (paper Sect. 4): spectral clustering of motion into connected, near-rigid patches.

Pipeline of :func:`segment`:

1. ``L`` samples spread evenly over the reference pose by geodesic farthest-point sampling.
2. Motion affinity of every pair of samples, streamed over frames (running sums, O(L^2) memory).
3. Spectral clustering after Ng, Jordan and Weiss; ``k="auto"`` takes the largest eigengap.
   Steps 1-3 up to the eigenvectors do not depend on k: :class:`MotionAnalysis` keeps them, so
   another k costs only what follows.
4. Triangles take the cluster of their geodesically nearest sample (multi-source Dijkstra);
   every edge-connected piece becomes a patch, then neighbouring patches merge, the pair whose
   union moves most rigidly first, until there are exactly k.
5. Beyond the paper: alternate per-patch, per-frame rigid fits (Kabsch) with reassignment of
   boundary triangles to the neighbouring patch whose motion explains them better, under a
   boundary-length smoothness term, keeping every patch edge-connected.
"""

import hashlib
import heapq
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.sparse.linalg import ArpackNoConvergence, eigsh
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits

from .errors import InputError, InputWarning
from .cells import sheet_pieces
from .geometry import best_rotation
from .settings import DEFAULTS
from .mesh import edge_length_graph, face_adjacency, face_components, unique_edges

#: An animation whose sample distances vary (std over time) by at most this fraction of the
#: diagonal is rigid: there is nothing to segment.
RIGID_TOLERANCE = 1e-5
#: Smallest local affinity scale, as a fraction of the mean relative stretch (see motion_affinity).
SCALE_FLOOR = 0.1


@dataclass
class Segmentation:
    """Result of :func:`segment`.

    Attributes
    ----------
    face_labels : (T,) int32
        Patch of every triangle, 0..k-1; every patch is edge-connected on each separate piece of the
        mesh it covers (a piece that rides a neighbour's motion, an eye, joins its patch).
    k : int
        Patch count: the requested k, or the eigengap's choice.
    requested_k : int or None
        The k that was asked for; None for ``"auto"``.
    eigengap_k : int or None
        The cluster count chosen by the eigengap when ``k="auto"``, else None.
    sample_vertices : (L,) int
        The vertices whose motion was clustered.
    analysis : MotionAnalysis
        The k-independent work, to pass back to :func:`segment` for another k.
    """

    face_labels: np.ndarray
    k: int
    requested_k: int | None
    eigengap_k: int | None
    sample_vertices: np.ndarray
    analysis: "MotionAnalysis"


# ----------------------------------------------------------------------------- sampling

def sample_vertices(faces: np.ndarray, points: np.ndarray, n_samples: int, seed: int = 0,
                    graph: sp.csr_matrix = None) -> np.ndarray:
    """Geodesic farthest-point sampling of the vertices used by triangles.

    Parameters
    ----------
    faces : (T, 3) int
    points : (V, 3) float
        The reference pose, in scene units.
    n_samples : int
        Wanted count L; clipped to the number of used vertices.
    seed : int
        Picks the first sample; every next one is the vertex geodesically farthest from all
        chosen so far (each mesh component is reached, since its distance starts infinite).
    graph : (V, V) sparse, optional
        :func:`~animcollage.mesh.edge_length_graph` of ``faces`` and ``points``, if at hand.

    Returns
    -------
    (L,) int64 vertex indices, in the order they were chosen.
    """
    if graph is None:
        graph = edge_length_graph(faces, points)
    used = np.zeros(len(points), bool)
    used[faces.ravel()] = True
    n = min(int(n_samples), int(used.sum()))
    dist = np.where(used, np.inf, -np.inf)  # unused vertices are never picked
    samples = np.empty(n, np.int64)
    samples[0] = np.random.default_rng(seed).choice(np.flatnonzero(used))
    for i in range(n):
        if i:
            samples[i] = np.argmax(dist)
        # Only vertices nearer than the current farthest distance can get closer.
        d = dijkstra(graph, indices=samples[i], limit=dist[samples[i]])
        np.minimum(dist, d, out=dist)
    return samples


# ----------------------------------------------------------------------------- affinity

def pair_motion(positions, samples: np.ndarray):
    """Mean and standard deviation over time of the distance between every pair of samples.

    The distances of every frame are summed in two threads, each over half of the frames
    (scipy's ``pdist`` releases the GIL: on the 201-frame pdance 0.55 -> 0.32 s on 2 cores; the
    halves are fixed, so the sums do not depend on the core count); the sums of their squares
    come from one Gram matrix of the samples' trajectories, each frame centred (float64; a
    variance within the rounding error of these sums, about 1e-15 of the squared size, counts
    as 0). Memory is O(L^2 + L N).

    Parameters
    ----------
    positions : (N, V, 3) float, or any sequence of N (V, 3) frames
    samples : (L,) int

    Returns
    -------
    mean, std : (L*(L-1)/2,) float
        Condensed pair order of :func:`scipy.spatial.distance.pdist`, in scene units.
    """
    trajectories = []
    for frame in positions:
        x = np.asarray(frame, np.float64)[samples]
        trajectories.append(x - x.mean(axis=0))
    n = len(trajectories)

    def distance_sum(frames):
        total = pdist(frames[0])
        for x in frames[1:]:
            total += pdist(x)
        return total

    halves = [trajectories[:(n + 1) // 2], trajectories[(n + 1) // 2:]]
    with ThreadPoolExecutor(2) as pool:
        total = sum(pool.map(distance_sum, [h for h in halves if h]))
    x = np.stack(trajectories, axis=1).reshape(len(samples), -1)  # (L, 3N)
    square = np.einsum("ij,ij->i", x, x)
    i, j = np.triu_indices(len(samples), 1)  # the condensed order
    noise = square[i] + square[j]
    squares = noise - 2 * (x @ x.T)[i, j]
    noise *= 8 * np.finfo(np.float64).eps / n  # rounding error of the expanded sums
    squares /= n
    mean = total / n
    squares -= mean * mean
    squares[squares <= noise] = 0.0  # e.g. two vertices at one place in every frame: no stretch, not noise
    return mean, np.sqrt(squares, out=squares)


def motion_affinity(mean: np.ndarray, std: np.ndarray, neighbours: int = 7) -> np.ndarray:
    """Affinity of every pair of samples from how much their distance changes over time.

    With the pair statistics of :func:`pair_motion` (mean distance mu_ij, standard deviation
    sigma_ij over frames) the exact form used is

        r_ij   = sigma_ij / mu_ij                       (relative stretch, dimensionless)
        rho_i  = max(r of sample i to its ``neighbours``-th most similar sample, SCALE_FLOOR * mean(r))
        a_ij   = exp(-r_ij^2 / (rho_i * rho_j))

    Why: Eq. (1) of the paper, a_ij = exp(-sigma_ij / rho^2), leaves rho loose and mixes units.
    Dividing sigma by the mean distance makes the measure scale-free and fair to far pairs
    (a joint turning by some angle changes a pair's distance in proportion to its lever
    arm, so raw sigma calls far pairs on the same two bones less alike than near ones).
    One global rho either merges everything (a_ij near 1) or breaks rigid parts into separate
    graph components; the local scale of Zelnik-Manor and Perona (2004) adapts to how much each
    region moves, keeps the eigenproblem well conditioned, and gives a clear eigengap. The
    floor keeps perfectly rigid parts (r = 0 within them) finite.

    Parameters
    ----------
    mean, std : (L*(L-1)/2,) float
        Condensed pair statistics, scene units.
    neighbours : int
        Which most-similar sample sets each local scale (Zelnik-Manor and Perona use 7).

    Returns
    -------
    (L, L) float in 0..1, symmetric, ones on the diagonal
    """
    r = squareform(std / np.maximum(mean, 1e-300))
    n = len(r)
    kth = np.partition(r, min(neighbours, n - 1), axis=1)[:, min(neighbours, n - 1)]  # column 0 is self
    rho = np.maximum(kth, SCALE_FLOOR * r.sum() / max(n * (n - 1), 1))
    r *= r
    r /= rho[:, None]
    r /= rho[None, :]
    np.negative(r, out=r)
    return np.exp(r, out=r)


# ----------------------------------------------------------------------------- spectral clustering

def spectrum(affinity: np.ndarray, m: int, seed: int = 0):
    """The ``m`` largest eigenpairs of L = D^-1/2 A D^-1/2 (zero diagonal), after Ng, Jordan and Weiss (2002).

    Parameters
    ----------
    affinity : (L, L) float, symmetric, values in 0..1
    m : int, 1..L
    seed : int
        Seeds the eigensolver's start vector.

    Returns
    -------
    values : (m,) float, descending
    vectors : (L, m) float, the eigenvectors in the same order
    """
    a = affinity.copy()
    np.fill_diagonal(a, 0.0)
    inv = 1.0 / np.sqrt(np.maximum(a.sum(axis=1), 1e-300))
    a *= inv[:, None]
    a *= inv[None, :]
    n = len(a)
    vals = None
    if m < n - 1:
        try:
            vals, vecs = eigsh(a, k=m, which="LA", v0=np.random.default_rng(seed).uniform(-1, 1, n))
        except ArpackNoConvergence:  # nearly repeated eigenvalues (very well separated clusters)
            pass
    if vals is None:
        vals, vecs = scipy.linalg.eigh(a, subset_by_index=[n - m, n - 1])
    order = np.argsort(vals)[::-1]
    return vals[order], vecs[:, order]


def eigengap(values: np.ndarray) -> int:
    """The cluster count after which the descending eigenvalues ``values`` (m,) drop most (2..m-1)."""
    gaps = values[1:-1] - values[2:]  # gaps[i]: drop after eigenvalue i + 2
    return int(np.argmax(gaps)) + 2 if len(gaps) else min(2, len(values))


def spectral_clusters(vectors: np.ndarray, k: int, seed: int = 0) -> np.ndarray:
    """k-means of the spectral embedding: the first ``k`` eigenvectors (L, m) as rows, scaled to unit length.

    Returns
    -------
    (L,) int labels 0..k-1
    """
    y = vectors[:, :k].copy()
    y /= np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-300)
    return KMeans(n_clusters=k, n_init=4, random_state=seed).fit(y).labels_


# ----------------------------------------------------------------------------- triangles to patches

def faces_from_samples(faces: np.ndarray, nearest: np.ndarray, distance: np.ndarray, samples: np.ndarray,
                       sample_labels: np.ndarray) -> np.ndarray:
    """Label every triangle with the cluster of its geodesically nearest samples.

    A triangle takes the label of a majority of its corners, or of its nearest corner when all
    three differ.

    Parameters
    ----------
    faces : (T, 3) int
    nearest : (V,) int
        The geodesically nearest sample vertex of every vertex (multi-source Dijkstra), -1 if none.
    distance : (V,) float
        The geodesic distance to it, scene units.
    samples : (L,) int
    sample_labels : (L,) int

    Returns
    -------
    (T,) int64 labels
    """
    label_of = np.zeros(len(nearest), np.int64)
    label_of[samples] = sample_labels
    corner = label_of[np.maximum(nearest, 0)][faces]  # a component without samples gets label 0; it is split off
    closest = corner[np.arange(len(faces)), np.argmin(distance[faces], axis=1)]
    return np.where(corner[:, 0] == corner[:, 1], corner[:, 0],
                    np.where(corner[:, 2] == corner[:, 1], corner[:, 1],
                             np.where(corner[:, 0] == corner[:, 2], corner[:, 0], closest)))


def _fold(adjacency: sp.csr_matrix, piece: np.ndarray, patch: np.ndarray, cost) -> np.ndarray:
    """Labels where every piece without a patch has joined the neighbouring patch its triangles cost least in.

    Parameters
    ----------
    adjacency : (T, T) sparse, the face adjacency
    piece : (T,) int, the edge-connected piece of every triangle (pieces 0..n-1)
    patch : (n,) int, the patch of every piece, -1 for pieces to fold
    cost : callable
        ``cost(t, p)``: (broadcast) cost of triangles t in patch p, e.g. a :class:`_Costs`.

    A piece joins a patch it touches (pieces touching none wait for a neighbour to join one), so
    a connected patch stays connected.

    Returns
    -------
    (T,) int64 patch of every triangle
    """
    patch = np.array(patch, np.int64)
    adj = adjacency.tocoo()
    touching = np.stack([piece[adj.row], piece[adj.col]], axis=1)
    touching = touching[touching[:, 0] != touching[:, 1]]  # one row per adjacent triangle pair across pieces
    triangles = sp.csr_matrix((np.ones(len(piece)), (piece, np.arange(len(piece)))), shape=(len(patch), len(piece)))
    while (patch < 0).any():
        touch = touching[(patch[touching[:, 0]] < 0) & (patch[touching[:, 1]] >= 0)]
        pairs = np.unique(np.stack([touch[:, 0], patch[touch[:, 1]]], axis=1), axis=0)  # (orphan, patch)
        rows = triangles[pairs[:, 0]]
        which = np.repeat(np.arange(len(pairs)), np.diff(rows.indptr))
        score = np.bincount(which, cost(rows.indices, pairs[which, 1]), minlength=len(pairs))
        pairs = pairs[np.lexsort((score, pairs[:, 0]))]
        pairs = pairs[np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]]  # best neighbour of every orphan
        patch[pairs[:, 0]] = pairs[:, 1]
    return patch[piece]


def _connect(faces: np.ndarray, adjacency: sp.csr_matrix, labels: np.ndarray, cost, groups: np.ndarray) -> np.ndarray:
    """Make every patch edge-connected within each group: keep its largest piece there, fold the rest into a neighbour.

    ``cost`` is as for :func:`_fold`; ``groups`` (T,) int are the mesh's separate pieces: a patch
    may span several, with one piece in each (when there are more of them than patches).

    Returns
    -------
    (T,) int64 labels; the same patch count
    """
    piece = face_components(faces, labels, adjacency=adjacency)
    n_pieces = piece.max() + 1
    size = np.bincount(piece, minlength=n_pieces)
    piece_label, key = np.zeros(n_pieces, np.int64), np.zeros(n_pieces, np.int64)
    piece_label[piece] = labels
    key[piece] = labels * (groups.max() + 1) + groups
    # Largest piece of every (label, group) (ties: lowest piece number).
    order = np.lexsort((-size, key))
    first = np.ones(n_pieces, bool)
    first[1:] = key[order[1:]] != key[order[:-1]]
    patch = np.full(n_pieces, -1)
    patch[order[first]] = piece_label[order[first]]
    return _fold(adjacency, piece, patch, cost)


# ----------------------------------------------------------------------------- rigid fits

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


class _Costs:
    """Fit cost of triangles under the current patches' robust rigid motions, each (vertex, patch) computed once, when asked.

    ``costs(t, p)`` with int arrays t (triangles) and p (patches), broadcast together, gives the
    squared errors of the corners of t under the best rigid motion of p, summed over frames. The
    costs asked for are kept as a sorted list of (vertex, patch) keys, so memory grows with what is
    asked (a patch boundary), not with vertices times patches (tens of thousands of pieces).
    """

    def __init__(self, motion: _Motion, faces: np.ndarray, labels: np.ndarray, previous: "_Costs" = None):
        """``labels`` (T,) int: the patch of every triangle, -1 for triangles in none.

        With ``previous`` (the costs of the same patches one refinement round earlier) the fits
        are reweighted (IRLS, Cauchy weights): a vertex whose squared error under the previous
        fit was e counts 1 / (1 + e / mean e of its patch), so a blended band between two bones
        pulls the fit less (cylinder ARI 0.90 -> 0.94; residuals of horse, lion, pdance the same
        or lower).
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
            members.data = np.where(known, 1.0 / (1.0 + error / np.maximum(mean[pairs.row], 1e-300)), 1.0)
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


# ----------------------------------------------------------------------------- merging and refinement

def _face_graph(faces: np.ndarray, points: np.ndarray) -> sp.csr_matrix:
    """(T, T) sparse float: length of the edge two triangles share (its pattern is the face adjacency).

    ``points`` is (V, 3); zero-length edges get a tiny positive length so they stay in the graph.
    """
    edges, side_edge = unique_edges(faces)
    length = np.maximum(np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1), 1e-12)
    owner = np.repeat(np.arange(len(faces)), 3)
    incidence = sp.csr_matrix((np.ones(3 * len(faces)), (owner, side_edge.ravel())))
    graph = (incidence @ sp.diags(length) @ incidence.T).tocsr()
    graph.setdiag(0.0)
    graph.eliminate_zeros()
    return graph


def _pieces(analysis, labels: np.ndarray, min_faces: float, k: int) -> np.ndarray:
    """The edge-connected pieces of clusters as patches, small ones folded into a neighbour.

    A piece of ``labels`` (T,) int stays a patch if it has at least ``min_faces`` triangles, is
    among the ``k`` largest, or is the largest on its separate part of the mesh; every other
    piece joins the neighbouring patch whose rigid motion fits it best (:func:`_fold`).

    Returns
    -------
    (T,) int64 labels 0..n-1, every patch edge-connected
    """
    piece = face_components(analysis.faces, labels, adjacency=analysis.graph)
    size = np.bincount(piece)
    part = np.zeros(len(size), np.int64)
    part[piece] = analysis.components
    order = np.lexsort((-size, part))
    big = (size >= min_faces) | (np.argsort(np.argsort(-size, kind="stable")) < k)
    big[order[np.r_[True, part[order[1:]] != part[order[:-1]]]]] = True
    patch = np.where(big, np.cumsum(big) - 1, -1)
    return _fold(analysis.graph, piece, patch, _Costs(analysis.motion, analysis.faces, patch[piece]))


def _near_pieces(points: np.ndarray, components: np.ndarray, neighbours: int = 8) -> np.ndarray:
    """(E, 2) int: pairs of vertices of different separate pieces that are near each other, joining every piece.

    Every vertex is paired with the nearest of its ``neighbours`` nearest vertices (``points`` (V, 3)) that lies
    on another piece (``components`` (V,) int, -1 for a vertex of none). Groups of pieces those pairs leave
    apart are then joined, each to the group whose centroid is nearest its own, by the vertex of each nearest
    the other's centroid, until all are one (Boruvka's rounds: at least halving the groups each time).
    """
    used = np.flatnonzero(components >= 0)
    _, near = cKDTree(points[used]).query(points[used], k=min(neighbours + 1, len(used)))
    near = used[near.reshape(len(used), -1)]
    other = components[near] != components[used, None]
    first = np.argmax(other, axis=1)
    hit = other[np.arange(len(used)), first]
    pairs = [np.stack([used[hit], near[hit, first[hit]]], axis=1)]
    n = int(components.max()) + 1
    while True:
        linked = np.concatenate(pairs)
        graph = sp.csr_matrix((np.ones(len(linked)), (components[linked[:, 0]], components[linked[:, 1]])),
                              shape=(n, n))
        count, group = connected_components(graph, directed=False)
        if count == 1:
            return linked
        of = group[components[used]]
        centre = np.stack([np.bincount(of, points[used, i], count) for i in range(3)], axis=1)
        centre /= np.bincount(of, minlength=count)[:, None]
        partner = cKDTree(centre).query(centre, k=2)[1][:, 1]
        gap = np.linalg.norm(points[used] - centre[partner[of]], axis=1)
        order = np.lexsort((gap, of))
        closest = used[order[np.r_[True, of[order[1:]] != of[order[:-1]]]]]  # each group's vertex nearest its partner
        pairs.append(np.stack([closest, closest[partner]], axis=1))


def _links(anim, pieces: np.ndarray) -> np.ndarray:
    """(E, 2) int: pairs of vertices that join separate pieces of ``anim``'s mesh (``pieces`` (T,) int) near each
    other (:func:`_near_pieces`), but for closed pieces that are sheets (:func:`~.cells.sheet_pieces`: a feather
    rides its own surface, in a cell of its own, and stays apart; an open piece, a triangle of a soup, has no
    thickness to tell)."""
    piece_of_vertex = np.full(anim.n_vertices, -1)
    piece_of_vertex[anim.faces] = pieces[:, None]
    near = _near_pieces(anim.positions[0], piece_of_vertex)
    edges, side = unique_edges(anim.faces)
    open_edge = np.bincount(side.ravel(), minlength=len(edges)) == 1
    opened = np.bincount(pieces, open_edge[side].any(axis=1), pieces.max() + 1) > 0
    thin = sheet_pieces(anim.faces, anim.positions, pieces) & ~opened
    return near[~(thin[piece_of_vertex[near[:, 0]]] | thin[piece_of_vertex[near[:, 1]]])]


def merge_patches(analysis, face_labels: np.ndarray, k: int) -> np.ndarray:
    """Merge patches, two at a time, until there are ``k``: each time the pair whose union moves most rigidly.

    The candidate pairs are neighbours in the face graph: patches that share an edge, or that lie on
    separate pieces of the mesh near each other (:func:`_links`: an eye and its head). Of
    those, the merge taken is the one whose union's best rigid motion (Kabsch, reference frame to every
    frame) adds least squared fit error to the two patches' own: a piece riding a neighbour's motion joins
    it, one moving on its own (a flapping feather) stays apart. Union fits come from summed moments (a
    vertex on both patches counts twice, as in :func:`rigid_residual`), so a pair costs O(N), not O(its
    vertices); the candidates wait in a heap, so memory and time grow with the pairs, not with the square
    of the patches.

    Parameters
    ----------
    analysis : MotionAnalysis
    face_labels : (T,) int, labels 0..P-1, every patch edge-connected
    k : int

    Returns
    -------
    (T,) int64 labels 0..min(P, k)-1
    """
    labels = np.asarray(face_labels, np.int64)
    n = int(labels.max()) + 1
    if n <= k:
        return labels
    faces = analysis.faces
    moments = analysis.motion.moments(_membership(faces, labels, len(analysis.motion.x0)))
    error = _fit_errors(moments)
    adj = analysis.graph.tocoo()
    pairs = [np.stack([labels[adj.row], labels[adj.col]], axis=1)]
    pairs = np.unique(np.sort(np.concatenate(pairs), axis=1), axis=0)
    pairs = pairs[pairs[:, 0] != pairs[:, 1]]
    neighbours = [set() for _ in range(n)]
    for a, b in pairs.tolist():
        neighbours[a].add(b)
        neighbours[b].add(a)
    alive = np.ones(n, bool)
    version = np.zeros(n, np.int64)  # bumped when a patch grows: its older heap entries are stale
    heap = []

    def price(first, second):
        """Push the merges of patches ``first[i]`` and ``second[i]`` ((m,) int, first < second) into the heap."""
        step = max(1, _Motion.CHUNK_VALUES // (9 * analysis.motion.n_frames))
        for s in range(0, len(first), step):
            i, j = first[s:s + step], second[s:s + step]
            growth = _fit_errors(moments.take(i) + moments.take(j)) - error[i] - error[j]
            for a, b, g in zip(i.tolist(), j.tolist(), growth.tolist()):
                heapq.heappush(heap, (g, a, b, version[a], version[b]))

    price(pairs[:, 0], pairs[:, 1])
    parent = np.arange(n)
    for _ in range(n - k):  # a loop over merges
        while heap and not (alive[heap[0][1]] and alive[heap[0][2]] and heap[0][3] == version[heap[0][1]]
                            and heap[0][4] == version[heap[0][2]]):
            heapq.heappop(heap)  # a merged patch, or an old price
        if not heap:
            break
        growth, p, q, _, _ = heapq.heappop(heap)
        error[p] += error[q] + growth
        for a in moments:
            a[p] += a[q]
        for r in neighbours[q]:
            neighbours[r].discard(q)
            if r != p:
                neighbours[r].add(p)
        neighbours[p] |= neighbours[q]
        neighbours[p] -= {p, q}
        neighbours[q] = set()
        alive[q] = False
        parent[q] = p
        version[p] += 1
        others = np.array(sorted(neighbours[p]), np.int64)
        price(np.minimum(p, others), np.maximum(p, others))
    while not np.array_equal(parent, parent[parent]):  # each patch to the one it finally merged into
        parent = parent[parent]
    return np.unique(parent[labels], return_inverse=True)[1].astype(np.int64)


def _neighbour_table(graph: sp.csr_matrix):
    """Edge neighbours of every triangle as padded arrays.

    Returns
    -------
    neighbours : (T, D) int, -1 where a triangle has fewer than D (the largest degree)
    weights : (T, D) float, the shared edge length, 0 in padding
    """
    deg = np.diff(graph.indptr)
    shape = (graph.shape[0], max(int(deg.max(initial=0)), 1))
    neighbours, weights = np.full(shape, -1, np.int64), np.zeros(shape)
    rows = np.repeat(np.arange(graph.shape[0]), deg)
    cols = np.arange(len(rows)) - graph.indptr[rows]
    neighbours[rows, cols] = graph.indices
    weights[rows, cols] = graph.data
    return neighbours, weights


def _relabel_boundary(neighbours: np.ndarray, weights: np.ndarray, labels: np.ndarray, cost,
                      penalty: float, priority: np.ndarray, min_faces: int = 1, max_passes: int = 50) -> int:
    """Move triangles to a neighbouring patch while that lowers data cost + boundary length (in place).

    Energy: ``sum_t cost(t, label_t) + penalty * (length of the edges between patches)``, with
    ``cost`` a :class:`_Costs`. Each pass, every boundary triangle finds its best label among
    its own and its neighbours'; of the triangles that gain, those whose ``priority`` beats
    every gaining neighbour move together (an independent set, so the energy strictly falls).
    Moves that would leave a patch with fewer than ``min_faces`` triangles are dropped. After
    the first pass only triangles that wanted to move or touch one that moved are looked at
    (no other one's choice can have changed).

    Returns
    -------
    int, number of moves made
    """
    valid = neighbours >= 0
    safe = np.maximum(neighbours, 0)
    k = int(labels.max()) + 1
    moves = 0
    t = np.arange(len(labels))  # triangles whose best move may have changed
    for _ in range(max_passes):
        near, ok = labels[safe[t]], valid[t]
        t = t[(ok & (near != labels[t, None])).any(axis=1)]  # on a boundary
        near, w, own, ok = labels[safe[t]], weights[t], labels[t], valid[t]
        near = np.where(ok, near, -1)
        total = w.sum(axis=1)
        # Length of the triangle's edges shared with neighbours in each candidate's patch.
        inside = ((near[:, :, None] == near[:, None, :]) * w[:, None, :]).sum(axis=2)
        cand_energy = np.where(ok, cost(t[:, None], np.where(ok, near, own[:, None])) + penalty * (total[:, None] - inside),
                               np.inf)
        own_energy = cost(t, own) + penalty * (total - (w * (near == own[:, None])).sum(axis=1))
        best = np.argmin(cand_energy, axis=1)
        gain = own_energy - cand_energy[np.arange(len(t)), best]
        want = gain > 1e-12 * np.abs(own_energy)
        if not want.any():
            break
        rank = np.full(len(labels), -1)
        rank[t[want]] = priority[t[want]]
        rival = np.where(ok, rank[safe[t]], -1).max(axis=1)
        pick = want & (rank[t] > rival)
        go, target = t[pick], near[pick, best[pick]]
        # Drop every move out of a patch that would end up too small.
        left = np.bincount(labels, minlength=k) - np.bincount(labels[go], minlength=k)
        keep = left[labels[go]] >= min_faces
        go, target = go[keep], target[keep]
        if len(go) == 0:
            break
        labels[go] = target
        moves += len(go)
        # Only a triangle that wanted to move or whose neighbour moved can want to now.
        t = np.union1d(t[want], safe[go][valid[go]])
    return moves


def refine_patches(analysis, face_labels: np.ndarray, n_iter: int, smoothness: float, min_share: float,
                   seed: int) -> np.ndarray:
    """Lower the rigid-fit residual of a segmentation while keeping every patch edge-connected.

    Alternates (1) the best rigid motion of every patch from the reference frame to every frame
    (Kabsch) with (2) moving boundary triangles to the neighbouring patch whose motions fit
    their corners better, under a boundary-length smoothness term, then (3) folding any piece
    cut off from its patch into the neighbour that fits it best. Stops when no triangle moves.

    Parameters
    ----------
    analysis : MotionAnalysis
        Of the animation (its motion, face graph and separate pieces).
    face_labels : (T,) int, labels 0..k-1, every patch edge-connected (or one piece per separate piece of the mesh)
    n_iter : int
        Most fit/relabel rounds.
    smoothness : float
        Price of patch boundary: a mean edge length of it costs this fraction of the mean fit
        cost of a triangle (squared error of its corners summed over frames); 0 ignores it.
    min_share : float
        Moves never shrink a patch below this fraction of the mean patch size (a patch the
        others' motion explains as well would otherwise dwindle to a sliver).
    seed : int
        Orders simultaneous moves.

    Returns
    -------
    (T,) int64 labels 0..k-1 (a patch is never emptied, nor a new one created)
    """
    faces, graph = analysis.faces, analysis.graph
    labels = np.asarray(face_labels, np.int64).copy()
    neighbours, weights = _neighbour_table(graph)
    mean_edge = graph.data.mean() if graph.nnz else 1.0  # mean length of the edges between triangles
    priority = np.random.default_rng(seed).permutation(len(labels))
    min_faces = max(1, int(min_share * len(labels) / (labels.max() + 1)))
    every = np.arange(len(labels))
    cost = None
    for _ in range(n_iter):
        cost = _Costs(analysis.motion, faces, labels, cost)
        penalty = smoothness * cost(every, labels).mean() / max(mean_edge, 1e-300)
        if _relabel_boundary(neighbours, weights, labels, cost, penalty, priority, min_faces) == 0:
            break
        labels = _connect(faces, graph, labels, cost, analysis.components)
    return labels


# ----------------------------------------------------------------------------- the stage

def parse_k(text: str):
    """A ``-k`` command-line value: ``"auto"``, or an integer (its range is checked by :func:`segment`)."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise InputError(f"-k must be an integer or 'auto', got {text!r}") from None


def _check_k(k):
    if isinstance(k, str) and k == "auto":
        return None
    if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
        raise InputError(f"k must be a positive integer or 'auto', got {k!r}")
    if k < 1:
        raise InputError(f"k must be at least 1, got {k}")
    return int(k)


@dataclass
class MotionAnalysis:
    """What :func:`segment` computes before it knows k (steps 1-3 up to the eigenvectors), to re-segment at another k.

    Attributes
    ----------
    key : tuple
        What it was made from: a digest of the faces and positions, the sample count, seed,
        reference frame and affinity neighbours. :func:`segment` reuses it only for the same key.
    faces : (T, 3) int
    samples : (L,) int, the sample vertices
    affinity : (L, L) float, see :func:`motion_affinity`
    nearest : (V,) int, the geodesically nearest sample of every vertex (-1: none on its piece)
    distance : (V,) float, the geodesic distance to it, scene units
    graph : (T, T) sparse float, shared edge lengths of triangles (:func:`_face_graph`) in the reference pose
    components : (T,) int, the separate piece of the mesh of every triangle, near pieces joined (:func:`_links`)
    motion : _Motion, the frames ready for rigid fits
    kmeans_seed : int
    spectra : dict
        ``m`` -> (values (m,), vectors (L, m)) of :func:`spectrum`, filled as needed.
    """

    key: tuple
    faces: np.ndarray
    samples: np.ndarray
    affinity: np.ndarray
    nearest: np.ndarray
    distance: np.ndarray
    graph: sp.csr_matrix
    components: np.ndarray
    motion: _Motion
    kmeans_seed: int
    spectra: dict = field(default_factory=dict)

    def spectrum(self, m: int):
        """The ``m`` largest eigenpairs of the normalised affinity (computed once per m)."""
        if m not in self.spectra:
            self.spectra[m] = spectrum(self.affinity, m, self.key[2])
        return self.spectra[m]


def _key(anim, n_samples, seed, reference_frame, neighbours) -> tuple:
    """:attr:`MotionAnalysis.key`: a digest of ``anim``'s faces (T, 3) and positions (N, V, 3), and the parameters."""
    digest = hashlib.blake2b(memoryview(anim.faces).cast("B"), digest_size=16)  # C-contiguous, as MeshAnimation keeps them
    digest.update(memoryview(anim.positions).cast("B"))
    return digest.hexdigest(), int(n_samples), int(seed), int(reference_frame), int(neighbours)


def analyse_motion(anim, n_samples: int = DEFAULTS.samples, seed: int = DEFAULTS.seed, reference_frame: int = 0,
                   neighbours: int = 7) -> MotionAnalysis:
    """The k-independent part of :func:`segment`: samples, motion affinity, nearest samples, face graph.

    Parameters are those of :func:`segment`. Raises InputError for a bad ``reference_frame``, fewer
    than 2 samples, or an animation without motion (every frame a rigid motion of the reference frame).
    """
    if not 0 <= reference_frame < anim.n_frames:
        raise InputError(f"reference frame {reference_frame} is outside 0..{anim.n_frames - 1}")
    if int(n_samples) < 2:
        raise InputError(f"need at least 2 samples, got {n_samples}")
    points = anim.positions[reference_frame]
    edge_graph, graph = edge_length_graph(anim.faces, points), _face_graph(anim.faces, points)
    pieces = face_components(anim.faces, adjacency=graph)
    if pieces.max() > 0:  # near pieces are neighbours: an eye of its head, each triangle of a soup of the next
        links = _links(anim, pieces)
        length = np.maximum(np.linalg.norm(points[links[:, 0]] - points[links[:, 1]], axis=1), 1e-12)
        edge_graph = edge_graph + sp.csr_matrix((np.r_[length, length], (np.r_[links[:, 0], links[:, 1]],
                                                                         np.r_[links[:, 1], links[:, 0]])),
                                                shape=edge_graph.shape)
        face_of = np.zeros(anim.n_vertices, np.int64)
        face_of[anim.faces] = np.arange(anim.n_faces)[:, None]
        a, b = face_of[links[:, 0]], face_of[links[:, 1]]  # a link joins a triangle of each end, sharing no side
        graph = (graph + sp.csr_matrix((np.full(2 * len(a), 1e-12), (np.r_[a, b], np.r_[b, a])), shape=graph.shape)).tocsr()
    samples = sample_vertices(anim.faces, points, n_samples, seed, edge_graph)
    mean, std = pair_motion(anim.positions, samples)
    if std.max(initial=0.0) <= RIGID_TOLERANCE * anim.diagonal(reference_frame):
        raise InputError(f"{anim.name}: no motion to segment (every frame is a rigid motion of frame "
                         f"{reference_frame})")
    distance, _, nearest = dijkstra(edge_graph, indices=samples, min_only=True, return_predecessors=True)
    rng = np.random.default_rng(seed)
    rng.uniform(size=len(samples))  # the eigensolver's start vector, drawn by spectrum() from the same seed
    return MotionAnalysis(_key(anim, n_samples, seed, reference_frame, neighbours), anim.faces, samples,
                          motion_affinity(mean, std, neighbours), nearest, distance, graph,
                          face_components(anim.faces, adjacency=graph), _Motion(anim.positions, reference_frame),
                          int(rng.integers(2**31)))


def segment(anim, k=DEFAULTS.k, n_samples: int = DEFAULTS.samples, seed: int = DEFAULTS.seed, reference_frame: int = 0,
            refine: bool = True, neighbours: int = 7, max_k: int = 40, oversegment: float = 1.5, min_patch: float = 0.2,
            smoothness: float = 0.25,
            min_share: float = 0.25, n_iter: int = 6, analysis: MotionAnalysis = None) -> Segmentation:
    """Split an animated mesh into exactly k edge-connected patches that each move almost rigidly.

    Parameters
    ----------
    anim : MeshAnimation
    k : int or "auto"
        Wanted patch count, 1..L; ``"auto"`` lets the eigengap choose (2..max_k).
    n_samples : int
        Sample vertices L whose motion is clustered (clipped to the vertices in use).
    seed : int
        Seeds sampling, the eigensolver, k-means and the order of simultaneous moves.
    reference_frame : int
        Pose the samples are spread over and the rigid fits start from.
    refine : bool
        Run :func:`refine_patches` (beyond the paper) after the clustering.
    neighbours : int
        Local scale of the affinity, see :func:`motion_affinity`.
    max_k : int
        Largest count ``"auto"`` may pick.
    oversegment : float
        Clusters per patch: k-means makes ``oversegment * k`` clusters, and :func:`merge_patches`
        joins their pieces by rigidity down to k. 1.5 was chosen on the horse (k = 17, 35),
        lion, pdance (k = 11, 17), the creature and the cylinder, seeds 0-1, against 1 and 2:
        the residual is 9% lower on lion, half on pdance at k = 11, about the same elsewhere.
    min_patch : float
        Pieces of a cluster with at least this fraction of the mean patch size (triangles / k),
        and the k largest, are patches that :func:`merge_patches` may merge; smaller pieces are
        folded into the neighbour that fits their motion best. 0.2 and 6 rounds (``n_iter``)
        were chosen on the horse (k = 17, 25, 35), lion, pdance, the creature and the cylinder,
        seeds 0-2: 0.2 gave the lowest mean residual of 0, 0.1, 0.2, 0.3 and 0.5; 10 rounds
        lower it by about 1% for 40% more time (a new k on the slider).
    smoothness, min_share, n_iter : float, float, int
        Passed to :func:`refine_patches`.
    analysis : MotionAnalysis, optional
        ``Segmentation.analysis`` of an earlier call: reused when it was made from the same
        animation, ``n_samples``, ``seed``, ``reference_frame`` and ``neighbours`` (a new k then
        costs only the clustering, merging and refinement), else made afresh.

    Returns
    -------
    Segmentation
        Exactly k patches (the eigengap's choice for "auto"), each edge-connected on each separate
        piece of the mesh it covers; when the mesh has more separate pieces than k, patches gather the
        pieces near them and an :class:`InputWarning` says so.

    Raises
    ------
    InputError
        For a bad ``k`` (not 'auto' or a positive integer, or more than the samples), a bad
        ``reference_frame``, or an animation without motion (every frame a rigid motion of the
        reference frame, so there is nothing to segment).
    """
    # One thread for BLAS and OpenMP: the matrices are small, and waiting workers on a busy
    # machine (or inside Blender) cost more than they save.
    with threadpool_limits(1):
        requested = _check_k(k)
        if analysis is None or analysis.key != _key(anim, n_samples, seed, reference_frame, neighbours):
            analysis = analyse_motion(anim, n_samples, seed, reference_frame, neighbours)
        n = len(analysis.samples)
        if requested is not None and requested > n:
            raise InputError(f"k={requested} is more than the {n} sample vertices "
                             f"(use a smaller k or more samples)")
        # One spectrum for every k up to max_k (a new k then needs no eigensolver run).
        values, vectors = analysis.spectrum(min(max(round(oversegment * max(max_k, requested or 0)), max_k + 1), n))
        k_used = requested or eigengap(values[:max_k + 1])
        sample_labels = spectral_clusters(vectors, min(max(round(oversegment * k_used), k_used), n),
                                          analysis.kmeans_seed)
        labels = faces_from_samples(anim.faces, analysis.nearest, analysis.distance, analysis.samples, sample_labels)
        labels = _pieces(analysis, labels, min_patch * anim.n_faces / k_used, k_used)
        labels = merge_patches(analysis, labels, k_used)
        if refine:
            labels = refine_patches(analysis, labels, n_iter, smoothness, min_share, seed)
        pieces = int(face_components(anim.faces).max()) + 1
        if pieces > k_used:
            split = disconnected_patches(anim.faces, labels)
            warnings.warn(f"{anim.name} has {pieces} separate pieces, more than k={k_used}: "
                          f"{split} patch{'es' * (split > 1)} gather{'s' * (split == 1)} several", InputWarning,
                          stacklevel=2)
        return Segmentation(face_labels=labels.astype(np.int32), k=int(labels.max()) + 1,
                            requested_k=requested, eigengap_k=None if requested is not None else k_used,
                            sample_vertices=analysis.samples, analysis=analysis)


# ----------------------------------------------------------------------------- reporting

def disconnected_patches(faces: np.ndarray, face_labels: np.ndarray, adjacency: sp.spmatrix = None) -> int:
    """Number of patches that are not edge-connected (made of two or more pieces).

    Parameters
    ----------
    faces : (T, 3) int
    face_labels : (T,) int
    adjacency : (T, T) sparse, optional
        The face adjacency of ``faces``, if at hand (see :func:`~animcollage.mesh.face_components`).
    """
    labels = np.asarray(face_labels)
    piece = face_components(faces, labels, adjacency=adjacency)
    pairs = np.unique(np.stack([labels, piece], axis=1), axis=0)
    return int((np.bincount(pairs[:, 0] - pairs[:, 0].min()) > 1).sum())


#: Distinct base colours (RGB, 0..1) for :func:`patch_palette`.
PALETTE = np.array([
    (0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812), (1.000, 0.859, 0.341), (0.400, 0.400, 0.400), (0.620, 0.855, 0.898),
])


def patch_palette(faces: np.ndarray, face_labels: np.ndarray, seed: int = 0) -> np.ndarray:
    """A colour per patch, neighbouring patches always different (for display).

    Greedy graph colouring of the patch adjacency graph (most neighbours first, ties by label)
    over :data:`PALETTE`, whose order ``seed`` shuffles. Should a patch need more colours than
    the palette has, darker copies of it follow. The same input always gives the same colours.

    Parameters
    ----------
    faces : (T, 3) int
    face_labels : (T,) int, labels 0..k-1
    seed : int

    Returns
    -------
    (k, 4) float RGBA in 0..1, alpha 1
    """
    labels = np.asarray(face_labels)
    k = int(labels.max()) + 1
    adj = face_adjacency(faces).tocoo()
    a, b = labels[adj.row], labels[adj.col]
    cross = a != b
    graph = sp.csr_matrix((np.ones(cross.sum(), bool), (a[cross], b[cross])), shape=(k, k))
    degree = np.diff(graph.indptr)
    colour = np.full(k, -1)
    for p in np.lexsort((np.arange(k), -degree)):  # a loop over patches, not triangles
        taken = colour[graph.indices[graph.indptr[p]:graph.indptr[p + 1]]]
        free = np.ones(len(taken) + 1, bool)
        free[taken[(taken >= 0) & (taken <= len(taken))]] = False
        colour[p] = np.argmax(free)
    base = PALETTE[np.random.default_rng(seed).permutation(len(PALETTE))]
    rgb = base[colour % len(base)] * (0.6 ** (colour // len(base)))[:, None]
    return np.concatenate([rgb, np.ones((k, 1))], axis=1)
