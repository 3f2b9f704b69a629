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
from ..settings import DEFAULTS, Settings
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
    edges : (V, V) sparse float, edge lengths of the reference pose, near pieces linked (:func:`_links`)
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
    edges: sp.csr_matrix
    components: np.ndarray
    motion: _Motion
    kmeans_seed: int
    spectra: dict = field(default_factory=dict)

    def spectrum(self, m: int):
        """The ``m`` largest eigenpairs of the normalised affinity (computed once per m)."""
        if m not in self.spectra:
            self.spectra[m] = spectrum(self.affinity, m, self.key[2])
        return self.spectra[m]


def _key(anim, settings, reference_frame) -> tuple:
    """:attr:`MotionAnalysis.key`: a digest of ``anim``'s faces (T, 3) and positions (N, V, 3), and what else
    the analysis depends on."""
    digest = hashlib.blake2b(memoryview(anim.faces).cast("B"), digest_size=16)  # C-contiguous, as MeshAnimation keeps them
    digest.update(memoryview(anim.positions).cast("B"))
    return (digest.hexdigest(), int(settings.samples), int(settings.seed), int(reference_frame),
            int(settings.neighbours), float(settings.sheet))


def analyse_motion(anim, settings: Settings = DEFAULTS, reference_frame: int = 0) -> MotionAnalysis:
    """The k-independent part of :func:`segment`: samples, motion affinity, nearest samples, face graph.

    ``settings``: ``samples``, ``seed``, ``neighbours`` (and ``sheet``: closed thin pieces are not joined to
    their neighbours, :func:`~.patches._links`). Raises InputError for a bad ``reference_frame``, fewer
    than 2 samples, or an animation without motion (every frame a rigid motion of the reference frame).
    """
    n_samples, seed = settings.samples, settings.seed
    if not 0 <= reference_frame < anim.n_frames:
        raise InputError(f"reference frame {reference_frame} is outside 0..{anim.n_frames - 1}")
    if int(n_samples) < 2:
        raise InputError(f"need at least 2 samples, got {n_samples}")
    points = anim.positions[reference_frame]
    edge_graph, graph = edge_length_graph(anim.faces, points), _face_graph(anim.faces, points)
    pieces = face_components(anim.faces, adjacency=graph)
    if pieces.max() > 0:  # near pieces are neighbours: an eye of its head, each triangle of a soup of the next
        links = _links(anim, pieces, settings.sheet)
        length = np.maximum(np.linalg.norm(points[links[:, 0]] - points[links[:, 1]], axis=1), 1e-12)
        edge_graph = edge_graph + sp.csr_matrix((np.r_[length, length], (np.r_[links[:, 0], links[:, 1]],
                                                                         np.r_[links[:, 1], links[:, 0]])),
                                                shape=edge_graph.shape)
        face_of = np.zeros(anim.n_vertices, np.int64)
        face_of[anim.faces] = np.arange(anim.n_faces)[:, None]
        a, b = face_of[links[:, 0]], face_of[links[:, 1]]  # a link joins a triangle of each end, sharing no side
        graph = (graph + sp.csr_matrix((np.full(2 * len(a), 1e-12), (np.r_[a, b], np.r_[b, a])),
                                       shape=graph.shape)).tocsr()
    samples = sample_vertices(anim.faces, points, n_samples, seed, edge_graph)
    mean, std = pair_motion(anim.positions, samples)
    if std.max(initial=0.0) <= RIGID_TOLERANCE * anim.diagonal(reference_frame):
        raise InputError(f"{anim.name}: no motion to segment (every frame is a rigid motion of frame "
                         f"{reference_frame})")
    distance, _, nearest = dijkstra(edge_graph, indices=samples, min_only=True, return_predecessors=True)
    rng = np.random.default_rng(seed)
    rng.uniform(size=len(samples))  # the eigensolver's start vector, drawn by spectrum() from the same seed
    return MotionAnalysis(_key(anim, settings, reference_frame), anim.faces, samples,
                          motion_affinity(mean, std, settings.neighbours), nearest, distance, graph, edge_graph.tocsr(),
                          face_components(anim.faces, adjacency=graph), _Motion(anim.positions, reference_frame),
                          int(rng.integers(2**31)))


def segment(anim, settings: Settings = DEFAULTS, reference_frame: int = 0, refine: bool = True,
            analysis: MotionAnalysis = None) -> Segmentation:
    """Split an animated mesh into exactly k edge-connected patches that each move almost rigidly.

    Parameters
    ----------
    anim : MeshAnimation
    settings : Settings
        ``k`` (the wanted patch count, 1..samples; "auto" lets the eigengap choose, 2..``max_k``),
        ``samples`` (sample vertices whose motion is clustered, clipped to the vertices in use), ``seed``
        (sampling, the eigensolver, k-means and the order of simultaneous moves), ``neighbours`` (the
        affinity's local scale, :func:`~.spectral.motion_affinity`), ``oversegment`` (k-means makes
        ``oversegment * k`` clusters, whose pieces :func:`~.patches.merge_patches` joins by rigidity down
        to k), ``min_patch`` (pieces of a cluster with at least this share of a mean patch, and the k
        largest, are patches; smaller ones fold into the neighbour that fits their motion best), and
        ``smoothness``, ``min_share``, ``refine_rounds`` (:func:`~.patches.refine_patches`).
    reference_frame : int
        Pose the samples are spread over and the rigid fits start from.
    refine : bool
        Run :func:`~.patches.refine_patches` (beyond the paper) after the clustering.
    analysis : MotionAnalysis, optional
        ``Segmentation.analysis`` of an earlier call: reused when it was made from the same animation,
        samples, seed, reference frame and neighbours (a new k then costs only the clustering, merging
        and refinement), else made afresh.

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
    k, max_k, oversegment = settings.k, settings.max_k, settings.oversegment
    # One thread for BLAS and OpenMP: the matrices are small, and waiting workers on a busy
    # machine (or inside Blender) cost more than they save.
    with threadpool_limits(1):
        requested = _check_k(k)
        if analysis is None or analysis.key != _key(anim, settings, reference_frame):
            analysis = analyse_motion(anim, settings, reference_frame)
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
        labels = _pieces(analysis, labels, settings.min_patch * anim.n_faces / k_used, k_used)
        labels = merge_patches(analysis, labels, k_used)
        if refine:
            labels = refine_patches(analysis, labels, settings.refine_rounds, settings.smoothness, settings.min_share,
                                    settings.seed)
        pieces = int(face_components(anim.faces).max()) + 1
        if pieces > k_used:
            split = disconnected_patches(anim.faces, labels)
            warnings.warn(f"{anim.name} has {pieces} separate pieces, more than k={k_used}: "
                          f"{split} patch{'es' * (split > 1)} gather{'s' * (split == 1)} several", InputWarning,
                          stacklevel=2)
        return Segmentation(face_labels=labels.astype(np.int32), k=int(labels.max()) + 1,
                            requested_k=requested, eigengap_k=None if requested is not None else k_used,
                            sample_vertices=analysis.samples, analysis=analysis)
