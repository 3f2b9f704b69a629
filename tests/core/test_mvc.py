"""Mean value coordinates: the paper's formula, linear precision, special points, deformation."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from animcollage.animate.cage import offset_cage
from animcollage.geometry import signed_volume
from animcollage.animate.mvc import (
    ILL_CONDITIONED, closest_points, deform, mean_value_coordinates, surface_following, winding_numbers
)
from animcollage.settings import DEFAULTS


def ju_reference(v, f, x):
    """Unnormalised weights of one point, straight from Ju, Schaefer and Warren 2005 (Fig. 4)."""
    w = np.zeros(len(v))
    d = np.linalg.norm(v - x, axis=1)
    u = (v - x) / d[:, None]
    for t in f:
        theta = [2 * np.arcsin(np.linalg.norm(u[t[(i + 1) % 3]] - u[t[(i + 2) % 3]]) / 2) for i in range(3)]
        h = sum(theta) / 2
        c = [2 * np.sin(h) * np.sin(h - theta[i]) / (np.sin(theta[(i + 1) % 3]) * np.sin(theta[(i + 2) % 3])) - 1
             for i in range(3)]
        s = [np.sign(np.linalg.det(u[t])) * np.sqrt(max(1 - ci ** 2, 0)) for ci in c]
        if min(abs(si) for si in s) <= 1e-8:
            continue
        for i in range(3):
            j, k = (i + 1) % 3, (i + 2) % 3
            w[t[i]] += (theta[i] - c[j] * theta[k] - c[k] * theta[j]) / (d[t[i]] * np.sin(theta[j]) * s[k])
    return w


def blob():
    """A closed concave mesh: an icosphere with its radius modulated by +-40 %."""
    s = trimesh.creation.icosphere(subdivisions=3)
    v = s.vertices * (1 + 0.4 * np.sin(3 * s.vertices[:, [0]]) * np.cos(2 * s.vertices[:, [1]]))
    return v, s.faces


def meshes():
    cube = trimesh.creation.box(extents=[1.0, 2.0, 0.5])
    sphere = trimesh.creation.icosphere(subdivisions=2)
    torus = trimesh.creation.torus(major_radius=1.0, minor_radius=0.4, major_sections=24, minor_sections=12)
    return {"cube": (cube.vertices, cube.faces), "sphere": (sphere.vertices, sphere.faces),
            "blob": blob(), "torus": (torus.vertices, torus.faces)}


@pytest.mark.parametrize("name", ["cube", "sphere", "blob", "torus"])
def test_linear_precision_and_partition_of_unity_inside_and_outside(name):
    v, f = meshes()[name]
    rng = np.random.default_rng(1)
    lo, hi = v.min(axis=0), v.max(axis=0)
    x = rng.uniform(lo - 0.25 * (hi - lo), hi + 0.25 * (hi - lo), size=(300, 3))
    inside = winding_numbers(v, f, x) > 0.5
    assert 20 < inside.sum() < 280  # both kinds are exercised
    w = mean_value_coordinates(v, f, x)
    assert np.isfinite(w).all()
    assert np.allclose(w.sum(axis=1), 1, atol=1e-12)
    assert np.abs(w @ v - x).max() < 1e-9 * np.ptp(v, axis=0).max()


def test_far_outside_stays_finite_and_accurate():
    v, f = blob()
    rng = np.random.default_rng(6)
    direction = rng.normal(size=(50, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    for distance, tolerance in ((3.0, 1e-10), (30.0, 1e-6), (1e5, None)):
        x = direction * distance
        w = mean_value_coordinates(v, f, x)
        assert np.isfinite(w).all()
        if tolerance:
            assert np.abs(w @ v - x).max() < tolerance * distance


@pytest.mark.slow
def test_matches_the_papers_formula():
    v, f = blob()
    x = np.array([[0.1, -0.2, 0.3], [0.0, 0.0, 0.0], [2.0, 0.5, -0.4], [0.3, 1.6, 0.2]])
    w = mean_value_coordinates(v, f, x)
    for row, p in zip(w, x):
        ref = ju_reference(v, f, p)
        assert np.allclose(row, ref / ref.sum(), atol=1e-9)


def test_symmetric_point_gets_equal_weights():
    ico = trimesh.creation.icosahedron()  # 12 equivalent vertices around the centre
    w = mean_value_coordinates(ico.vertices, ico.faces, [[0.0, 0.0, 0.0]])
    assert np.allclose(w, 1 / 12, atol=1e-12)


def test_positive_inside_a_convex_mesh_and_signed_outside():
    cube = trimesh.creation.box()
    rng = np.random.default_rng(2)
    w_in = mean_value_coordinates(cube.vertices, cube.faces, rng.uniform(-0.45, 0.45, (200, 3)))
    assert w_in.min() > 0
    w_out = mean_value_coordinates(cube.vertices, cube.faces, [[1.5, 0.2, 0.1], [0.0, 0.0, 3.0]])
    assert (w_out < 0).any(axis=1).all()  # beyond the mesh some weights must be negative


def test_points_on_a_face_an_edge_and_a_vertex():
    v, f = blob()
    t, t2 = f[10], f[200]
    bary = np.array([0.2, 0.3, 0.5])
    on_face = bary @ v[t]
    on_edge = 0.25 * v[t2[0]] + 0.75 * v[t2[1]]
    rng = np.random.default_rng(3)
    general = rng.uniform(-0.3, 0.3, (40, 3))
    x = np.vstack([on_face, general[:20], v[7], on_edge, general[20:]])  # special rows amid ordinary ones
    w = mean_value_coordinates(v, f, x)
    expected = np.zeros(len(v))
    expected[t] = bary
    assert np.allclose(w[0], expected, atol=1e-12)
    assert np.array_equal(w[21], np.eye(len(v))[7])
    expected = np.zeros(len(v))
    expected[t2[:2]] = [0.25, 0.75]
    assert np.allclose(w[22], expected, atol=1e-12)
    # ordinary rows are unaffected by their neighbours in the batch
    assert np.allclose(w[1:21], mean_value_coordinates(v, f, general[:20]), atol=1e-14)
    assert np.allclose(w[23:], mean_value_coordinates(v, f, general[20:], chunk=1), atol=1e-14)


def test_continuous_near_a_face_and_a_vertex():
    v, f = blob()
    t = f[10]
    normal = np.cross(v[t[1]] - v[t[0]], v[t[2]] - v[t[0]])
    normal /= np.linalg.norm(normal)
    centre = v[t].mean(axis=0)
    x = np.array([centre + e * normal for e in (1e-4, 1e-7, 1e-10, -1e-10, -1e-7)]
                 + [v[7] + e * normal for e in (1e-6, 1e-9, 1e-13)])
    w = mean_value_coordinates(v, f, x)
    assert np.isfinite(w).all()
    assert np.abs(w @ v - x).max() < 1e-7
    on_face = np.zeros(len(v))
    on_face[t] = 1 / 3
    assert np.abs(w[1:5] - on_face).max() < 1e-5
    assert np.abs(w[5:] - np.eye(len(v))[7]).max() < 1e-4


def test_affine_maps_of_the_cage_move_points_by_the_same_map():
    v, f = blob()
    rng = np.random.default_rng(4)
    x = rng.uniform(-2, 2, (100, 3))  # inside and outside
    w = mean_value_coordinates(v, f, x)
    maps = rng.normal(size=(3, 3, 3))
    shifts = rng.normal(size=(3, 1, 3))
    moved = deform(w, v @ maps.transpose(0, 2, 1) + shifts)
    assert moved.shape == (3, 100, 3)
    assert np.allclose(moved, x @ maps.transpose(0, 2, 1) + shifts, atol=1e-8)


def test_rigidly_moving_cell_moves_its_shape_rigidly():
    """The pipeline's chain: cell -> offset cage (outside the cell) -> shape (inside the cage)."""
    cell = trimesh.creation.capsule(height=1.0, radius=0.2, count=[12, 12])
    cage_v, cage_f = offset_cage(cell.vertices, cell.faces, 0.15, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    shape = trimesh.creation.icosphere(subdivisions=2).vertices * [0.25, 0.25, 0.6]
    w_cell = mean_value_coordinates(cell.vertices, cell.faces, cage_v)
    w_cage = mean_value_coordinates(cage_v, cage_f, shape)
    rng = np.random.default_rng(5)
    rot = np.stack([np.linalg.qr(rng.normal(size=(3, 3)))[0] for _ in range(4)])
    rot *= np.sign(np.linalg.det(rot))[:, None, None]  # proper rotations
    shift = rng.normal(size=(4, 1, 3))
    cell_t = cell.vertices @ rot.transpose(0, 2, 1) + shift
    shape_t = deform(w_cage, deform(w_cell, cell_t))
    assert np.abs(shape_t - (shape @ rot.transpose(0, 2, 1) + shift)).max() < 1e-8


def test_deform_shapes_and_errors():
    w = np.full((5, 4), 0.25)
    cage = np.arange(12.0).reshape(4, 3)
    assert deform(w, cage).shape == (5, 3)
    assert np.allclose(deform(w, cage), cage.mean(axis=0))
    assert deform(w, np.stack([cage, cage + 1])).shape == (2, 5, 3)
    with pytest.raises(ValueError):
        deform(w, cage[:3])
    with pytest.raises(ValueError):
        mean_value_coordinates(cage, [[0, 1, 4]], [[0.0, 0.0, 0.0]])


def test_winding_numbers():
    box = trimesh.creation.box()
    x = np.array([[0.0, 0.0, 0.0], [0.4, -0.3, 0.2], [2.0, 0.0, 0.0], [0.0, 0.6, 0.0]])
    assert np.allclose(winding_numbers(box.vertices, box.faces, x), [1, 1, 0, 0], atol=1e-12)
    assert np.allclose(winding_numbers(box.vertices, box.faces[:, ::-1], x), [-1, -1, 0, 0], atol=1e-12)


def test_zero_area_triangles_are_ignored():
    cube = trimesh.creation.box(extents=[1.0, 1.0, 1.0])
    v = cube.vertices
    f = np.concatenate([cube.faces, [[0, 0, 1], [0, 1, 1]]])  # two triangles with a repeated corner
    points = np.array([[0.1, 0.2, -0.1], [0.0, 0.0, 0.3], [2.0, 0.0, 0.0]])
    w = mean_value_coordinates(v, f, points)
    assert np.isfinite(w).all()
    np.testing.assert_allclose(w, mean_value_coordinates(v, cube.faces, points), atol=1e-12)
    np.testing.assert_allclose(winding_numbers(v, f, points), [1, 1, 0], atol=1e-9)


def test_surface_following_tames_ill_conditioned_rows():
    """Points on the axis of a thick pipe (outside it, in its hole) get mean value coordinates whose
    signed weights nearly cancel: a small wobble of the pipe flings them. surface_following puts them
    back where they are and follows the wobble no more than about it moves."""
    pipe = trimesh.creation.annulus(r_min=0.9, r_max=1.0, height=3.0, sections=32)
    around = trimesh.creation.icosphere(2)
    around.vertices *= [1.2, 1.2, 1.8]  # its poles lie on the pipe's axis, the rest outside the pipe
    plain = mean_value_coordinates(pipe.vertices, pipe.faces, around.vertices)
    assert (np.abs(plain).sum(axis=1) > ILL_CONDITIONED).sum() > 10
    np.testing.assert_allclose(surface_following(around.vertices, pipe.vertices, pipe.faces, pipe.vertices),
                               around.vertices, atol=1e-9)
    wobble = np.random.default_rng(0).normal(0.0, 0.01, pipe.vertices.shape)
    largest = np.linalg.norm(wobble, axis=1).max()
    assert np.linalg.norm(plain @ wobble, axis=1).max() > 2 * largest
    moved = surface_following(around.vertices, pipe.vertices, pipe.faces, pipe.vertices + wobble)
    # local frames tilt with the noise of the triangles they ride
    assert np.linalg.norm(moved - around.vertices, axis=1).max() < 2 * largest


def _thin_slab(n_frames=5, bend=1.2):
    """A slab 1/100 as thick as long (2 x 0.5 x 0.02), bent about the z axis by up to ``bend`` radians."""
    slab = trimesh.creation.box(extents=[2.0, 0.02, 0.5]).subdivide_to_size(0.1)
    x, y, z = slab.vertices.T
    frames = []
    for t in range(n_frames):
        a = bend * t / max(n_frames - 1, 1)
        if a == 0:
            frames.append(slab.vertices.copy())
            continue
        r = 2.0 / a  # the slab's mid-line becomes an arc of its own length
        angle = x / r
        frames.append(np.stack([(r - y) * np.sin(angle), r - (r - y) * np.cos(angle), z], axis=1))
    return slab, np.stack(frames)


@pytest.mark.slow
def test_a_thin_cell_moved_rigidly_moves_its_cage_rigidly():
    """Nearly every mean value coordinate row of a cage around a thin slab is ill-conditioned: those
    vertices ride the slab by local frames, which follow a rigid motion (and a uniform scaling) exactly."""
    slab, _ = _thin_slab()
    cage = trimesh.creation.icosphere(3)
    cage.vertices *= [1.1, 0.06, 0.3]
    plain = mean_value_coordinates(slab.vertices, slab.faces, cage.vertices)
    assert (np.abs(plain).sum(axis=1) > ILL_CONDITIONED).mean() > 0.1  # the ends of the slab, beyond its edges
    r = np.linalg.qr(np.random.default_rng(1).normal(size=(3, 3)))[0]
    moved = [slab.vertices @ r.T * s + shift for s, shift in ((1.0, [0.3, -2, 1]), (1.7, [0, 0, 0]))]
    got = surface_following(cage.vertices, slab.vertices, slab.faces, np.stack(moved))
    np.testing.assert_allclose(got[0], cage.vertices @ r.T + [0.3, -2, 1], atol=1e-9)
    np.testing.assert_allclose(got[1], 1.7 * cage.vertices @ r.T, atol=1e-9)


@pytest.mark.slow
def test_a_cage_follows_a_bending_thin_cell_and_keeps_its_volume():
    """A slab 1/100 as thick as long, bent by 70 degrees: raw mean value coordinates (all rows bad)
    shrank such cages to a few tens of percent of their volume; attached by local frames the cage
    keeps its volume within 10 % and stays about its offset from the slab."""
    slab, frames = _thin_slab()
    cage_v, cage_f = offset_cage(slab.vertices, slab.faces, 0.05, DEFAULTS.cage_resolution, DEFAULTS.cage_vertices)
    moved = surface_following(cage_v, slab.vertices, slab.faces, frames)
    volume = np.abs(signed_volume(cage_f, moved)) / abs(signed_volume(cage_f, cage_v))
    assert np.all(np.abs(volume - 1) < 0.10), volume
    # every cage vertex stays about the offset from the bent slab
    rest = cKDTree(trimesh.Trimesh(slab.vertices, slab.faces).sample(20000, seed=0)).query(cage_v)[0]
    bent = cKDTree(trimesh.Trimesh(frames[-1], slab.faces).sample(20000, seed=0)).query(moved[-1])[0]
    assert np.abs(bent - rest).max() < 0.5 * 0.05 + 0.02, np.abs(bent - rest).max()


def test_closest_points_land_on_a_box_and_an_inset_beneath_it():
    """Points outside and inside a 2 x 1 x 1 box go to its nearest face; with an inset they lie that far within,
    whichever way the box's triangles turn, and beside an edge they go into the box, not along its faces."""
    box = trimesh.creation.box(extents=[2.0, 1.0, 1.0]).subdivide_to_size(0.1)
    points = np.array([[3.0, 0.1, 0.0], [0.0, 0.2, 5.0], [0.9, 0.0, 0.1], [-0.2, -0.45, 0.0]])
    on = np.array([[1.0, 0.1, 0.0], [0.0, 0.2, 0.5], [1.0, 0.0, 0.1], [-0.2, -0.5, 0.0]])
    np.testing.assert_allclose(closest_points(points, box.vertices, box.faces), on, atol=1e-12)
    inward = np.array([[-1, 0, 0], [0, 0, -1], [-1, 0, 0], [0, 1, 0]])
    edge = np.array([[3.0, 3.0, 0.05]])  # its nearest point is on the edge x = 1, y = 0.5
    for faces in (box.faces, box.faces[:, ::-1]):
        np.testing.assert_allclose(closest_points(points, box.vertices, faces, inset=0.1), on + 0.1 * inward,
                                   atol=1e-12)
        x, y, _ = closest_points(edge, box.vertices, faces, inset=0.1)[0]
        assert 0.9 < x < 1.0 - 0.03 and 0.4 < y < 0.5 - 0.03, (x, y)


def test_fast_winding_numbers_match_the_exact_ones_on_an_open_mesh():
    """A subdivided open hemisphere (a mask): the far field as dipoles of clusters gives the exact winding
    numbers to 0.02, and the same inside-ness wherever the exact value is not within 0.05 of 1/2."""
    from animcollage.animate.mvc import fast_winding_numbers

    sphere = trimesh.creation.icosphere(subdivisions=4)
    keep = sphere.triangles_center[:, 2] > -0.2
    faces = sphere.faces[keep]
    points = np.random.default_rng(0).uniform(-1.5, 1.5, (400, 3))
    exact = winding_numbers(sphere.vertices, faces, points)
    fast = fast_winding_numbers(sphere.vertices, faces, points, per_cluster=16)
    assert np.abs(exact - fast).max() < 0.02
    clear = np.abs(np.abs(exact) - 0.5) > 0.05
    assert np.array_equal(np.abs(exact[clear]) >= 0.5, np.abs(fast[clear]) >= 0.5)
