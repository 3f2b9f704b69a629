"""Motion analysis and spectral clustering (paper Sect. 4): samples, their motion affinity, Ng-Jordan-Weiss.

Geodesic farthest-point sampling of the reference pose, the mean and standard deviation over
time of every sample pair's distance (streamed over frames), a locally scaled affinity, the
eigenvectors of its normalised form, the eigengap, and k-means of the spectral embedding.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import ArpackNoConvergence, eigsh
from scipy.spatial.distance import pdist, squareform
from sklearn.cluster import KMeans

from ..mesh import edge_length_graph

#: Smallest local affinity scale, as a fraction of the mean relative stretch (see motion_affinity).
SCALE_FLOOR = 0.1


def sample_vertices(faces: np.ndarray, points: np.ndarray, n_samples: int, seed: int,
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


def pair_motion(positions, samples: np.ndarray):
    """Mean and standard deviation over time of the distance between every pair of samples.

    The distances of every frame are summed in two threads, each over half of the frames
    (scipy's ``pdist`` releases the GIL; the halves are fixed, so the sums do not depend on the
    core count); the sums of their squares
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


def motion_affinity(mean: np.ndarray, std: np.ndarray, neighbours: int) -> np.ndarray:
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


def spectrum(affinity: np.ndarray, m: int, seed: int):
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


def spectral_clusters(vectors: np.ndarray, k: int, seed: int) -> np.ndarray:
    """k-means of the spectral embedding: the first ``k`` eigenvectors (L, m) as rows, scaled to unit length.

    Returns
    -------
    (L,) int labels 0..k-1
    """
    y = vectors[:, :k].copy()
    y /= np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-300)
    return KMeans(n_clusters=k, n_init=4, random_state=seed).fit(y).labels_
