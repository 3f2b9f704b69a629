"""Matching and fitting: representative frames, matching, PCA + ICP fit, volumetric IoU, assignments."""

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from animcollage.cells.cell import Cell
from animcollage.fit.descriptor import shape_descriptor
from animcollage.errors import InputError
from animcollage.fit.stage import Fit, fit_cells
from animcollage.fit.choose import assign_with_variety
from animcollage.fit.register import fit_shape, volume_iou
from animcollage.fit.match import match_cell, representative_frames
from animcollage.animate.mvc import closest_points
from animcollage.fit.conform import conform_shape, deviation, place
from animcollage.geometry import signed_volume
from animcollage.library.catalogue import builtin_shapes
from animcollage.library.model import select_shapes
from animcollage.settings import DEFAULTS, Settings
from animcollage.voxel import Grid, voxelize


def _bend(vertices, angle):
    """Bend a z-aligned mesh about the y axis: the part above z = 0 turns by ``angle`` * z."""
    x, y, z = vertices.T
    a = angle * np.clip(z, 0, None)
    return np.stack([x * np.cos(a) + np.clip(z, 0, None) * np.sin(a), y,
                     np.where(z > 0, -x * np.sin(a) + z * np.cos(a), z)], axis=1)


def _animated(mesh, n_frames=8, bend=0.6, seed=0):
    """A cell: ``mesh`` bending more and more over the frames, each frame moved rigidly at random."""
    rng = np.random.default_rng(seed)
    frames = []
    for t in range(n_frames):
        rotation = Rotation.random(random_state=rng).as_matrix()
        frames.append(_bend(mesh.vertices, bend * t / (n_frames - 1)) @ rotation.T + rng.normal(size=3))
    return np.stack(frames)


def test_representative_frames_are_distinct_deterministic_and_span_the_bend():
    positions = _animated(trimesh.creation.capsule(height=2.0, radius=0.3), n_frames=10, bend=1.2)
    for seed in range(4):
        frames = representative_frames(positions, 3, seed=seed)
        assert len(set(frames)) == 3 and list(frames) == sorted(frames)
        assert {0, 9} <= set(frames)  # the straightest and the most bent pose
        assert np.array_equal(frames, representative_frames(positions, 3, seed=seed))
    assert np.array_equal(representative_frames(positions, 20, 0), np.arange(10))


def test_representative_frames_ignore_rigid_motion():
    capsule = trimesh.creation.capsule(height=2.0, radius=0.3)
    a = _animated(capsule, n_frames=9, bend=1.0, seed=1)
    b = _animated(capsule, n_frames=9, bend=1.0, seed=2)  # same bends, other rigid motions
    assert np.array_equal(representative_frames(a, 4, seed=5), representative_frames(b, 4, seed=5))


def test_match_cell_picks_the_right_primitive():
    primitives = [trimesh.creation.box([0.6, 0.8, 2.0]), trimesh.creation.capsule(height=2.0, radius=0.4),
                  trimesh.creation.torus(1.0, 0.3), trimesh.creation.icosphere(3), trimesh.creation.cone(0.8, 2.0)]
    library = np.stack([shape_descriptor(m.vertices, m.faces) for m in primitives])
    for i in (0, 1, 4):  # the elongated ones, bent a little as a limb would
        cell = primitives[i]
        ranking = match_cell(cell.faces, _animated(cell, n_frames=6, bend=0.15, seed=i), library, Settings(representatives=3))
        assert ranking[0][0] == i
        assert [d for _, d, _ in ranking] == sorted(d for _, d, _ in ranking)
        assert all(0 <= t < 6 for _, _, t in ranking)


def test_match_cell_with_the_frames_given_ranks_as_it_would_choose_them():
    capsule = trimesh.creation.capsule(height=2.0, radius=0.4)
    positions = _animated(capsule, n_frames=6, bend=0.5, seed=3)
    library = np.stack([shape_descriptor(m.vertices, m.faces) for m in (capsule, trimesh.creation.icosphere(2))])
    frames = representative_frames(positions, 3, seed=1)
    assert match_cell(capsule.faces, positions, library, frames=frames) == match_cell(capsule.faces, positions, library, Settings(representatives=3, seed=1))
    assert {t for _, _, t in match_cell(capsule.faces, positions, library, frames=[2])} == {2}


