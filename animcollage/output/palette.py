"""Colours for showing patches: neighbouring patches always differ.
"""

import numpy as np
import scipy.sparse as sp

from ..mesh import face_adjacency

#: Distinct base colours (RGB, 0..1) for :func:`patch_palette`.
PALETTE = np.array([
    (0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.737, 0.741, 0.133),
    (0.090, 0.745, 0.812), (1.000, 0.859, 0.341), (0.400, 0.400, 0.400), (0.620, 0.855, 0.898),
])


def patch_palette(faces: np.ndarray, face_labels: np.ndarray, seed: int) -> np.ndarray:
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
