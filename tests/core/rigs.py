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


def _segment_distance(points: np.ndarray, heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """(M, B) distance of points (M, 3) to the segments ``heads`` (B, 3) -> ``tails`` (B, 3)."""
    axis = tails - heads
    t = np.clip(np.einsum("mbi,bi->mb", points[:, None] - heads, axis) / np.einsum("bi,bi->b", axis, axis), 0, 1)
    return np.linalg.norm(points[:, None] - heads - t[..., None] * axis, axis=2)


def quadruped(leg_bones: int = 3, voxel: float = 0.03, blend: float = 0.3, frames: int = 16, seed: int = 0):
    """A four-legged animal skinned to many bones, every joint blended, as a stand-in for rigged animals.

    Bones: body, neck, head, two tail bones and ``leg_bones`` (2 or 3) per leg, each a capsule (radius
    0.24 for the body down to 0.05 at the tail tip; the animal is about 2.5 long and 1.5 high), the capsules
    united smoothly and meshed by marching cubes at ``voxel`` (scene units: 0.03 gives about 14k triangles).
    Weights: w_i ~ exp(-(d_i - d_min) / (``blend`` r)), with d_i the vertex's distance to capsule i's surface,
    d_min to the nearest capsule's, r that capsule's radius: a blend as wide as ``blend`` times the local
    thickness, as bone heat gives. Every bone turns at its head, after its parent, by ``(a sin(f/4 + p), a/3 sin(f/5 + q),
    a/3 cos(f/6 + s))`` (XYZ Euler; a = 0.5, phases drawn from ``seed``) at frame f = 1..``frames``; the body
    drifts and rolls.

    Returns the MeshAnimation, (T,) int each triangle's dominant bone (argmax of the weights summed over its
    corners, as the corpus's truth) and the bone count.
    """
    from skimage.measure import marching_cubes

    from animcollage.geometry import smooth_min

    leg = {2: [0.9, 0.45, 0.03], 3: [0.9, 0.55, 0.28, 0.03]}[leg_bones]
    bones = [((-0.6, 0, 1.0), (0.5, 0, 1.05), 0.24, -1), ((0.5, 0, 1.1), (0.85, 0, 1.45), 0.12, 0),
             ((0.85, 0, 1.45), (1.15, 0, 1.32), 0.13, 1), ((-0.62, 0, 1.05), (-0.95, 0, 0.88), 0.07, 0),
             ((-0.95, 0, 0.88), (-1.25, 0, 0.65), 0.05, 3)]
    for x in (0.35, -0.42):
        for y in (0.16, -0.16):
            for j in range(leg_bones):
                bones.append(((x + 0.03 * j, y, leg[j]), (x + 0.03 * (j + 1), y, leg[j + 1]), 0.085 - 0.012 * j,
                              0 if j == 0 else len(bones) - 1))
    heads, tails = np.array([b[0] for b in bones], float), np.array([b[1] for b in bones], float)
    radii, parents = np.array([b[2] for b in bones]), [b[3] for b in bones]
    lo, hi = np.minimum(heads, tails).min(axis=0) - 0.35, np.maximum(heads, tails).max(axis=0) + 0.35
    axes = [np.arange(lo[i], hi[i], voxel) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    capsules = _segment_distance(grid, heads, tails) - radii
    field = capsules[:, 0]
    for b in range(1, len(bones)):  # each capsule united with the others, a fillet a third of its radius
        field = smooth_min(field, capsules[:, b], radii[b] / 3)
    vertices, faces, _, _ = marching_cubes(field.reshape([len(a) for a in axes]), 0.0, spacing=(voxel,) * 3,
                                           gradient_direction="descent", allow_degenerate=False)
    vertices += lo
    distance = _segment_distance(vertices, heads, tails) - radii  # to each capsule's surface
    nearest = distance.argmin(axis=1)
    weights = np.exp(-(distance - distance[np.arange(len(vertices)), nearest, None]) / (blend * radii[nearest, None]))
    weights /= weights.sum(axis=1, keepdims=True)
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, (len(bones), 3))
    positions = []
    for f in range(1, frames + 1):
        world = []
        for b in range(len(bones)):  # rest to pose of bone b: its parent's, then its own turn at its head
            turn = np.eye(4)
            turn[:3, :3] = Rotation.from_euler("xyz", [0.5 * np.sin(f / 4 + phase[b, 0]),
                                                       0.17 * np.sin(f / 5 + phase[b, 1]),
                                                       0.17 * np.cos(f / 6 + phase[b, 2])]).as_matrix()
            at, back = np.eye(4), np.eye(4)
            at[:3, 3], back[:3, 3] = heads[b], -heads[b]
            local = at @ turn @ back
            if parents[b] < 0:
                local[:3, 3] += [0.05 * f, 0, 0.03 * np.sin(f / 3)]
            world.append(local if parents[b] < 0 else world[parents[b]] @ local)
        moved = np.zeros_like(vertices)
        for b in range(len(bones)):
            moved += weights[:, b:b + 1] * (vertices @ world[b][:3, :3].T + world[b][:3, 3])
        positions.append(moved)
    truth = weights[faces].sum(axis=1).argmax(axis=1)
    return MeshAnimation(faces.astype(np.int64), np.stack(positions), name="quadruped"), truth, len(bones)


def shrinking_tube(frames: int = 12, end: float = 0.4) -> MeshAnimation:
    """:func:`tube` (radius 0.3, length 3 along z, centre caps) whose radius shrinks linearly from 1 to ``end``
    times its own over ``frames`` frames; its axis stays where it is."""
    vertices, faces = tube(around=32, rows=14, caps="centre")
    radius = np.linspace(1, end, frames)[:, None, None]
    return MeshAnimation(faces, vertices * np.concatenate([radius, radius, np.ones_like(radius)], axis=2),
                         name="shrinking-tube")


def squashed_barrel(squash: float = 0.25) -> MeshAnimation:
    """A barrel (:func:`tube` of radius 0.5 and length 3 along z, its radius 0.5 sqrt(1 - ((z - 1.5) / 1.6)^2)),
    three frames: as made, squashed along its length to ``squash`` of it about its middle and bulging sideways by
    ``squash``^-1/2 (a cartoon body landing: its volume kept), as made again."""
    vertices, faces = tube(around=32, rows=31, radius=0.5, caps="centre")
    profile = np.sqrt(np.clip(1 - ((vertices[:, 2] - 1.5) / 1.6) ** 2, 0, 1))
    barrel = vertices * np.column_stack([profile, profile, np.ones_like(profile)])
    squashed = barrel.copy()
    squashed[:, 2] = 1.5 + squash * (barrel[:, 2] - 1.5)
    squashed[:, :2] /= np.sqrt(squash)
    return MeshAnimation(faces, np.stack([barrel, squashed, barrel]), name="squashed-barrel")