@pytest.mark.parametrize("scaling", ["axes", "uniform"])
def test_fit_into_a_moved_scaled_copy_recovers_the_shape(scaling):
    shapes = {s.name: s for s in builtin_shapes()}
    for k, name in enumerate(["pear", "banana", "bolt"]):
        s = shapes[name]
        rotation = Rotation.random(random_state=k).as_matrix()
        target = s.vertices @ rotation.T * (0.5 + k) + [3.0, -1.0, 2.0]
        m = fit_shape(s.vertices, s.faces, target, s.faces, Settings(fill=1.0, seed=k), scaling=scaling)
        placed = s.vertices @ m[:3, :3].T + m[:3, 3]
        assert volume_iou(placed, s.faces, target, s.faces) > 0.9, name


def test_per_axis_scaling_fills_a_stretched_cell_better_than_a_similarity():
    s = next(x for x in builtin_shapes() if x.name == "apple")
    rotation = Rotation.random(random_state=4).as_matrix()
    target = (s.vertices * [0.5, 1.0, 2.5]) @ rotation.T  # an apple stretched along its own axes
    iou = {}
    for scaling in ("axes", "uniform"):
        m = fit_shape(s.vertices, s.faces, target, s.faces, Settings(fill=1.0, max_stretch=np.inf), scaling=scaling)
        iou[scaling] = volume_iou(s.vertices @ m[:3, :3].T + m[:3, 3], s.faces, target, s.faces)
    assert iou["axes"] > 0.9 and iou["uniform"] < 0.6


def test_default_fit_keeps_the_shape_recognisable():
    s = next(x for x in builtin_shapes() if x.name == "apple")
    target = s.vertices * [0.5, 1.0, 2.5]  # would need a stretch of 5
    m = fit_shape(s.vertices, s.faces, target, s.faces, Settings(fill=1.0))
    scales = np.linalg.svd(m[:3, :3], compute_uv=False)
    assert scales.max() / scales.min() <= DEFAULTS.max_stretch + 1e-9
    assert scales.max() / scales.min() > 1.5  # but it does stretch towards the cell


def test_larger_fill_covers_more_of_the_cell():
    s = next(x for x in builtin_shapes() if x.name == "cucumber")
    cell = trimesh.creation.box([0.5, 0.7, 2.0])  # a cucumber does not fill a box
    covered = []
    for fill in (1.0, 2.0, 4.0):
        m = fit_shape(s.vertices, s.faces, cell.vertices, cell.faces, Settings(fill=fill))
        placed = s.vertices @ m[:3, :3].T + m[:3, 3]
        iou = volume_iou(placed, s.faces, cell.vertices, cell.faces)
        shape_volume = abs(np.linalg.det(m[:3, :3])) * trimesh.Trimesh(s.vertices, s.faces).volume
        both = iou * (shape_volume + cell.volume) / (1 + iou)  # |A ∩ B| from the IoU and the two volumes
        covered.append(both / cell.volume)
    assert covered[0] < covered[1] < covered[2] and covered[2] > 0.9


def test_volume_iou_known_answers():
    box = trimesh.creation.box([1.0, 1.0, 1.0])
    assert volume_iou(box.vertices, box.faces, box.vertices, box.faces) == pytest.approx(1.0)
    assert volume_iou(box.vertices, box.faces, box.vertices + [0.5, 0, 0], box.faces, 80) == pytest.approx(1 / 3, abs=0.02)
    assert volume_iou(box.vertices, box.faces, box.vertices + [2.0, 0, 0], box.faces) == 0.0


