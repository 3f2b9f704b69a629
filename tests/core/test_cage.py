"""Offset cages: one closed, oriented 2-manifold around the cell, about the radius away, small."""

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components

from animcollage.animate.cage import offset_cage
from animcollage.geometry import signed_volume
from animcollage.mesh import edge_face_counts, face_components
from animcollage.animate.mvc import winding_numbers
from animcollage.settings import DEFAULTS


def one_fan_per_vertex(faces, n):
    """True when every directed edge has exactly one reverse twin and every vertex's triangles form one fan."""
    he = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)  # corner 3t+k: f[t,k] -> f[t,k+1]
    key = he[:, 0] * n + he[:, 1]
    order = np.argsort(key)
    rev = he[:, 1] * n + he[:, 0]
    pos = np.minimum(np.searchsorted(key[order], rev), len(key) - 1)
    if len(np.unique(key)) != len(key) or np.any(key[order][pos] != rev):
        return False
    twin = order[pos]  # corner of b in the twin triangle; a's corner there is the next one
    other = 3 * (twin // 3) + (twin % 3 + 1) % 3
    graph = sp.coo_matrix((np.ones(len(key)), (np.arange(len(key)), other)), shape=(len(key),) * 2)
    _, corner_fan = connected_components(graph, directed=False)
    fans = np.bincount(np.unique(np.stack([faces.ravel(), corner_fan], axis=1), axis=0)[:, 0], minlength=n)
    return bool(np.all(fans[np.unique(faces)] == 1))


def check_cage(cage_v, cage_f, cell_v, max_vertices=500):
    assert len(cage_v) <= max_vertices
    assert np.all(edge_face_counts(cage_f) == 2)
    assert face_components(cage_f).max() == 0
    assert one_fan_per_vertex(cage_f, len(cage_v))
    assert signed_volume(cage_f, cage_v) > 0
    assert winding_numbers(cage_v, cage_f, cell_v).min() > 0.999  # every cell vertex inside


def l_prism(thickness=0.5):
    """A closed L-shaped prism: [0,2]x[0,.5] union [0,.5]x[0,2], extruded along z."""
    outline = np.array([[0, 0], [2, 0], [2, 0.5], [0.5, 0.5], [0.5, 2], [0, 2]], float)
    v = np.vstack([np.c_[outline, np.zeros(6)], np.c_[outline, np.full(6, thickness)]])
    cap = [[3, i, i + 1] for i in (4, 0, 1)] + [[3, 5, 0]]  # fan from the reflex corner 3, ccw from +z
    bottom = [[a, c, b] for a, b, c in cap]
    top = [[a + 6, b + 6, c + 6] for a, b, c in cap]
    sides = [[i, (i + 1) % 6, (i + 1) % 6 + 6] for i in range(6)] + [[i, (i + 1) % 6 + 6, i + 6] for i in range(6)]
    return v, np.array(bottom + top + sides)


def box_distance(p, lo, hi):
    return np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0), axis=1)


