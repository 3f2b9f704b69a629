"""The embedded demo creature: a procedural, skinned, galloping quadruped with known parts.

The surface is an implicit smooth union of round cones and ellipsoids (torso, neck, head
with ears, tail, four two-segment legs with hooves), meshed once by marching cubes into one
closed, outward-oriented triangle mesh. Each of the 12 parts is a bone; vertices are skinned
rigidly to their nearest part except in a narrow band at the joints (linear blend skinning),
and a looping gallop is played in place. The dominant bone of each triangle is the ground
truth for rigid segmentation.

Axes follow the horse data: Y up, +Z forward (the head), X to the creature's left; the
creature stands on y = 0 and is about 1.9 units from tail to nose.
"""

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skimage.measure import marching_cubes

from ..animation import MeshAnimation
from ..geometry import smooth_min
from ..mesh import face_adjacency, face_components

PART_NAMES = [
    "torso", "neck", "head", "tail",
    "front_left_upper", "front_left_lower", "front_right_upper", "front_right_lower",
    "hind_left_upper", "hind_left_lower", "hind_right_upper", "hind_right_lower",
]
_PARENT = [-1, 0, 1, 0, 0, 4, 0, 6, 0, 8, 0, 10]
# Smooth-union radius with which each part is blended into its parent (scene units).
_BLEND = [0.0, 0.08, 0.04, 0.04, 0.05, 0.02, 0.05, 0.02, 0.06, 0.02, 0.06, 0.02]
_LEGS = [("front", "left"), ("front", "right"), ("hind", "left"), ("hind", "right")]


@dataclass
class Creature:
    """A skinned, animated demo creature with ground-truth parts.

    Parameters
    ----------
    animation : MeshAnimation
        Closed triangle surface: faces (T, 3), positions (N, V, 3), looping (frame N would be frame 0).
    face_labels : (T,) int
        Ground-truth part of each triangle, 0..P-1: the dominant bone of its corners.
    part_names : list of str
        P part names; ``part_names[label]`` names a label.
    vertex_weights : (V, P) float
        Linear-blend skinning weights, rows sum to 1; exactly one-hot away from the joints.
    """

    animation: MeshAnimation
    face_labels: np.ndarray
    part_names: list
    vertex_weights: np.ndarray