@pytest.fixture(scope="module")
def two_cells():
    """Two animated cells: a bending capsule-like limb and a rigid ring; shapes: a few built-ins."""
    limb = trimesh.creation.capsule(height=2.0, radius=0.35)
    ring = trimesh.creation.torus(1.0, 0.3)
    cells = [Cell(p, m.faces.astype(np.int32), _animated(m, 6, bend, seed=p).astype(np.float32),
                  np.arange(len(m.vertices), dtype=np.int32)) for p, m, bend in ((0, limb, 0.3), (1, ring, 0.0))]
    return cells, select_shapes(builtin_shapes(), "cucumber,tire,apple,screw")


@pytest.mark.slow
def test_fit_cells_matches_and_fits(two_cells, tmp_path):
    cells, shapes = two_cells
    fits = fit_cells(cells, shapes, Settings(representatives=3), cache_dir=tmp_path)
    assert [f.cell for f in fits] == [0, 1]
    assert [f.shape for f in fits] == ["cucumber", "tire"]
    for f, cell in zip(fits, cells):
        assert f.matrix.shape == (4, 4) and 0 <= f.reference_frame < 6 and f.distance >= 0
        shape = next(s for s in shapes if s.name == f.shape)
        np.testing.assert_allclose(f.vertices, place(shape, f, cell))  # what a fit read back from a file remakes
        assert f.iou == pytest.approx(volume_iou(f.vertices, shape.faces, cell.positions[f.reference_frame],
                                                 cell.faces, 32))
        assert f.iou > 0.6


def test_conform_bends_a_shape_into_its_cell_and_keeps_its_detail():
    """An apple placed in a long box fills more of it the higher its conform; its bumps ride along."""
    apple = select_shapes(builtin_shapes(), "apple")[0]
    box = trimesh.creation.box((3.0, 1.0, 1.0))
    cell = Cell(0, box.faces.astype(np.int32), box.vertices[None].astype(np.float32), np.arange(8, dtype=np.int32))
    fit = Fit(0, "apple", 0, fit_shape(apple.vertices, apple.faces, box.vertices, box.faces), 0.0, 0.0)
    affine = place(apple, fit, cell, Settings(conform=0.0))
    np.testing.assert_allclose(affine, apple.vertices @ fit.matrix[:3, :3].T + fit.matrix[:3, 3])
    ious = [volume_iou(place(apple, fit, cell, Settings(conform=conform)), apple.faces, box.vertices, box.faces, 32)
            for conform in (0.0, 0.5, 1.0)]
    assert ious[0] < ious[1] < ious[2] and ious[2] > 0.85
    # the deformation is smooth: neighbouring vertices keep their offsets (edge vectors barely turn or stretch)
    bent = place(apple, fit, cell, Settings(conform=0.5))
    edges = apple.faces[:, :2]
    before, after = affine[edges[:, 1]] - affine[edges[:, 0]], bent[edges[:, 1]] - bent[edges[:, 0]]
    change = np.linalg.norm(after - before, axis=1) / np.linalg.norm(before, axis=1)
    assert np.median(change) < 0.15


def test_the_bend_stops_where_the_shape_would_stop_being_itself():
    """An apple wrapped onto a long box (conform 1) would become the box: its bend is taken back until its
    deviation from its best affine image and that image's anisotropy are within the bounds, and the part of
    the bend left is the most that stays within them; a bend within the bounds is kept whole."""
    apple = select_shapes(builtin_shapes(), "apple")[0]
    box = trimesh.creation.box((6.0, 1.0, 1.0))
    cell = Cell(0, box.faces.astype(np.int32), box.vertices[None].astype(np.float32), np.arange(8, dtype=np.int32))
    fit = Fit(0, "apple", 0, fit_shape(apple.vertices, apple.faces, box.vertices, box.faces), 0.0, 0.0)
    free = Settings(conform=1.0, max_deviation=np.inf, max_anisotropy=np.inf)
    wrapped = place(apple, fit, cell, free)
    r, kappa = deviation(apple.vertices, wrapped)
    assert r > 0.1 or kappa > 3  # unbounded, the apple is no longer an apple
    for bounds in (dict(max_deviation=0.1), dict(max_anisotropy=2.5), dict(max_deviation=0.05, max_anisotropy=2.2)):
        kept = place(apple, fit, cell, free.replace(**bounds))
        r, kappa = deviation(apple.vertices, kept)
        assert r <= free.replace(**bounds).max_deviation + 1e-9
        assert kappa <= free.replace(**bounds).max_anisotropy + 1e-9
        assert not np.allclose(kept, wrapped)
        affine = apple.vertices @ fit.matrix[:3, :3].T + fit.matrix[:3, 3]
        # the most of the bend that holds: a little more of it breaks a bound
        t = np.linalg.norm(kept - affine) / np.linalg.norm(wrapped - affine)
        r, kappa = deviation(apple.vertices, affine + min(t + 0.02, 1.0) * (wrapped - affine))
        assert r > free.replace(**bounds).max_deviation or kappa > free.replace(**bounds).max_anisotropy
    mild = Settings(conform=0.5, max_deviation=np.inf, max_anisotropy=np.inf)
    r, kappa = deviation(apple.vertices, place(apple, fit, cell, mild))
    np.testing.assert_array_equal(place(apple, fit, cell, mild.replace(max_deviation=r + 1e-6, max_anisotropy=kappa + 1e-6)),
                                  place(apple, fit, cell, mild))


