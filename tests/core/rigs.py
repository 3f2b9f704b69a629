"""Made-up rigged bodies for core tests: a tube bent by a chain of bones, as an artist's first rig is.

Built with numpy alone (Blender's own rigs are made in bench/corpus.py): linear blend skinning of a bone chain
along z, so each vertex's dominant bone is known.
"""

import numpy as np
from scipy.spatial.transform import Rotation

from animcollage.animation import MeshAnimation


def tube(around: int = 32, rows: int = 14, radius: float = 0.3, length: float = 3.0, caps: str = "fan"):
    """A closed tube along z from 0 to ``length``: ``around`` vertices per ring, ``rows`` rings.

    ``caps`` "fan" closes each end with a fan from one rim vertex, as a triangulated n-gon is (slivers where
    the rim is straight: none on a circle); "centre" with a fan from a centre vertex.
    Returns (V, 3) vertices and (T, 3) outward triangles.
    """
    angle = 2 * np.pi * np.arange(around) / around
    z = np.linspace(0, length, rows)
    ring = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=1)
    vertices = np.concatenate([np.column_stack([np.tile(ring, (rows, 1)), np.repeat(z, around)])])
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(around), indexing="ij")
    a, b = i * around + j, i * around + (j + 1) % around
    c, d = a + around, b + around
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    top = (rows - 1) * around
    if caps == "fan":
        k = np.arange(1, around - 1)
        bottom_cap = np.stack([np.zeros_like(k), k + 1, k], axis=1)
        top_cap = np.stack([np.full_like(k, top), top + k, top + k + 1], axis=1)
    else:
        centres = np.array([[0, 0, 0], [0, 0, length]], float)
        n = len(vertices)
        vertices = np.concatenate([vertices, centres])
        k = np.arange(around)
        bottom_cap = np.stack([np.full(around, n), (k + 1) % around, k], axis=1)
        top_cap = np.stack([np.full(around, n + 1), top + k, top + (k + 1) % around], axis=1)
    return vertices, np.concatenate([faces, bottom_cap, top_cap]).astype(np.int64)


def skin(vertices, faces, bones: int = 3, frames: int = 12, length: float = 3.0, blend: float = 0.15,
         name: str = "rig"):
    """Bend a body along z by a chain of ``bones`` equal bones, keyed like the corpus rig: bone i turns by
    (0.6 sin(f/4 + i), 0, 0.3 cos(f/5 + i)) (XYZ Euler) at frame f = 1..``frames``.

    Weights blend linearly over ``blend`` (a share of a bone) around each joint. Returns the MeshAnimation and
    (V,) int, each vertex's dominant bone.
    """
    step = length / bones
    z = vertices[:, 2]
    # weight of bone i: 1 inside it, ramping to its neighbours over the blend width around each joint
    w = np.zeros((len(vertices), bones))
    for i in range(bones):
        lo, hi = i * step, (i + 1) * step
        rise = np.clip((z - lo) / (blend * step) + 0.5, 0, 1) if i else np.ones_like(z)
        fall = np.clip((hi - z) / (blend * step) + 0.5, 0, 1) if i < bones - 1 else np.ones_like(z)
        w[:, i] = np.minimum(rise, fall)
    w /= w.sum(axis=1, keepdims=True)
    positions = []
    for f in range(1, frames + 1):
        world = [np.eye(4)]
        for i in range(bones):  # each bone's world transform: its parent's, then its own turn at its head
            turn = np.eye(4)
            turn[:3, :3] = Rotation.from_euler("xyz", [0.6 * np.sin(f / 4 + i), 0, 0.3 * np.cos(f / 5 + i)]).as_matrix()
            head = np.eye(4)
            head[2, 3] = step if i else 0.0
            world.append(world[-1] @ head @ turn)
        moved = np.zeros_like(vertices)
        for i in range(bones):  # rest bone i sits at z = i * step, unturned
            rest = np.eye(4)
            rest[2, 3] = i * step
            m = world[i + 1] @ np.linalg.inv(rest)
            moved += w[:, i:i + 1] * (vertices @ m[:3, :3].T + m[:3, 3])
        positions.append(moved)
    return MeshAnimation(faces, np.stack(positions), name=name), w.argmax(axis=1)


def flat_shaded(anim: MeshAnimation) -> MeshAnimation:
    """``anim`` as a flat-shaded export writes it: every triangle its own three vertices."""
    return MeshAnimation(np.arange(3 * anim.n_faces).reshape(-1, 3), anim.positions[:, anim.faces.ravel()],
                         name=anim.name, fps=anim.fps)


def shrinking_tube(frames: int = 12, end: float = 0.4) -> MeshAnimation:
    """:func:`tube` (radius 0.3, length 3 along z, centre caps) whose radius shrinks linearly from 1 to ``end``
    times its own over ``frames`` frames; its axis stays where it is."""
    vertices, faces = tube(around=32, rows=14, caps="centre")
    radius = np.linspace(1, end, frames)[:, None, None]
    return MeshAnimation(faces, vertices * np.concatenate([radius, radius, np.ones_like(radius)], axis=2),
                         name="shrinking-tube")