def test_sphere_cage_sits_at_the_radius():
    s = trimesh.creation.icosphere(subdivisions=3)
    radius = 0.3
    cv, cf = offset_cage(s.vertices, s.faces, radius, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    check_cage(cv, cf, s.vertices)
    voxel = (2 + 2 * radius) / 64
    assert np.abs(np.linalg.norm(cv, axis=1) - 1 - radius).max() < voxel


def test_thin_capsule_is_held_whole():
    cell = trimesh.creation.capsule(height=2.0, radius=0.02, count=[12, 12])  # thinner than a voxel
    radius = 0.1
    cv, cf = offset_cage(cell.vertices, cell.faces, radius, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    check_cage(cv, cf, cell.vertices)
    z = np.clip(cv[:, 2], -1, 1)
    distance = np.linalg.norm(cv - np.c_[np.zeros((len(cv), 2)), z], axis=1) - 0.02  # to the capsule
    voxel = (2.04 + 2 * radius) / 64
    assert np.abs(distance - radius).max() < 1.5 * voxel


def test_concave_l_prism():
    v, f = l_prism()
    assert np.all(edge_face_counts(f) == 2) and signed_volume(f, v) > 0
    radius = 0.15
    cv, cf = offset_cage(v, f, radius, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    check_cage(cv, cf, v)
    distance = np.minimum(box_distance(cv, [0, 0, 0], [2, 0.5, 0.5]), box_distance(cv, [0, 0, 0], [0.5, 2, 0.5]))
    voxel = (2 + 2 * radius) / 64
    assert np.median(np.abs(distance - radius)) < voxel
    assert distance.min() > radius - 1.5 * voxel  # the inner corner is rounded over, never cut into


def test_separate_pieces_get_one_cage():
    s = trimesh.creation.icosphere(subdivisions=2)
    both = trimesh.util.concatenate([s, s.copy().apply_translation([3.0, 0, 0])])
    cv, cf = offset_cage(both.vertices, both.faces, 0.2, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    check_cage(cv, cf, both.vertices)


def test_budget_pitch_and_small_radius():
    v, f = l_prism()
    small = offset_cage(v, f, 0.15, DEFAULTS.cage_resolution, 150)
    check_cage(*small, v, max_vertices=150)
    fine, coarse = offset_cage(v, f, 0.15, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices, pitch=0.04), offset_cage(v, f, 0.15, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices, pitch=0.12)
    assert len(fine[0]) > 3 * len(coarse[0])
    check_cage(*fine, v, max_vertices=10 ** 6)
    check_cage(*coarse, v)
    tight = offset_cage(v, f, 0.01, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)  # below a voxel: the cage stands further off but still holds the cell
    check_cage(*tight, v)


def test_bad_input():
    v, f = l_prism()
    with pytest.raises(ValueError):
        offset_cage(v, f, 0.0, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    with pytest.raises(ValueError):
        offset_cage(v[:, :2], f, 0.1, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)


@pytest.mark.slow
def test_real_cells_of_the_horse(horse):
    from animcollage import cells

    centroids = horse.positions[0][horse.faces].mean(axis=1)
    labels = np.floor(centroids[:, 0] / np.ptp(centroids[:, 0]) * 6).astype(int)  # six slabs along x
    for cell in cells.build_cells(horse, labels)[::2]:
        v = cell.positions[0].astype(float)
        cv, cf = offset_cage(v, cell.faces, 0.05 * np.ptp(v, axis=0).max(), DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
        check_cage(cv, cf, v)


def test_cage_holds_a_shape_bulging_out_of_its_cell():
    cell = trimesh.creation.icosphere(subdivisions=3)
    shape = trimesh.creation.box(extents=[2.6, 0.5, 0.5])  # sticks out of the unit sphere on both sides
    cv, cf = offset_cage(cell.vertices, cell.faces, 0.1, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices, holds=(shape.vertices, shape.faces))
    assert np.all(edge_face_counts(cf) == 2) and signed_volume(cf, cv) > 0
    assert winding_numbers(cv, cf, np.concatenate([cell.vertices, shape.vertices])).min() > 0.5
    alone, alone_faces = offset_cage(cell.vertices, cell.faces, 0.1, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    assert winding_numbers(alone, alone_faces, shape.vertices).max() < 0.5  # without it, the box ends are outside


def test_cage_holds_every_vertex_of_a_shape_exactly():
    """MeshDeform leaves a vertex outside its cage still, so a held shape's corners must be inside the cage exactly,
    not only their voxels: boxes turned every way in a sphere, at small radii (one of these left a corner out
    when held shapes were checked at voxel precision)."""
    from scipy.spatial.transform import Rotation

    cell = trimesh.creation.icosphere(subdivisions=3)
    for seed in (11, 12, 13):
        rng = np.random.default_rng(seed)
        shape = trimesh.creation.box(extents=rng.uniform(0.3, 1.4, 3))
        turn = Rotation.random(random_state=seed).as_matrix()
        shape.apply_transform(np.vstack([np.column_stack([turn, rng.normal(0, 0.1, 3)]), [0, 0, 0, 1]]))
        radius = rng.uniform(0.005, 0.05)
        cv, cf = offset_cage(cell.vertices, cell.faces, radius, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices,
                             holds=(shape.vertices, shape.faces))
        assert winding_numbers(cv, cf, np.concatenate([cell.vertices, shape.vertices])).min() > 0.5, seed