def test_conform_pulls_what_sticks_out_of_the_body_onto_the_cell():
    """Where the body is the cell itself, the parts of an apple outside it are bent fully onto it, and what
    the bending leaves outside is pressed onto its surface: no vertex ends outside (no bound on the bend), or
    less of it (the default bounds); inside a body far larger than the apple, the apple only grows toward the
    cell."""
    apple = select_shapes(builtin_shapes(), "apple")[0]
    box = trimesh.creation.box((3.0, 1.0, 1.0))
    cell = Cell(0, box.faces.astype(np.int32), box.vertices[None].astype(np.float32), np.arange(8, dtype=np.int32))
    fit = Fit(0, "apple", 0, fit_shape(apple.vertices, apple.faces, box.vertices, box.faces), 0.0, 0.0)

    def inside(vertices):  # share of the placed apple's volume inside the box
        grid = Grid.fitting(np.array([vertices.min(0), vertices.max(0)]), 48)
        points = grid.points(voxelize(vertices, apple.faces, grid))
        return np.mean(np.all(np.abs(points) <= [1.5, 0.5, 0.5], axis=1))

    free = Settings(conform=0.5, max_deviation=np.inf, max_anisotropy=np.inf)  # no bound on the bend
    plain = place(apple, fit, cell, free)
    pulled = place(apple, fit, cell, free, body=(box.faces, box.vertices[None]))
    assert inside(plain) < 0.7 and inside(pulled) > 0.99 and np.all(np.abs(pulled) <= np.array([1.5, 0.5, 0.5]) + 1e-9)
    # within the default bounds the apple stays an apple, and sticks out less than it did
    bounded = place(apple, fit, cell, Settings(conform=0.5), body=(box.faces, box.vertices[None]))
    r, kappa = deviation(apple.vertices, bounded)
    assert r <= DEFAULTS.max_deviation + 1e-9 and kappa <= DEFAULTS.max_anisotropy + 1e-9
    assert inside(plain) < inside(bounded) < inside(pulled)
    big = trimesh.creation.box((30.0, 10.0, 10.0))
    grown = place(apple, fit, cell, free, body=(big.faces, big.vertices[None]))
    affine = apple.vertices @ fit.matrix[:3, :3].T + fit.matrix[:3, 3]
    # inside a body far larger than the apple, the bend only grows the apple toward the box: the grown apple
    # holds the placed one
    both = np.concatenate([affine, grown])
    grid = Grid.fitting(np.array([both.min(0), both.max(0)]), 64)
    held = voxelize(affine, apple.faces, grid)
    assert np.count_nonzero(held & voxelize(grown, apple.faces, grid)) > 0.98 * np.count_nonzero(held)
    assert signed_volume(apple.faces, grown) >= signed_volume(apple.faces, affine)
    np.testing.assert_allclose(place(apple, fit, cell, Settings(conform=0.0), body=(box.faces, box.vertices[None])),
                               place(apple, fit, cell, Settings(conform=0.0)))  # conform 0 keeps the library shape (the paper)


