"""Medial skeleton meshes (paper Sect. 5): one inner medial point per mesh vertex, every frame.

The skeleton mesh has the surface's connectivity; vertex ``v`` sits at the centre of the
largest empty ball touching the surface at ``v`` from inside. Method:

1. **Medial depth at key frames.** For every vertex the radius ``r_v`` of the
   inner medial ball tangent at ``v`` (centre ``v - r_v n_v``) by the shrinking-ball method
   (Ma, Bai and Chen 2012): start with the smallest ball through ``v`` and a mesh neighbour
   and repeatedly shrink it to the ball through ``v`` and the vertex nearest to its centre
   (a k-d tree query for all vertices at once) until it holds no vertex. It is the empty-ball
   counterpart of the inner Voronoi pole of Amenta et al., with the centre kept on the normal
   line, so ``r_v`` is exactly the depth the per-frame formula needs. The paper measures its
   skeleton in every frame; here the depths are measured at ``Settings.depth_frames`` key frames
   spread over the sequence (the reference frame one of them) and interpolated linearly in time
   between them, so a body whose thickness changes (melting, squashing, breathing) has the depth
   of each frame, at a cost that does not grow with the frame count. The default, one key frame,
   keeps the reference frame's depths: an articulated body's depths jitter from pose to pose. A key frame's
   shrinking starts from the balls' contacts at the reference frame, so most vertices need one
   k-d tree query; only the vertices whose skeleton is asked for, and their rings, are measured.
2. **Spike filter.** ``r_v <- min(r_v, spike_factor * mean of the neighbours' r)``: it only
   shrinks balls, and a smaller ball tangent at the same point lies inside the larger one,
   so it stays empty.
3. **Every frame, vectorised over blocks of frames.** ``S_t(v) = v_t - r_v(t) n_t(v)`` with the
   area-weighted vertex normals of frame ``t``: the ball rides along with the local surface.
4. **Ball-constrained Laplacian smoothing** of ``S_t`` over the mesh edges; after every step a
   point is pulled back into the ball of radius ``ball_fraction * r_v(t)`` around its unsmoothed
   position, so smoothing removes jitter without leaving the medial ball (and thus the shape).
   Unconstrained smoothing, plain or tangential (normal component removed), pushes points
   out of thin parts within a few steps. A caller that needs few vertices
   (the cells need their boundary loops') gets them from their smoothing rings alone
   (:meth:`MedialSkeleton.at`).

Why not a Voronoi diagram per frame: it costs far more per frame than this whole function for
every frame, and it places more skeleton points outside the surface (``bench/cells.py
--compare`` prints both figures).
"""

import copy

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..errors import InputError
from ..geometry import cross, norm, signed_volume
from ..mesh import face_edges, vertex_adjacency, vertex_face_incidence
from ..settings import DEFAULTS


def vertex_normals(faces: np.ndarray, positions: np.ndarray, incidence: sp.spmatrix = None) -> np.ndarray:
    """Area-weighted unit vertex normals.

    Parameters
    ----------
    faces : (T, 3) int
    positions : (V, 3) or (N, V, 3) float
    incidence : (V, T) sparse, optional
        :func:`~animcollage.mesh.vertex_face_incidence` of ``faces``, when the caller has it.

    Returns
    -------
    (V, 3) or (N, V, 3) float
        Unit normals (zero for vertices used by no triangle or only by degenerate ones).
    """
    # vertex-major (V, ..., 3): gathering whole rows is 2.5x faster than geometry.triangle_normals on (N, V, 3)
    x = np.ascontiguousarray(np.moveaxis(np.asarray(positions, float), -2, 0))
    a = x[faces[:, 0]]
    face_n = cross(x[faces[:, 1]] - a, x[faces[:, 2]] - a)  # (T, ..., 3), twice the area
    if incidence is None:
        incidence = vertex_face_incidence(faces, x.shape[0])
    n = (incidence @ face_n.reshape(len(faces), -1)).reshape(x.shape)
    length = norm(n)[..., None]
    n = np.divide(n, length, out=np.zeros_like(n), where=length > 0)
    return np.moveaxis(n, 0, -2)


def outward_faces(anim, frame: int = 0) -> np.ndarray:
    """(T, 3) int: the faces of ``anim``, reversed if they enclose negative volume at ``frame``."""
    if signed_volume(anim.faces, anim.positions[frame]) < 0:
        return anim.faces[:, ::-1].copy()
    return anim.faces