def _round_cone(p, a, b, ra, rb):
    """(M,) approximate signed distance from points p (M, 3) to a cone from a (radius ra) to b (radius rb)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - a - t[:, None] * ab, axis=1) - (ra + t * (rb - ra))


def _ellipsoid(p, c, r):
    """(M,) approximate signed distance from points p (M, 3) to an axis-aligned ellipsoid (centre c, radii r)."""
    q = (p - np.asarray(c, float)) / np.asarray(r, float)
    k0 = np.linalg.norm(q, axis=1)
    k1 = np.linalg.norm(q / np.asarray(r, float), axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-12)


def _design(rng):
    """Skeleton and shape of one creature: joint pivots (P, 3) and, per part, a list of primitives.

    A primitive is ("cone", a, b, ra, rb) or ("ellipsoid", centre, radii). Proportions vary by a
    few per cent with ``rng``.
    """
    s_body, s_leg, s_neck, s_thick = 1.0 + 0.05 * rng.uniform(-1, 1, 4)
    x = 0.11 * s_thick  # distance of each leg's axis from the midline
    top, hoof = 0.07, 0.04
    shoulder = np.array([0.0, 0.92, 0.38 * s_body])
    hip = np.array([0.0, 0.95, -0.38 * s_body])
    neck_base = np.array([0.0, 1.1, 0.42 * s_body])
    poll = neck_base + s_neck * np.array([0.0, 0.36, 0.24])
    muzzle = poll + np.array([0.0, -0.22, 0.30])
    tail_root = np.array([0.0, 1.1, -0.54 * s_body])
    knee_y = top + (0.48 - top) * s_leg
    parts = [
        [("ellipsoid", (0, 1.0, 0), (0.2 * s_thick, 0.23 * s_thick, 0.5 * s_body)),
         ("ellipsoid", (0, 1.0, 0.3 * s_body), (0.2 * s_thick, 0.25 * s_thick, 0.25)),
         ("ellipsoid", (0, 1.03, -0.32 * s_body), (0.2 * s_thick, 0.23 * s_thick, 0.24))],
        [("cone", neck_base, poll, 0.14 * s_thick, 0.085 * s_thick)],
        [("cone", poll + (0, 0.02, 0.02), muzzle, 0.1 * s_thick, 0.06 * s_thick)]
        + [("cone", poll + (sx * 0.045, 0.05, -0.01), poll + (sx * 0.06, 0.15, -0.03), 0.03, 0.015)
           for sx in (1, -1)],
        [("cone", tail_root, tail_root + (0, -0.12, -0.14), 0.05, 0.04),
         ("cone", tail_root + (0, -0.12, -0.14), tail_root + (0, -0.45, -0.22), 0.04, 0.025)],
    ]
    pivots = [np.array([0.0, 1.0, 0.0]), neck_base, poll, tail_root]
    for end, side in _LEGS:
        sx = x if side == "left" else -x
        if end == "front":
            j0 = shoulder + (sx, 0, 0)
            j1 = np.array([sx, knee_y, shoulder[2] + 0.02])
            j2 = np.array([sx, top, shoulder[2] + 0.02])
            r_upper = (0.085, 0.05)
        else:
            j0 = hip + (sx, 0, 0)
            j1 = np.array([sx, knee_y - 0.03, hip[2] - 0.1])
            j2 = np.array([sx, top, hip[2] - 0.06])
            r_upper = (0.1, 0.048)
        parts.append([("cone", j0, j1, *(r * s_thick for r in r_upper))])
        parts.append([("cone", j1, j2, 0.043 * s_thick, 0.034 * s_thick),
                      ("ellipsoid", j2 + (0, hoof - top, 0.015), (0.045 * s_thick, 0.04, 0.055 * s_thick))])
        pivots += [j0, j1]
    return np.array(pivots), parts


def _part_distances(points, parts):
    """(M, P) signed distance of points (M, 3) to each part (smooth union of its primitives)."""
    out = np.empty((len(points), len(parts)))
    for j, prims in enumerate(parts):
        d = None
        for kind, *args in prims:
            di = _round_cone(points, *args) if kind == "cone" else _ellipsoid(points, *args)
            d = di if d is None else smooth_min(d, di, 0.05)
        out[:, j] = d
    return out


def _body_field(dist):
    """(M,) signed distance of the whole body from the per-part distances (M, P).

    Each part is smoothly blended into its parent only (a fillet at its joint); the pieces are
    then united by a plain minimum, so neighbouring legs never web together.
    """
    f = dist[:, 0]
    for j in range(1, dist.shape[1]):
        f = np.minimum(f, smooth_min(dist[:, j], dist[:, _PARENT[j]], _BLEND[j]))
    return f


def _surface(parts, resolution):
    """Closed outward-oriented mesh of the body: vertices (V, 3), faces (T, 3), its largest component."""
    ends = []
    for prims in parts:
        for kind, *args in prims:
            if kind == "cone":
                a, b, ra, rb = args
                ends += [np.asarray(a) - ra, np.asarray(a) + ra, np.asarray(b) - rb, np.asarray(b) + rb]
            else:
                c, r = np.asarray(args[0]), np.asarray(args[1])
                ends += [c - r, c + r]
    lo = np.min(ends, axis=0) - 3 * resolution
    hi = np.max(ends, axis=0) + 3 * resolution
    axes = [np.arange(lo[i], hi[i] + resolution, resolution) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    field = _body_field(_part_distances(grid, parts)).reshape([len(a) for a in axes])
    # For a field negative inside, "descent" is the choice that makes skimage's triangles face outward.
    verts, faces, _, _ = marching_cubes(field, level=0.0, spacing=(resolution,) * 3,
                                        gradient_direction="descent", allow_degenerate=False)
    verts += lo
    comp = face_components(faces)
    faces = faces[comp == np.bincount(comp).argmax()]
    used, faces = np.unique(faces, return_inverse=True)
    return verts[used], faces.reshape(-1, 3)


def _skin_weights(dist, band):
    """(V, P) skinning weights from the per-part distances (V, P) of the vertices.

    A part gets weight (1 - excess / band)^2, where excess is how much farther the vertex is from it
    than from its nearest part; rows are normalised, so they are one-hot away from the joints.
    """
    excess = dist - dist.min(axis=1, keepdims=True)
    w = np.clip(1.0 - excess / band, 0.0, None) ** 2
    return w / w.sum(axis=1, keepdims=True)


def _merge_islands(faces, labels):
    """(T,) int labels in which every label is one edge-connected piece.

    Pieces of a label other than its largest (a few triangles in the joint bands, where corners
    of three parts meet) take the label most of their neighbouring triangles have.
    """
    adj = face_adjacency(faces).tocoo()
    n_labels = labels.max() + 1
    while True:
        comp = face_components(faces, labels)
        n = comp.max() + 1
        size = np.bincount(comp, minlength=n)
        comp_label = np.zeros(n, int)
        comp_label[comp] = labels
        order = np.lexsort((-size, comp_label))  # by label, largest piece first
        first = np.r_[True, comp_label[order][1:] != comp_label[order][:-1]]
        island = np.ones(n, bool)
        island[order[first]] = False
        if not island.any():
            return labels
        sel = island[comp[adj.row]] & (labels[adj.col] != labels[adj.row])
        votes = sp.coo_matrix((np.ones(sel.sum()), (comp[adj.row[sel]], labels[adj.col[sel]])),
                              shape=(n, n_labels)).toarray()
        labels = np.where(island[comp], votes.argmax(axis=1)[comp], labels)


def _axis_rotation(axis, angle):
    """(N, 3, 3) rotations by ``angle`` (N,) radians about the unit vector along ``axis`` (3,)."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    s, c = np.sin(angle)[:, None, None], np.cos(angle)[:, None, None]
    return np.eye(3) + s * kx + (1 - c) * (kx @ kx)