def test_the_bend_moves_no_vertex_past_its_cell_surface():
    """In the body, the bend moves each vertex by at most its share of its distance to the cell's surface
    (conform inside the body, all of it outside), in one step or several: a mean of the pulls near a vertex
    would carry it many times that far, through the cell (a shape pulled in from a neighbouring cell loses
    what it covered)."""
    box = trimesh.creation.box((3.0, 1.0, 1.0))
    for name in ("apple", "barrel", "banana"):
        shape = select_shapes(builtin_shapes(), name)[0]
        m = fit_shape(shape.vertices, shape.faces, box.vertices, box.faces)
        affine = shape.vertices @ m[:3, :3].T + m[:3, 3]
        gap = np.linalg.norm(closest_points(affine, box.vertices, box.faces) - affine, axis=1)
        in_box = np.all(np.abs(affine) <= [1.5, 0.5, 0.5], axis=1)
        assert 0 < np.count_nonzero(in_box) < len(affine)  # the fit reaches out of the box: both rules are met
        for body, share in ((lambda p: np.ones(len(p)), 0.5),  # all inside a body: conform's share
                            (lambda p: np.all(np.abs(p) <= [1.5, 0.5, 0.5], axis=1).astype(float), 1.0)):
            for steps in (1, 3):
                bent = conform_shape(affine, shape.faces, box.vertices, box.faces, 0.5, Settings(conform_steps=steps),
                                     body)
                moved = np.linalg.norm(bent - affine, axis=1)
                assert np.all(moved <= share * gap * (1 + 1e-9) + 1e-12)
                assert np.count_nonzero(moved > 1e-3) > len(affine) / 2  # it does bend


def test_assignments_override_matching(two_cells, tmp_path):
    cells, shapes = two_cells
    fits = fit_cells(cells, shapes, Settings(representatives=3), cache_dir=tmp_path, assignments={1: "screw"})
    assert [f.shape for f in fits] == ["cucumber", "screw"]
    with pytest.raises(InputError, match="no shape named 'pear'"):
        fit_cells(cells, shapes, cache_dir=tmp_path, assignments={0: "pear"})
    with pytest.raises(InputError, match="no such cell"):
        fit_cells(cells, shapes, cache_dir=tmp_path, assignments={7: "screw"})


def test_a_cell_without_volume_is_reported_by_number(two_cells, tmp_path):
    cells, shapes = two_cells
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], np.float32)
    flat = Cell(5, np.array([[0, 1, 2], [0, 2, 3]], np.int32), np.stack([square, square + 1]), np.arange(4, dtype=np.int32))
    with pytest.raises(InputError, match="cell 5: .*encloses"):
        fit_cells([cells[0], flat], shapes, cache_dir=tmp_path)


def _rigid_cell(patch, mesh_vertices, faces, n_frames=4, seed=0):
    """A cell that is ``mesh_vertices`` moved rigidly at random over the frames."""
    rng = np.random.default_rng(seed)
    frames = [mesh_vertices @ Rotation.random(random_state=rng).as_matrix().T * 1.7 + rng.normal(size=3)
              for _ in range(n_frames)]
    return Cell(patch, np.asarray(faces, np.int32), np.stack(frames).astype(np.float32),
                np.arange(len(mesh_vertices), dtype=np.int32))


@pytest.mark.slow
def test_a_cell_that_is_a_library_shape_gets_it_back(tmp_path):
    library = {s.name: s for s in builtin_shapes()}
    shapes = [library[n] for n in ("apple", "banana", "bolt", "can", "gear", "carrot")]
    cells = [_rigid_cell(i, library[n].vertices, library[n].faces, seed=i) for i, n in enumerate(("banana", "gear"))]
    fits = fit_cells(cells, shapes, Settings(representatives=3, fill=1.0), cache_dir=tmp_path)  # fill 1: the scale search aims at the overlap
    assert [f.shape for f in fits] == ["banana", "gear"]
    assert all(f.iou > 0.9 for f in fits), [f.iou for f in fits]  # voxels (32 across) blur a thin banana a little
    assert [f.shape for f in fit_cells(cells, shapes, Settings(representatives=3), cache_dir=tmp_path)] == ["banana", "gear"]