def medial_depth(points: np.ndarray, normals: np.ndarray, edges: np.ndarray, max_radius: float,
                 max_iterations: int = 100, guess: np.ndarray = None, which: np.ndarray = None):
    """Radius of the inner medial ball at every point by the shrinking-ball method, and the sample it touches.

    Parameters
    ----------
    points : (V, 3) float
        Surface samples (the mesh vertices of one frame).
    normals : (V, 3) float
        Outward unit normals at ``points``.
    edges : (E, 2) int
        Pairs of neighbouring points (the mesh edges; repeats are harmless). The ball through
        a point and its neighbour, centred on the inner normal line, bounds the answer from
        above, so the shrinking starts there instead of at ``max_radius``: the same radii, fewer
        queries from far centres (the costliest).
    max_radius : float
        Starting (and largest) radius, scene units; points with nothing on their inner side
        (an open sheet) keep it.
    max_iterations : int
        Cap on shrinking steps (a smooth body needs a few tens at most).
    guess : (V,) int, optional
        A sample per point (-1: none) whose ball bounds the answer too: the contacts found at another
        frame, where most balls still touch the same sample, so most points need one query.
    which : (V,) bool, optional
        The points whose balls are wanted (default all); every sample still bounds them.

    Returns
    -------
    radius : (V,) float
        ``r`` such that the ball of centre ``points - r * normals`` and radius ``r`` holds no
        sample, scene units (``max_radius`` where not ``which``).
    contact : (V,) int
        The sample on that ball's sphere besides the point itself (-1 for a point that kept ``max_radius``).
    """

    def ball_through(p, q):
        """(M,) float: radius of the ball through points p and q with its centre on p's inner normal, inf if none."""
        d = points[p] - points[q]
        along = 2.0 * np.einsum("ij,ij->i", d, normals[p])
        return np.where(along > 0, np.einsum("ij,ij->i", d, d) / np.where(along > 0, along, 1.0), np.inf)

    # a centre's nearest samples lie all over its sphere, so the query visits many leaves:
    # leaves of 64 points make it faster than the default 16 (bench/RESULTS.md); the queries run on every core
    tree = cKDTree(points, leafsize=64)
    wanted = np.ones(len(points), bool) if which is None else np.asarray(which, bool)
    r = np.full(len(points), float(max_radius))
    contact = np.full(len(points), -1)
    pairs = np.concatenate([edges, edges[:, ::-1]])
    if guess is not None:
        known = np.flatnonzero((guess >= 0) & (guess != np.arange(len(points))))
        pairs = np.concatenate([pairs, np.stack([known, guess[known]], axis=1)])
    pairs = pairs[wanted[pairs[:, 0]]]
    through = ball_through(pairs[:, 0], pairs[:, 1])
    np.minimum.at(r, pairs[:, 0], through)
    hit = through <= r[pairs[:, 0]]
    contact[pairs[hit, 0]] = pairs[hit, 1]
    active = np.flatnonzero(wanted)
    for _ in range(max_iterations):
        _, nearest = tree.query(points[active] - r[active, None] * normals[active], workers=-1)
        shrunk = ball_through(active, nearest)
        smaller = shrunk < r[active] * (1 - 1e-9)
        r[active[smaller]] = shrunk[smaller]
        contact[active[smaller]] = nearest[smaller]
        active = active[smaller]
        if len(active) == 0:
            break
    return r, contact


#: Float64 values of a (T, block, 3) temporary: 2**19 (4 MB) is cache-sized (as fast from 2**17 to 2**20).
BLOCK_VALUES = 2 ** 19


