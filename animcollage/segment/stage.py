"""The segmentation stage: split an animated mesh into exactly k edge-connected, near-rigid patches.

:func:`segment` runs :mod:`.spectral` (samples, affinity, spectrum), :mod:`.patches` (triangles to
patches, merges, refinement) on :mod:`.rigid` motions. The part before k (:class:`MotionAnalysis`)
is kept, so another k costs only the clustering onwards.
"""

import hashlib
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from threadpoolctl import threadpool_limits

from ..errors import InputError, InputWarning
from ..mesh import edge_length_graph, face_components
from ..settings import DEFAULTS
from .patches import (
    _face_graph,
    _links,
    _pieces,
    disconnected_patches,
    faces_from_samples,
    merge_patches,
    refine_patches,
)
from .rigid import _Motion
from .spectral import eigengap, motion_affinity, pair_motion, sample_vertices, spectral_clusters, spectrum

#: An animation whose sample distances vary (std over time) by at most this fraction of the
#: diagonal is rigid: there is nothing to segment.
RIGID_TOLERANCE = 1e-5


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
