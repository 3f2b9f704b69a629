"""Rigid segmentation (paper Sect. 4): spectral clustering of motion into connected, near-rigid patches.

Pipeline of :func:`segment`:

1. ``L`` samples spread evenly over the reference pose by geodesic farthest-point sampling.
2. Motion affinity of every pair of samples, streamed over frames (running sums, O(L^2) memory).
3. Spectral clustering after Ng, Jordan and Weiss; ``k="auto"`` takes the largest eigengap.
4. Triangles take the cluster of their geodesically nearest sample (multi-source Dijkstra);
   patches that are not edge-connected are split, slivers folded into a neighbour.
5. Beyond the paper: alternate per-patch, per-frame rigid fits (Kabsch) with reassignment of
   boundary triangles to the neighbouring patch whose motion explains them better, under a
   boundary-length smoothness term, keeping every patch edge-connected.
"""

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.sparse.linalg import ArpackNoConvergence, eigsh
from scipy.spatial.distance import pdist, squareform
from sklearn.cluster import KMeans
from threadpoolctl import threadpool_limits

from .errors import InputError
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
        Patch of every triangle, 0..k-1; every patch is edge-connected.
    k : int
        Final patch count, after splitting disconnected patches and folding slivers.
    requested_k : int or None
        The k that was asked for; None for ``"auto"``.
    eigengap_k : int or None
        The cluster count chosen by the eigengap when ``k="auto"``, else None.
    sample_vertices : (L,) int
        The vertices whose motion was clustered.
    """

    face_labels: np.ndarray
    k: int
    requested_k: int | None
    eigengap_k: int | None
    sample_vertices: np.ndarray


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

    Streams over frames, keeping running sums of the distances and of their squares
    (float64; the variance of a pair is then exact to about 1e-8 of its distance), so memory
    is O(L^2) whatever the number of frames.

    Parameters
    ----------
    positions : (N, V, 3) float, or any sequence of N (V, 3) frames
    samples : (L,) int

    Returns
    -------
    mean, std : (L*(L-1)/2,) float
        Condensed pair order of :func:`scipy.spatial.distance.pdist`, in scene units.
    """
    total = squares = None
    n = 0
    for n, frame in enumerate(positions, start=1):
        d = pdist(np.asarray(frame, np.float64)[samples])
        if total is None:
            total, squares = d.copy(), d * d
        else:
            total += d
            d *= d
            squares += d
    mean = total / n
    squares /= n
    squares -= mean * mean
    return mean, np.sqrt(np.maximum(squares, 0.0, out=squares), out=squares)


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

def spectral_clusters(affinity: np.ndarray, k, seed: int = 0, max_k: int = 40):
    """Spectral clustering after Ng, Jordan and Weiss (2002).

    L = D^-1/2 A D^-1/2 (zero diagonal), its k largest eigenvectors (``eigsh``) as rows of an
    embedding, rows scaled to unit length, then seeded k-means.

    Parameters
    ----------
    affinity : (L, L) float, symmetric, values in 0..1
    k : int or "auto"
        Cluster count; ``"auto"`` takes the k in 2..max_k after which the eigenvalues drop most.
    seed : int
        Seeds the eigensolver start vector and k-means.
    max_k : int
        Largest k the eigengap may choose.

    Returns
    -------
    labels : (L,) int, 0..k-1
    k : int
        The count used (the eigengap's choice for ``"auto"``).
    """
    rng = np.random.default_rng(seed)
    a = affinity.copy()
    np.fill_diagonal(a, 0.0)
    inv = 1.0 / np.sqrt(np.maximum(a.sum(axis=1), 1e-300))
    a *= inv[:, None]
    a *= inv[None, :]
    n = len(a)
    auto = k == "auto"
    m = min(max_k + 1, n) if auto else int(k)
    v0 = rng.uniform(-1, 1, n)
    vals = None
    if m < n - 1:
        try:
            vals, vecs = eigsh(a, k=m, which="LA", v0=v0)
        except ArpackNoConvergence:  # nearly repeated eigenvalues (very well separated clusters)
            pass
    if vals is None:
        vals, vecs = scipy.linalg.eigh(a, subset_by_index=[n - m, n - 1])
    order = np.argsort(vals)[::-1]
    vals, vecs = vals[order], vecs[:, order]
    if auto:
        gaps = vals[1:-1] - vals[2:]  # gaps[i]: drop after eigenvalue i + 2
        k = int(np.argmax(gaps)) + 2 if len(gaps) else min(2, n)
    y = vecs[:, :k]
    y /= np.maximum(np.linalg.norm(y, axis=1, keepdims=True), 1e-300)
    km = KMeans(n_clusters=k, n_init=4, random_state=int(rng.integers(2**31))).fit(y)
    return km.labels_, k


