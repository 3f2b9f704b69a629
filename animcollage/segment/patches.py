"""Patches from clusters (paper Sect. 4, and beyond it): triangles to samples, pieces, merges to k, refinement.

Triangles take the cluster of their geodesically nearest samples; every edge-connected piece
becomes a patch, small ones folded into the neighbour whose motion fits them best; their borders
are refined onto the joints; neighbouring patches merge, the pair whose motions disagree least (per
vertex) first, until there are exactly k; then boundary triangles move to the neighbour whose rigid
motion explains them better, under a boundary-length smoothness term, every patch staying
edge-connected.
"""

import heapq

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..cells.cell import sheet_pieces
from ..mesh import face_components, unique_edges
from .rigid import _Costs, _fit_errors, _membership, _Motion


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
    return _fold(analysis.graph, piece, patch, _Costs(analysis.motion, analysis.faces, patch[piece], analysis.edges))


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


def _links(anim, pieces: np.ndarray, sheet: float) -> np.ndarray:
    """(E, 2) int: pairs of vertices that join separate pieces of ``anim``'s mesh (``pieces`` (T,) int) near each
    other (:func:`_near_pieces`), but for closed pieces that are sheets (:func:`~.cells.cell.sheet_pieces`: a feather
    rides its own surface, in a cell of its own, and stays apart; an open piece, a triangle of a soup, has no
    thickness to tell)."""
    piece_of_vertex = np.full(anim.n_vertices, -1)
    piece_of_vertex[anim.faces] = pieces[:, None]
    near = _near_pieces(anim.positions[0], piece_of_vertex)
    edges, side = unique_edges(anim.faces)
    open_edge = np.bincount(side.ravel(), minlength=len(edges)) == 1
    opened = np.bincount(pieces, open_edge[side].any(axis=1), pieces.max() + 1) > 0
    thin = sheet_pieces(anim.faces, anim.positions, pieces, sheet) & ~opened
    return near[~(thin[piece_of_vertex[near[:, 0]]] | thin[piece_of_vertex[near[:, 1]]])]


def merge_patches(analysis, face_labels: np.ndarray, k: int) -> np.ndarray:
    """Merge patches, two at a time, until there are ``k``: each time the pair whose motions disagree least.

    The candidate pairs are neighbours in the face graph: patches that share an edge, or that lie on
    separate pieces of the mesh near each other (:func:`_links`: an eye and its head). A pair's price
    is the squared fit error its union's best rigid motion (Kabsch, reference frame to every frame)
    adds to the two patches' own, per vertex: ``growth * (1/n_p + 1/n_q)``, n the patches' vertex
    counts. The growth is Ward's: for two groups it is about ``n_p n_q / (n_p + n_q)`` times the mean
    squared distance by which their two motions carry a vertex apart, so a big patch (a torso) whose
    halves disagree a little along their blended borders would cost more to join than two small bones
    that turn at a joint; divided by that size factor, the price is the disagreement itself, which is
    large across a joint whatever the vertex counts (and the same on a finer mesh). A piece riding a
    neighbour's motion joins it, one moving on its own (a flapping feather) stays apart. Union fits
    come from summed moments (a vertex on both patches counts twice, as in :func:`rigid_residual`), so
    a pair costs O(N), not O(its vertices); the candidates wait in a heap, so memory and time grow
    with the pairs, not with the square of the patches.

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
    one, other = labels[adj.row], labels[adj.col]
    # one int64 key per (smaller, larger) pair sorts like the pair, far faster than np.unique(axis=0)
    keys = np.unique(np.minimum(one, other) * n + np.maximum(one, other))
    pairs = np.stack([keys // n, keys % n], axis=1)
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
            cost = growth * (1.0 / moments.count[i] + 1.0 / moments.count[j])
            for a, b, c, g in zip(i.tolist(), j.tolist(), cost.tolist(), growth.tolist()):
                heapq.heappush(heap, (c, g, a, b, version[a], version[b]))

    price(pairs[:, 0], pairs[:, 1])
    parent = np.arange(n)
    for _ in range(n - k):  # a loop over merges
        while heap and not (alive[heap[0][2]] and alive[heap[0][3]] and heap[0][4] == version[heap[0][2]]
                            and heap[0][5] == version[heap[0][3]]):
            heapq.heappop(heap)  # a merged patch, or an old price
        if not heap:
            break
        _, growth, p, q, _, _ = heapq.heappop(heap)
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
    (Kabsch, weighted as :class:`~.rigid._Costs` says: deep and well-fitting vertices count most)
    with (2) moving boundary triangles to the neighbouring patch whose motions fit their corners
    better, under a boundary-length smoothness term, then (3) folding any piece cut off from its
    patch into the neighbour that fits it best. Stops when no triangle moves.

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
        cost = _Costs(analysis.motion, faces, labels, analysis.edges, cost)
        penalty = smoothness * cost(every, labels).mean() / max(mean_edge, 1e-300)
        if _relabel_boundary(neighbours, weights, labels, cost, penalty, priority, min_faces) == 0:
            break
        labels = _connect(faces, graph, labels, cost, analysis.components)
    return labels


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
