"""Connectivity helpers on triangle index arrays, shared by every stage.

All functions take ``faces`` (T, 3) int and work on any triangle soup: open, non-manifold
or with several components.
"""

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def face_edges(faces: np.ndarray) -> np.ndarray:
    """(3T, 2) int: the directed edges of every triangle, (a,b), (b,c), (c,a), triangle-major."""
    f = np.asarray(faces)
    return np.stack([f, np.roll(f, -1, axis=1)], axis=2).reshape(-1, 2)


def unique_edges(faces: np.ndarray):
    """Undirected edges and, for every triangle side, which edge it is.

    Returns
    -------
    edges : (E, 2) int
        Each undirected edge once, smaller index first.
    side_edge : (T, 3) int
        Index into ``edges`` of side j of triangle i (side j runs from corner j to j+1).
    """
    directed = np.sort(face_edges(faces), axis=1).astype(np.int64)
    n = int(directed.max(initial=0)) + 1
    # one int64 key per edge sorts like the (smaller, larger) pair, far faster than np.unique(axis=0)
    keys, inverse = np.unique(directed[:, 0] * n + directed[:, 1], return_inverse=True)
    edges = np.stack([keys // n, keys % n], axis=1).astype(np.asarray(faces).dtype, copy=False)
    return edges, inverse.reshape(-1, 3)


def edge_face_counts(faces: np.ndarray) -> np.ndarray:
    """(E,) int: how many triangles share each undirected edge (1 boundary, 2 manifold, >2 non-manifold)."""
    edges, side_edge = unique_edges(faces)
    return np.bincount(side_edge.ravel(), minlength=len(edges))


def face_adjacency(faces: np.ndarray) -> sp.csr_matrix:
    """(T, T) sparse bool: triangles that share an edge (non-manifold fans connect all their members)."""
    t = len(faces)
    _, side_edge = unique_edges(faces)
    owner = np.repeat(np.arange(t), 3)
    incidence = sp.csr_matrix((np.ones(3 * t, bool), (owner, side_edge.ravel())))
    adj = (incidence @ incidence.T).tocsr()
    adj.setdiag(False)
    adj.eliminate_zeros()
    return adj


def face_components(faces: np.ndarray, mask: np.ndarray = None, adjacency: sp.spmatrix = None) -> np.ndarray:
    """(T,) int: edge-connected component of each triangle, numbered from 0.

    With ``mask`` (T,) int labels, triangles are connected only to neighbours with the same
    label, so the result splits every label into its edge-connected pieces. ``adjacency`` is
    :func:`face_adjacency` of ``faces`` when the caller already has it (it is the costly part).
    """
    adj = (face_adjacency(faces) if adjacency is None else adjacency).tocoo()
    if mask is not None:
        keep = mask[adj.row] == mask[adj.col]
        adj = sp.coo_matrix((adj.data[keep], (adj.row[keep], adj.col[keep])), shape=adj.shape)
    return connected_components(adj, directed=False)[1]


def vertex_face_incidence(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, T) sparse float: 1 where vertex v is a corner of triangle t (sums per-triangle values onto corners)."""
    t = len(faces)
    return sp.csr_matrix((np.ones(3 * t), (np.ravel(faces), np.repeat(np.arange(t), 3))), shape=(n_vertices, t))


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(V, V) sparse bool, symmetric: vertices joined by a triangle edge."""
    e = face_edges(faces)
    a = sp.csr_matrix((np.ones(len(e), bool), (e[:, 0], e[:, 1])), shape=(n_vertices, n_vertices))
    return (a + a.T).tocsr()


def edge_length_graph(faces: np.ndarray, points: np.ndarray) -> sp.csr_matrix:
    """(V, V) sparse float: edge graph weighted by Euclidean length, for geodesic (Dijkstra) distances.

    ``points`` is (V, 3). Zero-length edges get a tiny positive weight so they stay in the graph.
    """
    edges, _ = unique_edges(faces)
    w = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    w = np.maximum(w, 1e-12)
    v = len(points)
    g = sp.csr_matrix((w, (edges[:, 0], edges[:, 1])), shape=(v, v))
    return (g + g.T).tocsr()

