"""Solid voxelisation: known volumes, agreement with an analytic inside test, robustness to holes."""

import numpy as np
import trimesh

from animcollage.voxel import Grid, ray_votes, voxelize, voxelize_fine


def test_box_volume_is_exact_on_aligned_grid():
    box = trimesh.creation.box(extents=[1.0, 2.0, 3.0])
    grid = Grid.fitting(box.bounds, 64)
    occ = voxelize(box.vertices, box.faces, grid)
    assert abs(occ.sum() * grid.voxel_volume - 6.0) / 6.0 < 0.03


def test_sphere_matches_analytic_inside_test():
    sphere = trimesh.creation.icosphere(subdivisions=4).apply_translation([0.3, -0.2, 0.1])
    grid = Grid.fitting(sphere.bounds, 60)
    occ = voxelize(sphere.vertices, sphere.faces, grid)
    distance = np.linalg.norm(grid.centers() - [0.3, -0.2, 0.1], axis=-1)
    clear = np.abs(distance - 1.0) > 2 * grid.pitch  # away from the faceted surface
    assert np.array_equal(occ[clear], distance[clear] < 1.0)


def test_a_small_hole_does_not_empty_the_solid():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    faces = sphere.faces[5:]  # punch a hole
    grid = Grid.fitting(sphere.bounds, 40)
    occ = voxelize(sphere.vertices, faces, grid)
    full = voxelize(sphere.vertices, sphere.faces, grid)
    assert (occ != full).sum() < 0.01 * full.sum()


def test_orientation_does_not_matter():
    box = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    grid = Grid.fitting(box.bounds, 20)
    assert np.array_equal(voxelize(box.vertices, box.faces, grid),
                          voxelize(box.vertices, box.faces[:, ::-1], grid))


def test_union_of_overlapping_meshes():
    a = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    b = trimesh.creation.box(extents=[1.0, 1.0, 1.0]).apply_translation([0.5, 0.0, 0.0])
    vertices = np.concatenate([a.vertices, b.vertices])
    faces = np.concatenate([a.faces, b.faces + len(a.vertices)])
    grid = Grid.fitting(np.array([vertices.min(0), vertices.max(0)]), 30)
    union = voxelize(vertices, faces, grid, union=True)
    parity = voxelize(vertices, faces, grid)
    assert abs(union.sum() * grid.voxel_volume - 1.5) < 0.1  # the overlap counts once
    assert abs(parity.sum() * grid.voxel_volume - 1.0) < 0.1  # parity cancels the overlap


def test_grid_points_are_the_set_voxel_centres_thinned_evenly():
    grid = Grid(np.array([0.5, 0.5, 0.5]), 1.0, (4, 4, 4))
    mask = np.zeros(grid.shape, bool)
    mask[1:3, 1:3, 1:3] = True
    points = grid.points(mask)
    np.testing.assert_allclose(points, 0.5 + np.argwhere(mask))
    thinned = grid.points(mask, most=3)
    assert len(thinned) == 3 and np.array_equal(thinned[[0, -1]], points[[0, -1]])
    assert len(grid.points(mask, most=100)) == 8


def test_ray_votes_count_the_rays_that_find_a_voxel_inside():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    grid = Grid.fitting(sphere.bounds, 24)
    votes = ray_votes(sphere.vertices, sphere.faces, grid)
    distance = np.linalg.norm(grid.centers(), axis=-1)
    assert votes.dtype == np.int8 and votes.min() >= 0 and votes.max() <= 3
    assert (votes[distance < 0.8] == 3).all() and (votes[distance > 1.1] == 0).all()
    assert np.array_equal(voxelize(sphere.vertices, sphere.faces, grid), votes >= 2)


def test_triangles_beyond_the_grid_change_nothing():
    sphere = trimesh.creation.icosphere(subdivisions=3)
    far = trimesh.creation.box(extents=[0.5, 0.5, 0.5]).apply_translation([0.0, 5.0, 5.0])  # beyond in y and z
    vertices = np.concatenate([sphere.vertices, far.vertices])
    faces = np.concatenate([sphere.faces, far.faces + len(sphere.vertices)])
    grid = Grid.fitting(sphere.bounds, 24)
    assert np.array_equal(voxelize(vertices, faces, grid), voxelize(sphere.vertices, sphere.faces, grid))


def test_a_surface_that_passes_through_itself_stays_solid_where_it_overlaps():
    from animcollage.metrics import _piece_occupancy

    a, b = trimesh.creation.box(extents=[1, 1, 1]), trimesh.creation.box(extents=[1, 1, 1])
    b.apply_translation([0.5, 0.3, 0.2])
    vertices = np.concatenate([a.vertices, b.vertices])
    faces = np.concatenate([a.faces, b.faces + len(a.vertices)])  # one surface, wound twice round the overlap
    grid = Grid.fitting(np.array([vertices.min(0), vertices.max(0)]), 24)
    centres = grid.centers()
    inside = _piece_occupancy(vertices, faces, grid)
    c = centres.reshape(-1, 3)
    union = (np.abs(c) < 0.5).all(axis=1) | (np.abs(c - [0.5, 0.3, 0.2]) < 0.5).all(axis=1)
    assert np.array_equal(inside.ravel(), union)
    assert not np.array_equal(voxelize(vertices, faces, grid).ravel(), union)  # ray parity loses the overlap


def test_voxelize_fine_refines_only_what_is_too_thin():
    """A cube fills 512 voxels at 16 along it; a slab 1/30 as thick as long fills 256 there and 1024 at 32; one
    too thin for the last grid comes back from it, empty."""
    cube = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    grid, inside = voxelize_fine(cube.vertices, cube.faces, 512)
    assert max(grid.shape) == 16 + 4 and np.count_nonzero(inside) >= 512  # (two voxels of padding each side)
    slab = trimesh.creation.box(extents=[1.0, 1 / 30, 1.0])
    grid, inside = voxelize_fine(slab.vertices, slab.faces, 512)
    assert max(grid.shape) == 32 + 4 and np.count_nonzero(inside) == 1024
    sliver = trimesh.creation.box(extents=[1.0, 1e-4, 1.0])
    grid, inside = voxelize_fine(sliver.vertices, sliver.faces, 512, finer=2)
    assert max(grid.shape) == 64 + 4 and not inside.any()