def _gallop(phase, pivots, rng):
    """Bone transforms of a looping in-place gallop.

    Parameters
    ----------
    phase : (N,) float
        Cycle phase of each frame in radians (2 pi is one stride).
    pivots : (P, 3) float
        Joint positions of the rest pose.

    Returns
    -------
    rot : (N, P, 3, 3) float and shift : (N, P, 3) float
        World transform of each bone per frame: x -> rot @ x + shift.
    """
    deg = np.pi / 180.0
    lateral, up = (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)
    amp = 1.0 + 0.05 * rng.uniform(-1, 1, 3)
    # Footfall order of a transverse gallop (fraction of the stride), jittered slightly.
    leg_phase = 2 * np.pi * (np.array([0.22, 0.32, 0.0, 0.1]) + 0.02 * rng.uniform(-1, 1, 4))
    n = len(phase)
    local = [_axis_rotation(lateral, 4 * deg * np.sin(phase + 0.5)),                 # torso pitch
             _axis_rotation(lateral, 12 * deg * amp[0] * np.sin(phase)),             # neck nod
             _axis_rotation(lateral, 15 * deg * amp[0] * np.sin(phase + 1.3)),       # head nod
             _axis_rotation(up, 25 * deg * amp[1] * np.sin(phase + 0.8))
             @ _axis_rotation(lateral, 10 * deg * np.sin(2 * phase))]                # tail sway and lift
    for (end, _), lp in zip(_LEGS, leg_phase):
        q = phase - lp
        swing = (34 if end == "front" else 30) * deg * amp[2] * np.sin(q)  # positive: forward
        # The lower leg folds back (hoof up behind) while the leg swings forward, straight in stance.
        # (Folding a hind hoof forward would hit the front hoof of the same side in this gait.)
        fold = (65 if end == "front" else 45) * deg * ((1 + np.cos(q)) / 2) ** 2
        local.append(_axis_rotation(lateral, -swing))
        local.append(_axis_rotation(lateral, fold))
    rot = np.empty((n, len(pivots), 3, 3))
    shift = np.empty((n, len(pivots), 3))
    bob = np.zeros((n, 3))
    bob[:, 1] = 0.02 * np.sin(2 * phase)
    for b, (p, r) in enumerate(zip(pivots, local)):
        t_local = p - r @ p
        if _PARENT[b] < 0:
            rot[:, b], shift[:, b] = r, t_local + bob
        else:
            rp, tp = rot[:, _PARENT[b]], shift[:, _PARENT[b]]
            rot[:, b] = rp @ r
            shift[:, b] = np.einsum("nij,nj->ni", rp, t_local) + tp
    return rot, shift


def make_creature(n_frames: int = 48, seed: int = 0, resolution: float = 0.028,
                  joint_band: float = 0.03) -> Creature:
    """Build the demo quadruped and its looping in-place gallop.

    Parameters
    ----------
    n_frames : int
        Frames in one stride (at least 2; 48 at 24 fps is a 2 s loop). Frame ``n_frames`` would equal
        frame 0, and a pose depends only on its phase, so frame k of 48 is frame 2k of 96.
    seed : int
        Varies proportions (a few per cent) and gait (footfall phases, amplitudes) slightly;
        the same seed gives identical arrays.
    resolution : float
        Marching-cubes voxel size in scene units; the default gives about 10k triangles.
    joint_band : float
        Width of the skinning blend at the joints, in scene units of distance difference; the
        rest of each part is skinned rigidly to one bone.

    Returns
    -------
    Creature
        Animation (N = n_frames, 12 parts), per-triangle labels, part names and skinning weights.
    """
    if not (resolution > 0 and joint_band > 0):
        raise ValueError(f"resolution and joint_band must be positive, got {resolution} and {joint_band}")
    rng = np.random.default_rng(seed)
    pivots, parts = _design(rng)
    rest, faces = _surface(parts, resolution)
    weights = _skin_weights(_part_distances(rest, parts), joint_band)
    rot, shift = _gallop(2 * np.pi * np.arange(n_frames) / n_frames, pivots, rng)
    # Linear blend skinning: blend the bones' 3x4 affine maps per vertex, then apply them.
    affine = np.concatenate([rot, shift[..., None]], axis=3).reshape(n_frames, len(parts), 12)
    blended = (weights @ affine).reshape(n_frames, len(rest), 3, 4)
    positions = np.einsum("nvij,vj->nvi", blended[..., :3], rest) + blended[..., 3]
    # Triangle label: majority of its corners' dominant bones; ties go to the largest summed weight.
    votes = np.eye(len(parts))[weights.argmax(axis=1)][faces].sum(axis=1)
    labels = _merge_islands(faces, np.argmax(votes + 1e-3 * weights[faces].sum(axis=1), axis=1))
    anim = MeshAnimation(faces, positions, name=f"demo-creature-{seed}", fps=24.0)
    return Creature(anim, labels, list(PART_NAMES), weights)