# ----------------------------------------------------------------------------- triangles to patches

def faces_from_samples(faces: np.ndarray, points: np.ndarray, samples: np.ndarray,
                       sample_labels: np.ndarray, graph: sp.csr_matrix = None) -> np.ndarray:
    """Label every triangle with the cluster of its geodesically nearest samples.

    Multi-source Dijkstra over the edge graph of ``points`` gives each vertex its nearest
    sample; a triangle takes the label of a majority of its corners, or of its nearest corner
    when all three differ.

    Parameters
    ----------
    faces : (T, 3) int
    points : (V, 3) float, the reference pose
    samples : (L,) int
    sample_labels : (L,) int
    graph : (V, V) sparse, optional
        :func:`~animcollage.mesh.edge_length_graph` of ``faces`` and ``points``, if at hand.

    Returns
    -------
    (T,) int64 labels
    """
    if graph is None:
        graph = edge_length_graph(faces, points)
    dist, _, source = dijkstra(graph, indices=samples, min_only=True, return_predecessors=True)
    label_of = np.zeros(len(points), np.int64)
    label_of[samples] = sample_labels
    corner = label_of[np.maximum(source, 0)][faces]  # a component without samples gets label 0; _connect splits it off
    nearest = corner[np.arange(len(faces)), np.argmin(dist[faces], axis=1)]
    return np.where(corner[:, 0] == corner[:, 1], corner[:, 0],
                    np.where(corner[:, 2] == corner[:, 1], corner[:, 1],
                             np.where(corner[:, 0] == corner[:, 2], corner[:, 0], nearest)))


def _connect(faces: np.ndarray, adjacency: sp.csr_matrix, labels: np.ndarray, cost: np.ndarray = None,
             min_faces: float = np.inf) -> np.ndarray:
    """Make every patch edge-connected: split it into pieces, keep big pieces, fold the rest into a neighbour.

    Each label keeps its largest piece; other pieces with at least ``min_faces`` triangles become
    patches of their own; smaller ones join the neighbouring patch that costs least (``cost``
    (T, k): cost of triangle t in patch q; without it, the neighbour sharing most edges). A
    piece joins a patch it touches, so that patch stays connected.

    Returns
    -------
    (T,) int64 labels 0..k'-1, kept pieces numbered in the order of their first triangle.
    """
    piece = face_components(faces, labels, adjacency=adjacency)
    n_pieces = piece.max() + 1
    size = np.bincount(piece, minlength=n_pieces)
    piece_label = np.zeros(n_pieces, np.int64)
    piece_label[piece] = labels
    # Largest piece of every label (ties: lowest piece number), plus pieces big enough to stand alone.
    order = np.lexsort((-size, piece_label))
    first = np.ones(n_pieces, bool)
    first[1:] = piece_label[order[1:]] != piece_label[order[:-1]]
    keep = np.zeros(n_pieces, bool)
    keep[order[first]] = True
    keep |= size >= min_faces
    new_label = np.full(n_pieces, -1)
    new_label[keep] = np.arange(keep.sum())
    source = piece_label.copy()  # the old label whose fit a piece now follows (the cost column)
    adj = adjacency.tocoo()
    touching = np.stack([piece[adj.row], piece[adj.col]], axis=1)
    touching = touching[touching[:, 0] != touching[:, 1]]  # one row per adjacent triangle pair across pieces
    piece_cost = None
    if cost is not None:
        piece_cost = sp.csr_matrix((np.ones(len(piece)), (piece, np.arange(len(piece)))),
                                   shape=(n_pieces, len(piece))) @ cost  # (pieces, k)
    while (new_label < 0).any():
        touch = touching[(new_label[touching[:, 0]] < 0) & (new_label[touching[:, 1]] >= 0)]
        if len(touch) == 0:  # orphans that touch no patch: the biggest becomes a patch
            lone = np.flatnonzero(new_label < 0)
            new_label[lone[np.argmax(size[lone])]] = new_label.max() + 1
            continue
        if piece_cost is None:
            touch, votes = np.unique(touch, axis=0, return_counts=True)
            score = -votes  # most shared edges
        else:
            score = piece_cost[touch[:, 0], source[touch[:, 1]]]
        touch = touch[np.lexsort((score, touch[:, 0]))]
        touch = touch[np.r_[True, touch[1:, 0] != touch[:-1, 0]]]  # best neighbour of every orphan
        new_label[touch[:, 0]] = new_label[touch[:, 1]]
        source[touch[:, 0]] = source[touch[:, 1]]
    return new_label[piece]


