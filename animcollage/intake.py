"""Intake hygiene: the mesh every stage runs on, made from the mesh an artist brings.

Exporters split vertices (a flat-shaded glTF gives every triangle its own three), and modelling
tools leave zero-area and repeated triangles (a triangulated n-gon cap). :func:`clean` welds the
vertices that coincide in every frame, drops the triangles that have no area in any frame and the
repeats, and keeps the map back: outputs (``face_labels``, ``--segmentation`` files) index the
input's own triangles, a dropped one taking the label of a kept neighbour.

Tolerances are relative to the bounding-box diagonal ``d`` of the widest frame: vertices weld when
they are within ``Settings.weld * d`` of each other in every frame (rounding in a file, not a gap
an artist made), a triangle is dropped when its area is below ``Settings.zero_area * d**2`` in every
frame.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from .animation import MeshAnimation
from .errors import InputError
from .geometry import cross, norm
from .settings import DEFAULTS, Settings

@dataclass
class Intake:
    """A cleaned animation and the map back to the input's vertices and triangles.

    Attributes
    ----------
    mesh : MeshAnimation
        The welded animation the stages run on: V' vertices, T' triangles, the input's frames.
    source_vertex : (V',) int64
        The input vertex each vertex of ``mesh`` is (the first of those welded into it).
    vertex_of : (V,) int64
        The welded vertex of every input vertex, -1 for one that no kept triangle uses.
    kept : (T,) bool
        The input triangles that are triangles of ``mesh`` (in their order).
    face_of : (T,) int64
        The triangle of ``mesh`` every input triangle is, or, for a dropped one, whose label it takes
        (a repeat's twin; a zero-area one's nearest kept neighbour).
    zero_area, duplicates : int
        Input triangles dropped for having no area in any frame, and for repeating another.
    """

    mesh: MeshAnimation
    source_vertex: np.ndarray
    vertex_of: np.ndarray
    kept: np.ndarray
    face_of: np.ndarray
    zero_area: int
    duplicates: int

    @property
    def welded(self) -> int:
        """Input vertices that were merged into another one."""
        used = self.vertex_of >= 0
        return int(used.sum()) - self.mesh.n_vertices

    def changed(self) -> bool:
        """Whether the mesh differs from the input at all."""
        return bool(self.welded or self.zero_area or self.duplicates or (self.vertex_of < 0).any())

    def summary(self) -> str:
        """One line on what was welded and dropped, for ``info`` and the bake's progress."""
        return (f"{self.welded} vertices welded, {self.zero_area} zero-area and {self.duplicates} repeated "
                f"triangles dropped: {self.mesh.n_vertices} vertices, {self.mesh.n_faces} triangles")

    def input_labels(self, labels) -> np.ndarray:
        """(T,) labels of the input's triangles from (T',) ``labels`` of the mesh's."""
        return np.asarray(labels)[self.face_of]

    def mesh_labels(self, input_labels) -> np.ndarray:
        """(T',) labels of the mesh's triangles from (T,) ``input_labels`` (e.g. a segmentation file's)."""
        return np.asarray(input_labels)[self.kept]

    def apply(self, anim: MeshAnimation) -> MeshAnimation:
        """Another animation of the input's mesh (same vertices and triangles), welded the same way."""
        return MeshAnimation(self.mesh.faces, anim.positions[:, self.source_vertex], name=anim.name, fps=anim.fps,
                             frame_start=anim.frame_start)


def _widest_frame(positions: np.ndarray) -> int:
    """The frame whose bounding box has the longest diagonal."""
    return int(np.argmax(norm(positions.max(axis=1) - positions.min(axis=1))))


def weld_map(positions: np.ndarray, tolerance: float) -> np.ndarray:
    """(V,) int64: a group per set of vertices within ``tolerance`` of each other in every frame.

    ``positions`` is (N, V, 3), ``tolerance`` in scene units. Candidate pairs come from the widest
    frame (pairs that coincide everywhere coincide there, and few others do); a pair joins when it
    is within ``tolerance`` in every frame, and groups are the pairs' connected components, numbered
    in the order of their first vertex.
    """
    n_vertices = positions.shape[1]
    pairs = cKDTree(positions[_widest_frame(positions)]).query_pairs(tolerance, output_type="ndarray")
    close = np.ones(len(pairs), bool)
    step = max(1, (1 << 22) // max(3 * len(pairs), 1))  # frames at a time: a temporary of 32 MB at most
    for start in range(0, len(positions), step):
        gap = positions[start:start + step, pairs[:, 0]] - positions[start:start + step, pairs[:, 1]]
        close &= (norm(gap) <= tolerance).all(axis=0)
    pairs = pairs[close]
    graph = sp.csr_matrix((np.ones(len(pairs), bool), (pairs[:, 0], pairs[:, 1])), shape=(n_vertices,) * 2)
    _, group = connected_components(graph, directed=False)
    first = np.full(group.max(initial=-1) + 1, n_vertices)
    np.minimum.at(first, group, np.arange(n_vertices))
    order = np.empty(len(first), np.int64)
    order[np.argsort(first, kind="stable")] = np.arange(len(first))
    return order[group]


def _largest_areas(faces: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """(T,) float: every triangle's largest area over the frames, square scene units."""
    largest = np.zeros(len(faces))
    step = max(1, (1 << 22) // max(3 * len(faces), 1))
    for start in range(0, len(positions), step):
        p = positions[start:start + step]
        a = p[:, faces[:, 0]]
        area = 0.5 * norm(cross(p[:, faces[:, 1]] - a, p[:, faces[:, 2]] - a))
        np.maximum(largest, area.max(axis=0), out=largest)
    return largest


def _nearest_kept(faces: np.ndarray, points: np.ndarray, kept: np.ndarray, dropped: np.ndarray) -> np.ndarray:
    """(D,) int: for each ``dropped`` triangle, the ``kept`` triangle (T,) bool whose centroid is nearest its own,
    among those sharing a vertex with it when there are any (a zero-area triangle of a cap joins the cap)."""
    centroid = points[faces].mean(axis=1)
    kept_index = np.flatnonzero(kept)
    n_vertices = len(points)
    corners = sp.csr_matrix((np.ones(3 * len(dropped)), (np.repeat(np.arange(len(dropped)), 3), faces[dropped].ravel())),
                            shape=(len(dropped), n_vertices))
    owners = sp.csr_matrix((np.ones(3 * len(kept_index)), (faces[kept_index].ravel(), np.repeat(kept_index, 3))),
                           shape=(n_vertices, len(faces)))
    touching = (corners @ owners).tocoo()  # (dropped, kept) pairs sharing a vertex
    out = np.full(len(dropped), -1)
    if touching.nnz:
        gap = norm(centroid[dropped[touching.row]] - centroid[touching.col])
        order = np.lexsort((gap, touching.row))
        first = order[np.r_[True, touching.row[order[1:]] != touching.row[order[:-1]]]]
        out[touching.row[first]] = touching.col[first]
    alone = out < 0
    if alone.any():
        out[alone] = kept_index[cKDTree(centroid[kept_index]).query(centroid[dropped[alone]])[1]]
    return out


def clean(anim: MeshAnimation, settings: Settings = DEFAULTS) -> Intake:
    """Weld ``anim``'s coinciding vertices, drop its zero-area and repeated triangles (see the module docstring;
    ``settings.weld``, ``settings.zero_area``).

    Raises InputError when no triangle with an area is left.
    """
    widest = _widest_frame(anim.positions)
    diagonal = anim.diagonal(widest)
    group = weld_map(anim.positions, settings.weld * diagonal)
    first = np.full(group.max() + 1, anim.n_vertices)
    np.minimum.at(first, group, np.arange(anim.n_vertices))  # each group's first input vertex
    welded = group[anim.faces]
    distinct = (welded[:, 0] != welded[:, 1]) & (welded[:, 1] != welded[:, 2]) & (welded[:, 0] != welded[:, 2])
    area_ok = distinct & (_largest_areas(anim.faces, anim.positions) >= settings.zero_area * diagonal ** 2)
    if not area_ok.any():
        raise InputError(f"{anim.name}: all {anim.n_faces} triangles have zero area in every frame: nothing to use")
    # the first of each set of triangles with the same corners stands for them all
    candidates = np.flatnonzero(area_ok)
    _, first_face, twin = np.unique(np.sort(welded[candidates], axis=1), axis=0, return_index=True,
                                    return_inverse=True)
    kept = np.zeros(anim.n_faces, bool)
    kept[candidates[first_face]] = True
    face_of = np.full(anim.n_faces, -1)
    face_of[candidates] = candidates[first_face][twin.ravel()]
    lost = np.flatnonzero(~area_ok)
    face_of[lost] = _nearest_kept(welded, anim.positions[widest][first], kept, lost)
    # the mesh: the kept triangles on their welded corners, vertices in input order (groups are)
    used, faces = np.unique(welded[kept], return_inverse=True)
    remap = np.full(len(first), -1)
    remap[used] = np.arange(len(used))
    mesh = MeshAnimation(faces.reshape(-1, 3), anim.positions[:, first[used]], name=anim.name, fps=anim.fps,
                         frame_start=anim.frame_start)
    position = np.cumsum(kept) - 1  # each kept input triangle's index among the mesh's
    return Intake(mesh, first[used], remap[group], kept, position[face_of], zero_area=len(lost),
                  duplicates=int(area_ok.sum() - kept.sum()))