@pytest.mark.slow
def test_variety_when_several_shapes_fit_equally(tmp_path):
    import dataclasses

    apple = next(s for s in builtin_shapes() if s.name == "apple")
    twins = [dataclasses.replace(apple, name=f"apple{i}") for i in range(3)]  # the same shape three times
    cells = [_rigid_cell(i, apple.vertices, apple.faces, n_frames=3, seed=i) for i in range(6)]
    names = [f.shape for f in fit_cells(cells, twins, Settings(representatives=2, candidates=3), cache_dir=tmp_path)]
    assert max(names.count(n) for n in set(names)) <= 2, names
    alone = [f.shape for f in fit_cells(cells, twins, Settings(representatives=2, candidates=3, repetition=0,
                                                                max_share=1), cache_dir=tmp_path)]
    assert len(set(alone)) == 1  # without the repetition cost and the share bound every cell takes the same (first) twin


def test_variety_never_trades_a_good_fit_for_a_bad_one():
    scores = [np.array([0.8, 0.8 - 1.1 * DEFAULTS.repetition])] * 5  # worse by more than the repetition cost
    shape_of = [[0, 1]] * 5
    assert list(assign_with_variety(scores, shape_of, DEFAULTS.repetition, 1.0)) == [0] * 5
    even = [np.array([0.8, 0.79])] * 6
    picks = assign_with_variety(even, [[0, 1]] * 6, DEFAULTS.repetition, 1.0)
    assert sorted(np.bincount(picks, minlength=2)) == [3, 3]


def test_no_shape_takes_more_than_its_share_while_cells_have_other_candidates():
    rng = np.random.default_rng(0)
    scores = [np.sort(rng.uniform(0.5, 0.9, 5))[::-1] for _ in range(10)]  # shape 0 the best fit everywhere
    shape_of = [list(range(5))] * 10
    picks = assign_with_variety(scores, shape_of, DEFAULTS.repetition, 0.3)
    assert np.bincount(picks, minlength=5).max() == 3  # floor(0.3 * 10)
    loss = sum(s[0] - s[p] for s, p in zip(scores, picks))
    for _ in range(200):  # no other assignment within the bound costs less (the assignment is exact)
        other = rng.integers(0, 5, 10)
        if np.bincount(other, minlength=5).max() <= 3:
            assert sum(s[0] - s[p] for s, p in zip(scores, other)) + _use_cost(other, 10) >= loss + _use_cost(picks, 10) - 1e-9
    only = assign_with_variety([np.array([0.9])] * 4, [[0]] * 4, DEFAULTS.repetition, 0.3)
    assert list(only) == [0] * 4  # no other candidate: the shape exceeds its share


def _use_cost(picks, n):
    """The repetition cost of :func:`assign_with_variety` of the choice ``picks`` of ``n`` cells."""
    counts = np.bincount(picks)
    return DEFAULTS.repetition * (counts * (counts - 1) / 2).sum() / (n - 1)


@pytest.mark.slow
def test_locked_cells_are_never_changed(tmp_path):
    import dataclasses

    apple = next(s for s in builtin_shapes() if s.name == "apple")
    twins = [dataclasses.replace(apple, name=f"apple{i}") for i in range(2)]
    cells = [_rigid_cell(i, apple.vertices, apple.faces, n_frames=3, seed=i) for i in range(5)]
    locks = {0: "apple1", 1: "apple1", 2: "apple1", 3: "apple1"}  # apple1 overused by hand
    fits = fit_cells(cells, twins, Settings(representatives=2, candidates=2), cache_dir=tmp_path, assignments=locks)
    assert [f.shape for f in fits][:4] == ["apple1"] * 4
    assert fits[4].shape == "apple0"  # the free cell moves away from the overused shape, the locks stay
    picks = assign_with_variety([np.array([0.1, 0.9])] * 3, [[0, 1]] * 3, DEFAULTS.repetition, 1.0, locked={0, 1})
    assert list(picks[:2]) == [0, 0]