def frame_block(n_faces: int) -> int:
    """Frames to process at once so that a (n_faces, frames, 3) float64 temporary holds about :data:`BLOCK_VALUES`."""
    return max(1, BLOCK_VALUES // (3 * max(n_faces, 1)))


def _interpolated(key_frames: np.ndarray, values: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(n, ...) float: ``values`` (K, ...) given at increasing ``key_frames`` (K,), interpolated linearly at
    ``frames`` (n,) in ``key_frames[0] .. key_frames[-1]``."""
    if len(key_frames) == 1:
        return np.repeat(values, len(frames), axis=0)
    t = np.asarray(frames)
    upper = np.clip(np.searchsorted(key_frames, t, side="right"), 1, len(key_frames) - 1)
    lower = upper - 1
    w = ((t - key_frames[lower]) / (key_frames[upper] - key_frames[lower])).reshape(-1, *[1] * (values.ndim - 1))
    return (1 - w) * values[lower] + w * values[upper]


class MedialSkeleton:
    """Medial skeleton mesh of an animation, one block of frames at a time.

    Construction does the work that is not per frame: the medial depths at the key frames, the
    spike filter and the 1-ring mean. :meth:`frames` then gives the
    skeleton of any range of frames; blocks of :func:`frame_block` frames keep the temporaries
    cache-sized and the memory at O(block x triangles). :func:`medial_skeleton` is all frames.
    :meth:`at` restricts the work to the few vertices a caller needs.

    Parameters
    ----------
    anim : MeshAnimation
        Open or slightly non-manifold is fine; inward-oriented faces are flipped first.
    reference_frame : int
        A key frame, always; its balls' contacts start the shrinking at the other key frames.
    smoothing_iterations : int
        Laplacian smoothing steps on the skeleton mesh (0 = none).
    smoothing_step : float
        Fraction of the way to the neighbours' mean taken per step, in (0, 1].
    ball_fraction : float
        Smoothing may move a point at most this fraction of its ball radius ``r_v``.
    spike_factor : float
        A depth larger than this multiple of the neighbours' mean depth is cut down to it.
    spike_iterations : int
        Passes of the spike filter.
    depth_frames : int
        ``Settings.depth_frames``: key frames where the medial depths are measured, spread evenly over the
        sequence (all frames when it has fewer), the reference frame added; 1 keeps the reference frame's
        depths in every frame.
    vertices : (M,) int, optional
        The only vertices whose skeleton will be asked for (:meth:`at`); default all.

    Attributes
    ----------
    faces : (T, 3) int
        The outward-oriented triangles.
    key_frames : (K,) int
        Increasing frames where the medial depths were measured and kept; the reference frame is one.
    depths : (K, V) float
        Medial depth ``r`` of every vertex at each key frame, after the spike filter, scene units (0 where
        not :attr:`known`); a frame between two key frames interpolates theirs linearly.
    known : (V,) bool
        The vertices with depths: ``vertices`` and the rings their skeleton points depend on.
    mean : (V, V) sparse float
        Mean over the 1-ring.
    order : (W,) int
        The vertices :meth:`frames` works on: the wanted ones first, then their rings in ring
        order (all V vertices, or the wanted ones' rings after :meth:`at`).
    """

    def __init__(self, anim, reference_frame: int = 0, smoothing_iterations: int = 10, smoothing_step: float = 0.5,
                 ball_fraction: float = 0.5, spike_factor: float = 1.5, spike_iterations: int = 3,
                 depth_frames: int = DEFAULTS.depth_frames, vertices: np.ndarray = None):
        if not 0 <= reference_frame < anim.n_frames:
            raise InputError(f"{anim.name}: reference frame {reference_frame} outside 0..{anim.n_frames - 1}")
        self.anim, self.faces = anim, outward_faces(anim, reference_frame)
        self.iterations, self.step, self.ball_fraction = smoothing_iterations, smoothing_step, ball_fraction
        self.adjacency = vertex_adjacency(self.faces, anim.n_vertices)
        degree = np.asarray(self.adjacency.sum(axis=1)).ravel()
        self.mean = (sp.diags(1.0 / np.maximum(degree, 1)) @ self.adjacency.astype(float)).tocsr()  # 1-ring mean
        targets = np.arange(anim.n_vertices) if vertices is None else np.asarray(vertices, np.int64)
        # the depths smoothing reads (rings 0..k+1), and the spike filter's rings beyond them
        self.known = self._rings(targets, smoothing_iterations + 1) <= smoothing_iterations + 1
        measured = self._rings(np.flatnonzero(self.known), spike_iterations) <= spike_iterations
        spread = np.linspace(0, anim.n_frames - 1, min(depth_frames, anim.n_frames)).round() if depth_frames > 1 else []
        self.key_frames = np.union1d(spread, [reference_frame]).astype(np.int64)
        self.depths, contact, edges = np.zeros((len(self.key_frames), anim.n_vertices)), None, face_edges(self.faces)
        for i in np.argsort(self.key_frames != reference_frame, kind="stable"):  # the reference frame first
            x = anim.positions[self.key_frames[i]]
            normals = vertex_normals(self.faces, x)
            r, found = medial_depth(x, normals, edges, max_radius=anim.diagonal(self.key_frames[i]), guess=contact,
                                    which=measured)
            contact = found if contact is None else contact
            r[~normals.any(axis=1) | ~measured] = 0.0
            for _ in range(spike_iterations):
                r = np.minimum(r, spike_factor * (self.mean @ r))
            self.depths[i] = np.where(self.known, r, 0.0)
        self._focus(targets)

    def _rings(self, vertices, most):
        """(V,) int: how many edges away from ``vertices`` each vertex is, up to ``most``; ``most + 1`` beyond."""
        ring = np.full(self.anim.n_vertices, most + 1)
        ring[vertices] = 0
        for d in range(1, most + 1):
            reached = ring < d
            ring[(self.adjacency @ reached) & ~reached] = d
        return ring

    def at(self, vertices: np.ndarray) -> "MedialSkeleton":
        """This skeleton, with :meth:`frames` giving only ``vertices`` (M,) int (distinct), in that order.

        Smoothing moves a point by its neighbours, one ring per step, so a vertex's skeleton
        point depends only on its ``smoothing_iterations``-ring: only that ring is computed,
        each step on one ring fewer. The values are the same, bit for bit.
        """
        focused, vertices = copy.copy(self), np.asarray(vertices, np.int64)
        if not self.known[vertices].all():
            raise ValueError("MedialSkeleton.at: vertices outside those the skeleton was made for")
        focused._focus(vertices)
        return focused

    def _focus(self, vertices):
        """Set up :meth:`frames` for ``vertices``: the rings around them, in ring order, and the shrinking means."""
        k, v = self.iterations, self.anim.n_vertices
        ring = self._rings(vertices, k + 1)  # ring k + 1: the far corners of the triangles around ring k
        rest = np.flatnonzero((ring > 0) & (ring <= k + 1))
        self.order = np.concatenate([vertices, rest[np.argsort(ring[rest], kind="stable")]])  # (W,) mesh vertices
        self.n_targets = len(vertices)
        # within[d]: how many of self.order are in rings 0..d
        within = len(vertices) + np.searchsorted(ring[self.order[len(vertices):]], np.arange(k + 2), side="right")
        position = np.full(v, -1)
        position[self.order] = np.arange(len(self.order))
        self.region_faces = position[self.faces[(ring[self.faces] <= k).any(axis=1)]]  # original order kept
        self.incidence = vertex_face_incidence(self.region_faces, len(self.order))
        rows = self.mean[self.order[:within[k]]]  # each row's entries in their original order, so sums are too
        rows = sp.csr_matrix((rows.data, position[rows.indices], rows.indptr), shape=(within[k], len(self.order)))
        self.means = []  # step j updates rings 0..k-j from rings 0..k-j+1
        for j in range(1, k + 1):
            m = within[k - j]
            end = rows.indptr[m]
            self.means.append(sp.csr_matrix((rows.data[:end], rows.indices[:end], rows.indptr[:m + 1]),
                                            shape=(m, within[k - j + 1])))
        self.region_depths = self.depths[:, self.order]  # (K, W)

    def frames(self, start: int, stop: int) -> np.ndarray:
        """(stop - start, M, 3) float: skeleton points of frames ``start`` .. ``stop - 1``, scene units.

        M is V, or the vertices given to :meth:`at`. Vertices used by no triangle stay on the surface.
        """
        # (W, n, 3) layout so that a sparse mean acts on one (W, 3n) block for all frames; the
        # moves of axes around vertex_normals (which works vertex-major inside) copy nothing
        x = np.moveaxis(self.anim.positions[start:stop], 1, 0)[self.order]
        normals = np.moveaxis(vertex_normals(self.region_faces, np.moveaxis(x, 0, 1), self.incidence), 1, 0)
        depth = _interpolated(self.key_frames, self.region_depths, np.arange(start, start + x.shape[1])).T  # (W, n)
        if len(self.key_frames) == 1:
            depth = depth[:, :1]  # the same depth in every frame
        centre = x - depth[..., None] * normals
        limit = self.ball_fraction * depth
        n = centre.shape[1]
        skeleton, offset = centre.copy(), np.empty_like(centre)
        for mean in self.means:
            m, used = mean.shape
            points = skeleton[:m]
            move = (mean @ skeleton[:used].reshape(used, -1)).reshape(m, n, 3)
            move -= points
            move *= self.step
            points += move
            # pull back into the ball of radius limit around the unsmoothed point
            np.subtract(points, centre[:m], out=offset[:m])
            scale = norm(offset[:m])
            np.maximum(scale, 1e-300, out=scale)
            np.divide(limit[:m], scale, out=scale)
            np.minimum(scale, 1.0, out=scale)
            np.multiply(offset[:m], scale[..., None], out=points)
            points += centre[:m]
        return np.moveaxis(skeleton[:self.n_targets], 0, 1)


def medial_skeleton(anim, **options) -> np.ndarray:
    """Medial skeleton mesh of every frame: one inner medial point per vertex, same connectivity.

    ``options`` are those of :class:`MedialSkeleton`.

    Returns
    -------
    (N, V, 3) float
        Skeleton positions of every vertex in every frame, scene units. Vertices used by no
        triangle stay on the surface.
    """
    skeleton, block = MedialSkeleton(anim, **options), frame_block(anim.n_faces)
    out = np.empty(anim.positions.shape)
    for start in range(0, anim.n_frames, block):
        out[start:start + block] = skeleton.frames(start, start + block)
    return out
