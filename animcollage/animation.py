"""The core data model: a triangle mesh animated over frames with fixed connectivity."""

from dataclasses import dataclass

import numpy as np

from .errors import InputError


@dataclass
class MeshAnimation:
    """A triangle mesh whose vertices move over time; connectivity is the same in every frame.

    Parameters
    ----------
    faces : (T, 3) int
        Vertex indices of each triangle, 0-based.
    positions : (N, V, 3) float
        Vertex positions of every frame, in scene units.
    name : str
        A label for messages and for the objects made from it.
    fps : float
        Frames per second of playback.
    frame_start : int
        Scene frame of the first frame (a PC2 cache's start frame, a scene file's first frame); 1 by default.

    Construction validates the arrays and raises :class:`InputError` when they are unusable:
    fewer than 2 frames, non-finite coordinates, or face indices out of range. Open or
    non-manifold surfaces are allowed (real scans are rarely perfect); see :meth:`manifold_report`.
    """

    faces: np.ndarray
    positions: np.ndarray
    name: str = "animation"
    fps: float = 24.0
    frame_start: int = 1

    def __post_init__(self):
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        where = f"{self.name}: "
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise InputError(f"{where}positions must have shape (frames, vertices, 3), got {self.positions.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1] != 3 or len(self.faces) == 0:
            raise InputError(f"{where}faces must have shape (triangles, 3) with at least one triangle, got {self.faces.shape}")
        if self.n_frames < 2:
            raise InputError(f"{where}an animation needs at least 2 frames, got {self.n_frames}")
        bad = ~np.isfinite(self.positions).all(axis=(1, 2))
        if bad.any():
            frame = int(np.flatnonzero(bad)[0])
            vertex = int(np.flatnonzero(~np.isfinite(self.positions[frame]).all(axis=1))[0])
            raise InputError(f"{where}frame {frame}: vertex {vertex} has a non-finite coordinate")
        if self.faces.min() < 0 or self.faces.max() >= self.n_vertices:
            face = int(np.flatnonzero((self.faces < 0).any(1) | (self.faces >= self.n_vertices).any(1))[0])
            raise InputError(
                f"{where}triangle {face} uses vertex index {self.faces[face].tolist()} "
                f"outside 0..{self.n_vertices - 1}"
            )
        if not self.fps > 0:
            raise InputError(f"{where}fps must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        """Number of frames N."""
        return self.positions.shape[0]

    @property
    def n_vertices(self) -> int:
        """Number of vertices V."""
        return self.positions.shape[1]

    @property
    def n_faces(self) -> int:
        """Number of triangles T."""
        return self.faces.shape[0]

    def bounds(self) -> np.ndarray:
        """(2, 3) float: minimum and maximum corner over all frames."""
        flat = self.positions.reshape(-1, 3)
        return np.stack([flat.min(axis=0), flat.max(axis=0)])

    def diagonal(self, frame: int = 0) -> float:
        """Bounding-box diagonal of one frame, in scene units (the scale residuals are measured in)."""
        p = self.positions[frame]
        return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))

    def manifold_report(self) -> dict:
        """Topology of the surface: counts of boundary and non-manifold edges and of components.

        Returns
        -------
        dict
            ``boundary_edges`` (edges with one triangle), ``nonmanifold_edges`` (more than two),
            ``degenerate_faces`` (a repeated vertex), ``components`` (edge-connected pieces),
            ``unused_vertices`` and ``closed`` (no boundary and no non-manifold edge).
        """
        from .mesh import edge_face_counts, face_components

        counts = edge_face_counts(self.faces)
        boundary = int((counts == 1).sum())
        nonmanifold = int((counts > 2).sum())
        f = self.faces
        degenerate = int(((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])).sum())
        components = int(face_components(f).max() + 1)
        unused = self.n_vertices - len(np.unique(f))
        return {
            "boundary_edges": boundary,
            "nonmanifold_edges": nonmanifold,
            "degenerate_faces": degenerate,
            "components": components,
            "unused_vertices": int(unused),
            "closed": boundary == 0 and nonmanifold == 0,
        }
