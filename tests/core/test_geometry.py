"""The shared geometry helpers (animcollage.geometry), one known answer or invariant each."""

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from animcollage.geometry import (best_rotation, breadth, cross, inflate, kabsch, norm, signed_volume,
                                  smooth_min, tetra_volumes, thickness, triangle_areas, triangle_normals)

CUBE_V = np.array([(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
CUBE_F = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                   (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)])


def test_cross_is_the_cross_product():
    rng = np.random.default_rng(0)
    u, w = rng.normal(size=(2, 50, 4, 3))
    assert np.array_equal(cross(u, w), np.cross(u, w))


def test_norm_is_the_euclidean_length():
    u = np.random.default_rng(0).normal(size=(50, 4, 3))
    assert np.array_equal(norm(u), np.linalg.norm(u, axis=-1))
    assert norm(np.array([3.0, 4.0, 12.0])) == 13.0


def test_triangle_normals_and_areas_of_a_right_triangle():
    points = np.array([[0, 0, 0], [2, 0, 0], [0, 3, 0.0]])
    faces = np.array([[0, 1, 2], [0, 2, 1]])
    np.testing.assert_allclose(triangle_normals(faces, points), [[0, 0, 6], [0, 0, -6]])
    np.testing.assert_allclose(triangle_areas(faces, points), [3, 3])


def test_volumes_of_the_unit_cube_inside_out_and_over_frames():
    assert np.isclose(signed_volume(CUBE_F, CUBE_V), 1.0)
    assert np.isclose(signed_volume(CUBE_F[:, ::-1], CUBE_V), -1.0)
    frames = np.stack([CUBE_V, 2 * CUBE_V + 5])  # scaled by 2 and moved: 8 times the volume
    np.testing.assert_allclose(signed_volume(CUBE_F, frames), [1.0, 8.0])
    assert tetra_volumes(CUBE_F, frames).shape == (2, 12)


def test_kabsch_recovers_a_rigid_motion_and_never_reflects():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(40, 3))
    rotation = Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix()
    r, t = kabsch(p, p @ rotation.T + [1.0, 2.0, -3.0])
    np.testing.assert_allclose(r, rotation, atol=1e-12)
    np.testing.assert_allclose(t, [1.0, 2.0, -3.0], atol=1e-12)
    mirrored = p * [1, 1, -1]  # the best proper rotation, not the mirror that fits exactly
    r, _ = kabsch(p, mirrored)
    assert np.isclose(np.linalg.det(r), 1.0)
    assert np.isclose(np.linalg.det(best_rotation(rng.normal(size=(5, 3, 3)))), 1.0).all()


def test_smooth_min_is_the_minimum_away_from_the_blend_and_below_it_near():
    a, b = np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.05, 0.0])
    out = smooth_min(a, b, 0.2)
    assert out[0] == 0.0  # |a - b| >= k: plain minimum
    assert -0.05 <= out[2] < out[1] < 0.0  # within the blend: below both, by at most k / 4
    assert np.array_equal(smooth_min(a, b, 0.0), np.minimum(a, b))


def test_inflate_reaches_the_volume_along_the_normals():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=3)
    volume = 1.1 ** 3 * signed_volume(sphere.faces, sphere.vertices)  # of the sphere scaled to radius 1.1
    grown = inflate(sphere.faces, sphere.vertices, sphere.vertex_normals, volume)
    np.testing.assert_allclose(np.linalg.norm(grown, axis=1), 1.1, rtol=0.01)
    assert volume < signed_volume(sphere.faces, grown) < 1.03 * volume  # to first order: the area grows as it moves
    # a flat copy (a sphere squashed to a disc) asked for the sphere's volume moves by no more than an edge
    flat = sphere.vertices * [1.0, 1.0, 1e-3]
    edge = np.linalg.norm(flat[sphere.faces] - flat[np.roll(sphere.faces, -1, axis=1)], axis=-1).mean()
    moved = np.linalg.norm(inflate(sphere.faces, flat, sphere.vertex_normals, volume) - flat, axis=1)
    np.testing.assert_allclose(moved, edge)


def test_thickness_and_breadth_of_boxes():
    """Thickness is 2 volume / area (a slab's own thickness, nearly); breadth twice the RMS spread along the
    middle axis (a box's side over sqrt(3)), per frame for a sequence, and not changed by a rigid motion."""
    slab = trimesh.creation.box(extents=[2.0, 0.02, 0.5])
    assert np.isclose(thickness(slab.faces, slab.vertices), 2 * 0.02 / (2 * (0.04 + 0.01 + 1.0)))
    points = np.random.default_rng(0).uniform(-0.5, 0.5, size=(20000, 3)) * [2.0, 0.02, 0.5]
    assert abs(breadth(points) - 0.5 / np.sqrt(3)) < 0.01
    moved = np.stack([points, points @ Rotation.from_rotvec([0.3, 1.0, -0.5]).as_matrix().T + 4.0])
    assert np.allclose(breadth(moved), breadth(points))
    assert np.allclose(thickness(slab.faces, np.stack([slab.vertices, 3 * slab.vertices])),
                       np.array([1, 3]) * thickness(slab.faces, slab.vertices))