# ----------------------------------------------------------------------------- rigid fits

def _membership(faces: np.ndarray, face_labels: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(k, V) sparse 0/1: which vertices belong to each patch (a vertex shared by patches is in each)."""
    k = int(face_labels.max()) + 1
    rows = np.repeat(face_labels, 3)
    m = sp.csr_matrix((np.ones(len(rows)), (rows, faces.ravel())), shape=(k, n_vertices))
    m.data[:] = 1.0  # duplicates were summed
    return m


def _fit_terms(positions: np.ndarray, reference: int, frames: slice):
    """Per-vertex products the rigid fits of any patch are sums of, for some frames.

    Returns
    -------
    x0 : (V, 3) reference positions
    moving : (V, F*3) positions in the F frames, frame-major
    outer : (V, F*9) ``x0 x_frame^T`` of every frame, frame-major, row-major 3x3
    """
    moving = positions[frames].transpose(1, 0, 2)  # (V, F, 3)
    x0 = positions[reference]
    outer = np.einsum("vi,vfj->vfij", x0, moving)
    return x0, moving.reshape(len(x0), -1), outer.reshape(len(x0), -1)


def _rigid_fits(terms, members: sp.csr_matrix):
    """Best rigid motion (Kabsch, least squares) of every patch from the reference frame to some frames.

    Parameters
    ----------
    terms : the tuple of :func:`_fit_terms`
    members : (k, V) sparse 0/1, from :func:`_membership`

    Returns
    -------
    rotations : (k, F, 3, 3) float
        ``x_frame ≈ rotations @ x_reference + translations``.
    translations : (k, F, 3) float, scene units
    """
    x0, moving, outer = terms
    n_frames = moving.shape[1] // 3
    count = np.maximum(np.asarray(members.sum(axis=1)).ravel()[:, None], 1)  # an unused label fits nothing
    c0 = (members @ x0) / count  # (k, 3)
    c = ((members @ moving) / count).reshape(-1, n_frames, 3)  # (k, F, 3)
    h = ((members @ outer) / count).reshape(-1, n_frames, 3, 3)
    h -= c0[:, None, :, None] * c[:, :, None, :]  # cross-covariance of the centred points
    rotations = best_rotation(h)
    translations = c - np.einsum("kfij,kj->kfi", rotations, c0)
    return rotations, translations


def _vertex_costs(terms, rotations: np.ndarray, translations: np.ndarray) -> np.ndarray:
    """(V, k) float: squared fit error of every vertex under every patch's motion, summed over the frames.

    Expands sum_f |R_f x0 + t_f - x_f|^2 into matrix products, so no (V, k, F) array is formed.
    """
    x0, moving, outer = terms
    n_frames = moving.shape[1] // 3
    k = len(rotations)
    own = n_frames * np.einsum("vi,vi->v", x0, x0) + np.einsum("vi,vi->v", moving, moving)
    cost = own[:, None] + np.einsum("kfi,kfi->k", translations, translations)[None, :]
    cost += 2 * x0 @ np.einsum("kfji,kfj->ki", rotations, translations).T
    cost -= 2 * outer @ rotations.transpose(0, 1, 3, 2).reshape(k, -1).T
    cost -= 2 * moving @ translations.reshape(k, -1).T
    return np.maximum(cost, 0.0)


class _Motion:
    """An animation ready for rigid fits of patches: frames centred, fit products cached if small.

    Centring each frame changes no rigid fit error (the translation absorbs it) and keeps the
    expanded sums of :func:`_vertex_costs` accurate. Frames are handled in chunks whose
    products hold at most ``CHUNK_VALUES`` numbers (64 MB), so memory is bounded whatever N is.
    """

    CHUNK_VALUES = 1 << 23

    def __init__(self, positions: np.ndarray, reference: int = 0):
        self.positions = positions - positions.mean(axis=1, keepdims=True)
        self.reference = reference
        n_frames, n_vertices, _ = positions.shape
        step = max(1, self.CHUNK_VALUES // (12 * n_vertices))
        self.chunks = [slice(i, i + step) for i in range(0, n_frames, step)]
        self._cache = _fit_terms(self.positions, reference, self.chunks[0]) if len(self.chunks) == 1 else None

    def vertex_costs(self, members: sp.csr_matrix) -> np.ndarray:
        """(V, k) float: squared error of every vertex under every patch's best rigid motion, summed over frames."""
        cost = 0.0
        for chunk in self.chunks:
            terms = self._cache or _fit_terms(self.positions, self.reference, chunk)
            cost = cost + _vertex_costs(terms, *_rigid_fits(terms, members))
        return cost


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
    errors come from expanded float64 sums, see :func:`_vertex_costs`)
    """
    labels = np.asarray(face_labels)
    if labels.shape != (anim.n_faces,) or not np.issubdtype(labels.dtype, np.integer) or labels.min() < 0:
        raise InputError(f"face_labels must be {anim.n_faces} non-negative integers, got {labels.dtype} {labels.shape}")
    members = _membership(anim.faces, labels, anim.n_vertices)
    cost = _Motion(anim.positions).vertex_costs(members)
    pairs = members.tocoo()
    return float(np.sqrt(cost[pairs.col, pairs.row].sum() / (anim.n_frames * pairs.nnz)) / anim.diagonal(0))


# ----------------------------------------------------------------------------- refinement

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


def _relabel_boundary(neighbours: np.ndarray, weights: np.ndarray, labels: np.ndarray, cost: np.ndarray,
                      penalty: float, priority: np.ndarray, min_faces: int = 1, max_passes: int = 50) -> int:
    """Move triangles to a neighbouring patch while that lowers data cost + boundary length (in place).

    Energy: ``sum_t cost[t, label_t] + penalty * (length of the edges between patches)``. Each
    pass, every boundary triangle finds its best label among its own and its neighbours'; of
    the triangles that gain, those whose ``priority`` beats every gaining neighbour move
    together (an independent set, so the energy strictly falls). Moves that would leave a
    patch with fewer than ``min_faces`` triangles are dropped.

    Returns
    -------
    int, number of moves made
    """
    valid = neighbours >= 0
    safe = np.maximum(neighbours, 0)
    moves = 0
    for _ in range(max_passes):
        near = np.where(valid, labels[safe], -1)  # (T, D)
        t = np.flatnonzero((valid & (near != labels[:, None])).any(axis=1))  # boundary triangles
        near, w, own = near[t], weights[t], labels[t]
        total = w.sum(axis=1)
        # Length of the triangle's edges shared with neighbours in each candidate's patch.
        inside = ((near[:, :, None] == near[:, None, :]) * w[:, None, :]).sum(axis=2)
        cand_energy = np.where(valid[t], cost[t[:, None], np.maximum(near, 0)] + penalty * (total[:, None] - inside),
                               np.inf)
        own_energy = cost[t, own] + penalty * (total - (w * (near == own[:, None])).sum(axis=1))
        best = np.argmin(cand_energy, axis=1)
        gain = own_energy - cand_energy[np.arange(len(t)), best]
        want = gain > 1e-12 * np.abs(own_energy)
        if not want.any():
            break
        rank = np.full(len(labels), -1)
        rank[t[want]] = priority[t[want]]
        rival = np.where(valid[t], rank[safe[t]], -1).max(axis=1)
        pick = want & (rank[t] > rival)
        go, target = t[pick], near[pick, best[pick]]
        # Drop every move out of a patch that would end up too small.
        left = np.bincount(labels, minlength=cost.shape[1]) - np.bincount(labels[go], minlength=cost.shape[1])
        keep = left[labels[go]] >= min_faces
        go, target = go[keep], target[keep]
        if len(go) == 0:
            break
        labels[go] = target
        moves += len(go)
    return moves


def refine_patches(anim, face_labels: np.ndarray, n_iter: int = 10, smoothness: float = 0.25,
                   min_share: float = 0.25, reference_frame: int = 0, seed: int = 0,
                   graph: sp.csr_matrix = None) -> np.ndarray:
    """Lower the rigid-fit residual of a segmentation while keeping every patch edge-connected.

    Alternates (1) the best rigid motion of every patch from the reference frame to every frame
    (Kabsch) with (2) moving boundary triangles to the neighbouring patch whose motions fit
    their corners better, under a boundary-length smoothness term, then (3) folding any piece
    cut off from its patch into the neighbour that fits it best. Stops when no triangle moves.

    Parameters
    ----------
    anim : MeshAnimation
    face_labels : (T,) int, labels 0..k-1, every patch edge-connected
    n_iter : int
        Most fit/relabel rounds.
    smoothness : float
        Price of patch boundary: a mean edge length of it costs this fraction of the mean fit
        cost of a triangle (squared error of its corners summed over frames); 0 ignores it.
    min_share : float
        Moves never shrink a patch below this fraction of the mean patch size (a patch the
        others' motion explains as well would otherwise dwindle to a sliver).
    reference_frame : int
        Frame the rigid motions start from; the boundary is measured in it.
    seed : int
        Orders simultaneous moves.
    graph : (T, T) sparse, optional
        :func:`_face_graph` of the reference pose, if the caller has it.

    Returns
    -------
    (T,) int64 labels 0..k'-1 (k' <= k: a patch is never emptied, nor a new one created)
    """
    if graph is None:
        graph = _face_graph(anim.faces, anim.positions[reference_frame])
    labels = np.asarray(face_labels, np.int64).copy()
    motion = _Motion(anim.positions, reference_frame)
    neighbours, weights = _neighbour_table(graph)
    mean_edge = graph.data.mean() if graph.nnz else 1.0  # mean length of the edges between triangles
    priority = np.random.default_rng(seed).permutation(len(labels))
    min_faces = max(1, int(min_share * len(labels) / (labels.max() + 1)))
    for _ in range(n_iter):
        members = _membership(anim.faces, labels, anim.n_vertices)
        cost = motion.vertex_costs(members)[anim.faces].sum(axis=1)  # (T, k)
        penalty = smoothness * cost[np.arange(len(labels)), labels].mean() / max(mean_edge, 1e-300)
        if _relabel_boundary(neighbours, weights, labels, cost, penalty, priority, min_faces) == 0:
            break
        labels = _connect(anim.faces, graph, labels, cost)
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


def segment(anim, k=DEFAULTS.k, n_samples: int = DEFAULTS.samples, seed: int = DEFAULTS.seed, reference_frame: int = 0,
            refine: bool = True, neighbours: int = 7, max_k: int = 40, min_patch: float = 0.5,
            smoothness: float = 0.25, min_share: float = 0.25, n_iter: int = 10) -> Segmentation:
    """Split an animated mesh into edge-connected patches that each move almost rigidly.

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
    min_patch : float
        A cut-off piece of a patch becomes a patch of its own when it has at least this
        fraction of the mean patch size (triangles / k); smaller pieces (slivers) are folded
        into a neighbour.
    smoothness, min_share, n_iter : float, float, int
        Passed to :func:`refine_patches`.

    Returns
    -------
    Segmentation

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
        if not 0 <= reference_frame < anim.n_frames:
            raise InputError(f"reference frame {reference_frame} is outside 0..{anim.n_frames - 1}")
        if int(n_samples) < 2:
            raise InputError(f"need at least 2 samples, got {n_samples}")
        points = anim.positions[reference_frame]
        edge_graph = edge_length_graph(anim.faces, points)
        samples = sample_vertices(anim.faces, points, n_samples, seed, edge_graph)
        if requested is not None and requested > len(samples):
            raise InputError(f"k={requested} is more than the {len(samples)} sample vertices "
                             f"(use a smaller k or more samples)")
        mean, std = pair_motion(anim.positions, samples)
        if std.max(initial=0.0) <= RIGID_TOLERANCE * anim.diagonal(reference_frame):
            raise InputError(f"{anim.name}: no motion to segment (every frame is a rigid motion of frame "
                             f"{reference_frame})")
        sample_labels, k_used = spectral_clusters(motion_affinity(mean, std, neighbours),
                                                  "auto" if requested is None else requested, seed, max_k)
        graph = _face_graph(anim.faces, points)
        labels = faces_from_samples(anim.faces, points, samples, sample_labels, edge_graph)
        labels = _connect(anim.faces, graph, labels, min_faces=min_patch * anim.n_faces / k_used)
        if refine:
            labels = refine_patches(anim, labels, n_iter, smoothness, min_share, reference_frame, seed, graph)
        return Segmentation(face_labels=labels.astype(np.int32), k=int(labels.max()) + 1,
                            requested_k=requested, eigengap_k=None if requested is not None else k_used,
                            sample_vertices=samples)


# ----------------------------------------------------------------------------- reporting

def disconnected_patches(faces: np.ndarray, face_labels: np.ndarray) -> int:
    """Number of patches that are not edge-connected (made of two or more pieces).

    Parameters
    ----------
    faces : (T, 3) int
    face_labels : (T,) int
    """
    labels = np.asarray(face_labels)
    piece = face_components(faces, labels)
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
