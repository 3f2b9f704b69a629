"""Medial skeletons and closed animation cells: known answers, invariants, round trips, CLI contract."""

import json
import warnings

import numpy as np
import pytest
import trimesh

from animcollage import cli, geometry, mesh
from animcollage.animation import MeshAnimation
from animcollage.cells.closure import boundary_loops, build_cells, closure_ratios
from animcollage.cells.cell import Cell, group_sums, load_cells, save_cells
from animcollage.errors import InputError, InputWarning
from animcollage.io import write_npz
from animcollage.cells.skeleton import MedialSkeleton, frame_block, medial_depth, medial_skeleton, vertex_normals
from animcollage.settings import DEFAULTS, Settings


def face_labels_from_vertices(faces, vertex_labels):
    """(T,) int: the majority label of each triangle's corners."""
    f = vertex_labels[faces]
    return np.where(f[:, 0] == f[:, 1], f[:, 0], f[:, 2])


def assert_closed_cell(cell):
    """Every edge in exactly two triangles, once in each direction, and positive volume in every frame."""
    assert (mesh.edge_face_counts(cell.faces) == 2).all()
    directed = mesh.face_edges(cell.faces)
    assert len(np.unique(directed, axis=0)) == len(directed), "an edge runs twice the same way: bad orientation"
    assert (geometry.signed_volume(cell.faces, cell.positions.astype(float)) > 0).all()
    assert cell.faces.dtype == np.int32 and cell.positions.dtype == np.float32
    assert cell.positions.shape[1] == len(cell.source_vertex)


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@pytest.fixture(scope="module")
def cylinder_cells(cylinder):
    anim, vertex_labels = cylinder
    labels = face_labels_from_vertices(anim.faces, vertex_labels)
    return anim, labels, build_cells(anim, labels)


def test_cylinder_skeleton_lies_on_the_axis(cylinder):
    anim, _ = cylinder  # rest pose: radius 0.5 around the x axis, x in [-2, 2], open ends
    rest = medial_skeleton(anim)[0]
    off_axis = np.linalg.norm(rest[:, 1:], axis=1)
    inner = np.abs(anim.positions[0, :, 0]) < 1.5
    assert np.median(off_axis[inner]) < 0.02
    assert off_axis.max() < 0.25


def test_unique_edges_are_sorted_pairs_with_every_side_s_edge():
    faces = np.array([[2, 0, 1], [1, 3, 2]], np.int32)
    edges, side = mesh.unique_edges(faces)
    np.testing.assert_array_equal(edges, [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]])
    assert edges.dtype == np.int32
    np.testing.assert_array_equal(side, [[1, 0, 2], [3, 4, 2]])  # side j runs from corner j to j + 1


def test_vertex_face_incidence_sums_triangle_values_onto_corners():
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    incidence = mesh.vertex_face_incidence(faces, 5)
    np.testing.assert_array_equal(incidence @ np.array([1.0, 10.0]), [11, 1, 11, 10, 0])
    points = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.5], [3, 3, 3]])
    np.testing.assert_array_equal(vertex_normals(faces, points, incidence), vertex_normals(faces, points))


def test_group_sums_are_each_groups_volume_and_area_in_every_frame():
    """A 1 x 2 x 3 box and a unit cube far from the origin, the cube twice as large in frame 1: per group and frame
    the volume enclosed and the area; two groupings at once (each piece, then all in one group) sum alike."""
    box = trimesh.creation.box((1.0, 2.0, 3.0))
    cube = trimesh.creation.box((1.0, 1.0, 1.0))
    faces = np.concatenate([box.faces, cube.faces + len(box.vertices)])
    rest = np.concatenate([box.vertices, cube.vertices + [50.0, 0, 0]])
    grown = np.concatenate([box.vertices, 2 * cube.vertices + [50.0, 0, 0]])
    piece = np.repeat([0, 1], [len(box.faces), len(cube.faces)])
    volumes, areas = group_sums(faces, piece, 2, np.stack([rest, grown]))
    np.testing.assert_allclose(volumes, [[6, 1], [6, 8]], rtol=1e-12)
    np.testing.assert_allclose(areas, [[22, 6], [22, 24]], rtol=1e-12)
    both, both_areas = group_sums(faces, np.stack([piece, np.full_like(piece, 2)]), 3, np.stack([rest, grown]))
    np.testing.assert_allclose(both[:, :2], volumes, rtol=1e-12)
    np.testing.assert_allclose(both[:, 2], volumes.sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(both_areas[:, 2], areas.sum(axis=1), rtol=1e-12)


def test_medial_depth_is_the_largest_empty_inner_ball(cylinder):
    anim, _ = cylinder
    p, faces = anim.positions[2], anim.faces
    n = vertex_normals(faces, p)
    r, contact = medial_depth(p, n, mesh.face_edges(faces), max_radius=anim.diagonal(2))
    # brute force: the smallest ball through v and any other sample q, centred on v's inner normal line
    d = p[:, None] - p[None]
    along = 2 * np.einsum("vqi,vi->vq", d, n)
    through = np.where(along > 1e-12, np.einsum("vqi,vqi->vq", d, d) / np.where(along > 1e-12, along, 1), np.inf)
    np.testing.assert_allclose(r, np.minimum(through.min(axis=1), anim.diagonal(2)), rtol=1e-8)


def test_skeleton_blocks_are_the_whole_skeleton(cylinder):
    anim, _ = cylinder
    whole = medial_skeleton(anim, reference_frame=1)
    blocks = MedialSkeleton(anim, reference_frame=1)
    assert frame_block(anim.n_faces) >= 1 and frame_block(10 ** 9) == 1
    for start, stop in [(0, 1), (1, 4), (3, 5)]:
        np.testing.assert_array_equal(blocks.frames(start, stop), whole[start:stop])


@pytest.mark.slow
def test_skeleton_at_a_few_vertices_is_the_same_as_everywhere(horse):
    few = np.array([4000, 17, 8000, 18])  # any order; neighbours share their rings
    for smoothing in (10, 0):
        medial = MedialSkeleton(horse, smoothing_iterations=smoothing)
        focused = medial.at(few)
        assert len(focused.order) < horse.n_vertices
        np.testing.assert_array_equal(focused.frames(3, 7), medial.frames(3, 7)[:, few])
        # made for those vertices alone (depths measured on their rings only): the same again
        alone = MedialSkeleton(horse, smoothing_iterations=smoothing, vertices=few)
        assert not alone.known.all()
        np.testing.assert_array_equal(alone.frames(3, 7), focused.frames(3, 7))
    with pytest.raises(ValueError):
        alone.at([1000])


def test_a_shrinking_tube_s_skeleton_stays_on_its_axis_in_every_frame():
    """A tube whose radius shrinks to 0.4 of its own: the medial depth follows each frame, so the skeleton stays
    on the axis; the reference frame's depth alone would carry it past the axis, out of the thin tube."""
    from rigs import shrinking_tube

    anim = shrinking_tube()
    radius = np.linalg.norm(anim.positions[:, :32, :2], axis=2).mean(axis=1)  # (N,) the rim's radius
    inner = (anim.positions[0, :, 2] > 0.5) & (anim.positions[0, :, 2] < 2.5)
    medial = MedialSkeleton(anim, depth_frames=16)
    assert len(medial.key_frames) == anim.n_frames  # fewer frames than depth_frames: every one
    off_axis = np.linalg.norm(medial_skeleton(anim, depth_frames=16)[:, inner, :2], axis=2).max(axis=1)
    assert (off_axis < 0.1 * radius).all()
    kept = np.linalg.norm(medial_skeleton(anim, depth_frames=1)[-1, inner, :2], axis=1).max()
    assert kept > radius[-1]  # the first frame's depth in the last frame: outside the tube


def test_a_band_of_a_squashed_body_closes_to_a_volume_in_every_frame():
    """A barrel cut into three bands lands: squashed along its length to a quarter, it bulges sideways. At the first
    frame's medial depth the middle band's two closures reach past each other there, and close it to no volume;
    they go less deep instead (with the neighbours' across the same cuts), and every cell is closed, with volume,
    in every frame: none is a shell."""
    from rigs import squashed_barrel

    anim = squashed_barrel()
    middle = anim.positions[0][anim.faces].mean(axis=1)[:, 2]
    labels = np.digitize(middle, [1.25, 1.75])
    with warnings.catch_warnings():
        warnings.simplefilter("error", InputWarning)  # no shell
        cells = build_cells(anim, labels)
    for cell in cells:
        assert_closed_cell(cell)
        assert cell.binding == "cage"
        assert len(cell.source_vertex) < 2 * np.count_nonzero(cell.source_vertex >= 0)  # not the double layer of a shell
    # the three cells still meet: their volumes add up to the body's in every frame
    total = sum(geometry.signed_volume(c.faces, c.positions.astype(float)) for c in cells)
    np.testing.assert_allclose(total, geometry.signed_volume(anim.faces, anim.positions), rtol=1e-4)


def test_melting_horse_cells_stay_in_each_frame_s_body(horse):
    """The paper's Sect. 8: the gallop melting (bench/quality.py's horse-melt) cut by the gallop's segmentation.
    Every cell is sound in every frame, and at the frames where the body is flattest almost none of a cell lies
    outside that frame's body (with the reference frame's depth, closures of the flattened body reach out of it)."""
    from animcollage.metrics import solid_occupancy
    from animcollage.segment.stage import segment
    from animcollage.voxel import Grid, voxelize
    from bench.quality import melted

    anim = melted(horse)
    cells = build_cells(anim, segment(horse, Settings(k=35, samples=400)).face_labels, Settings(depth_frames=16))
    assert len(cells) == 35
    for cell in cells:
        _assert_sound(cell)
    for f in (anim.n_frames // 2, anim.n_frames - 1):
        grid = Grid.around(np.stack([anim.positions[f].min(axis=0), anim.positions[f].max(axis=0)]),
                           anim.diagonal(f) / 96, pad=4)
        body = solid_occupancy(anim.positions[f], anim.faces, grid)
        for cell in cells:
            solid = voxelize(cell.positions[f].astype(float), cell.faces, grid)
            assert np.count_nonzero(solid & ~body) <= 0.03 * np.count_nonzero(solid)


def test_cylinder_cells_are_closed_and_fill_the_cylinder(cylinder_cells):
    anim, labels, cells = cylinder_cells
    assert [c.patch for c in cells] == sorted(np.unique(labels).tolist())
    for c in cells:
        assert_closed_cell(c)
        own = c.source_vertex >= 0
        np.testing.assert_array_equal(c.positions[:, own], anim.positions[:, c.source_vertex[own]].astype(np.float32))
    # fans at the open ends cap the tube; fans on both sides of a cut meet: volumes add up to the 20-gon prism
    total = sum(geometry.signed_volume(c.faces, c.positions[0].astype(float)) for c in cells)
    prism = 4.0 * 0.5 * 20 * 0.25 * np.sin(2 * np.pi / 20)
    assert total == pytest.approx(prism, rel=0.03)


def test_band_has_two_ordered_loops(cylinder):
    anim, _ = cylinder
    centre_x = anim.positions[0][anim.faces].mean(axis=1)[:, 0]
    band = anim.faces[np.abs(centre_x) < 1.0]
    loops = boundary_loops(band)
    assert len(loops) == 2 and all(len(loop) == 20 for loop in loops)
    sides = {tuple(e) for e in mesh.face_edges(band)}
    for loop in loops:  # consecutive loop vertices are sides of the band's triangles, in their direction
        assert all((a, b) in sides for a, b in zip(loop, np.roll(loop, -1)))
    labels = (np.abs(centre_x) < 1.0).astype(int)
    cells = build_cells(anim, labels)
    assert (cells[1].source_vertex == -1).sum() == 2 * (20 + 1)  # per cut: its 20 skeleton points and a centre
    for c in cells:
        assert_closed_cell(c)


def test_loops_touching_at_a_vertex_are_split():
    bowtie = np.array([[0, 1, 2], [0, 3, 4]])
    loops = boundary_loops(bowtie)
    assert sorted(sorted(loop.tolist()) for loop in loops) == [[0, 1, 2], [0, 3, 4]]
    # an octahedron without two faces that share only its top vertex: two holes touching there
    points = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    faces = np.array([[2, 1, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    assert sorted(sorted(loop.tolist()) for loop in boundary_loops(faces)) == [[0, 2, 4], [1, 3, 4]]
    octa = MeshAnimation(faces, np.stack([points, points + [2, 0, 0]]))
    cells = build_cells(octa, np.zeros(6, int), skeleton=0.3 * octa.positions + [[[0, 0, 0]], [[1.4, 0, 0]]])
    assert (cells[0].source_vertex == -1).sum() == 2
    assert_closed_cell(cells[0])


def test_non_manifold_fin_is_closed_as_a_chain():
    # a closed tetrahedron with a fin on edge (0, 1): that edge has three triangles
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, -1, 0.5]])
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2], [0, 1, 4]])
    anim = MeshAnimation(faces, np.stack([points, points * 2]))
    (cell,) = build_cells(anim, np.zeros(5, int), skeleton=0.5 * anim.positions + [0, 0.3, 0.1])
    directed = mesh.face_edges(cell.faces)
    edges, side = mesh.unique_edges(cell.faces)
    net = np.bincount(side.ravel(), weights=np.sign(directed[:, 1] - directed[:, 0]), minlength=len(edges))
    assert (net == 0).all() and (mesh.edge_face_counts(cell.faces) % 2 == 0).all()
    assert (cell.source_vertex == -1).sum() == 1
    assert (geometry.signed_volume(cell.faces, cell.positions.astype(float)) > 0).all()


@pytest.mark.slow
def test_horse_cells_are_closed_including_its_holes(horse):
    from sklearn.cluster import KMeans

    centroids = horse.positions[0][horse.faces].mean(axis=1)
    labels = mesh.face_components(horse.faces, KMeans(12, n_init=1, random_state=0).fit_predict(centroids))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no patch of this segmentation is degenerate
        cells = build_cells(horse, labels)
    assert len(cells) == labels.max() + 1
    for c in cells:
        assert_closed_cell(c)
    # the horse's own holes (a 16-gon and a triangle) are loops too; closedness above covers them
    assert sorted(len(loop) for loop in boundary_loops(horse.faces)) == [3, 16]
    # neighbours share the ribbon of their cut, down to the skeleton, so the cells nearly add up to
    # the whole body (its holes fanned) in every frame, though these patches are not bands around
    # limbs; only the fans between the skeleton points leave a little out
    (whole,) = build_cells(horse, np.zeros(horse.n_faces, int))
    total = sum(geometry.signed_volume(c.faces, c.positions.astype(float)) for c in cells)
    share = total / geometry.signed_volume(whole.faces, whole.positions.astype(float))
    assert share.min() > 0.95 and share.max() < 1.0


def test_degenerate_flat_patch_warns_and_is_closed_as_a_shell():
    xs, ys = np.meshgrid(np.arange(4.0), np.arange(4.0))
    plane = np.stack([xs.ravel(), ys.ravel(), np.zeros(16)], axis=1)
    ids = np.arange(16).reshape(4, 4)
    quads = np.stack([ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]], axis=-1).reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    anim = MeshAnimation(faces, np.stack([plane, plane + [0, 0, 1]]), name="plane")
    labels = np.zeros(len(faces), int)
    labels[0] = 1  # a single triangle
    with pytest.warns(InputWarning, match="closed as a shell"):  # the command line shows it as one line
        cells = build_cells(anim, labels, skeleton=anim.positions)  # skeleton in the plane: fans are flat
    for c in cells:
        assert_closed_cell(c)


def test_a_thin_closed_piece_is_its_own_cell_even_where_it_folds_flat():
    """A closed slab 1/100 as thick as long (a feather), squashed to no volume in one frame and
    passing through itself in another, next to a thick box: both patches have no boundary loop,
    so each cell is its piece exactly (no shell, which would push a copy of the slab inward by
    more than its thickness, out through its far side)."""
    slab = trimesh.creation.box(extents=[1.0, 0.5, 0.01])
    box = trimesh.creation.box(extents=[0.5, 0.5, 0.5])
    faces = np.concatenate([slab.faces, box.faces + len(slab.vertices)])
    rest = np.concatenate([slab.vertices, box.vertices + [0, 0, 1]])
    flat, through = rest.copy(), rest.copy()
    flat[:len(slab.vertices), 2] = 0.0  # no volume
    through[:len(slab.vertices), 2] *= -1  # inside out: negative volume
    anim = MeshAnimation(faces, np.stack([rest, flat, through]), name="feather")
    labels = np.repeat([0, 1], [len(slab.faces), len(box.faces)])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no shell warning
        cells = build_cells(anim, labels)
    for cell, piece in zip(cells, (slice(0, len(slab.vertices)), slice(len(slab.vertices), None))):
        assert (cell.source_vertex >= 0).all()
        np.testing.assert_allclose(cell.positions, anim.positions[:, cell.source_vertex], atol=1e-6)
        np.testing.assert_array_equal(np.sort(cell.source_vertex), np.arange(len(rest))[piece])
        # the same triangles as the piece's, in the cell's own numbering
        np.testing.assert_array_equal(np.sort(np.sort(cell.source_vertex[cell.faces], axis=1), axis=0),
                                      np.sort(np.sort(faces[labels == cell.patch], axis=1), axis=0))
    volume = geometry.signed_volume(cells[0].faces, cells[0].positions.astype(float))
    np.testing.assert_allclose(volume, [0.005, 0.0, -0.005], atol=1e-6)


def test_shells_from_the_computed_skeleton_are_closed(cylinder):
    anim, vertex_labels = cylinder
    labels = face_labels_from_vertices(anim.faces, vertex_labels)
    with pytest.warns(InputWarning, match="closed as a shell"):  # every patch counts as degenerate
        cells = build_cells(anim, labels, Settings(min_volume_ratio=1e9))
    for c in cells:
        assert (c.source_vertex == -1).sum() == (c.source_vertex >= 0).sum()  # an inner copy of every vertex
        assert_closed_cell(c)


def test_rigid_motion_moves_each_cell_rigidly(cylinder):
    anim, vertex_labels = cylinder
    rest = anim.positions[0]
    motions = [(rotation([1, 2, 3], a), np.array([a, -2 * a, 0.5])) for a in (0.0, 0.7, 2.0)]
    rigid = MeshAnimation(anim.faces, np.stack([rest @ r.T + t for r, t in motions]), name="rigid")
    cells = build_cells(rigid, face_labels_from_vertices(anim.faces, vertex_labels))
    for c in cells:
        p = c.positions.astype(float)
        for (r, t), frame in zip(motions, p):
            np.testing.assert_allclose(frame, (p[0] - motions[0][1]) @ r.T + t, atol=1e-5)


def test_save_load_round_trip(tmp_path, cylinder_cells):
    _, _, cells = cylinder_cells
    save_cells(tmp_path / "cells.npz", cells)
    back = load_cells(tmp_path / "cells.npz")
    assert len(back) == len(cells)
    for a, b in zip(cells, back):
        assert isinstance(b, Cell) and a.patch == b.patch
        for name in ("faces", "positions", "source_vertex"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    with np.load(tmp_path / "cells.npz") as data:
        assert int(data["count"]) == len(cells) and data["cell_0_faces"].dtype == np.int32
    np.savez(tmp_path / "broken.npz", count=1)
    with pytest.raises(InputError, match="broken.npz: missing"):
        load_cells(tmp_path / "broken.npz")


def test_cli_cells(tmp_path, capsys, cylinder):
    anim, vertex_labels = cylinder
    write_npz(tmp_path / "cyl.npz", anim)
    labels = face_labels_from_vertices(anim.faces, vertex_labels).astype(np.int32)
    np.savez(tmp_path / "seg.npz", face_labels=labels, k=4)
    out, timings = tmp_path / "cells.npz", tmp_path / "t.json"
    assert cli.main(["cells", str(tmp_path / "cyl.npz"), "--segmentation", str(tmp_path / "seg.npz"),
                     "-o", str(out), "--timings", str(timings)]) == 0
    cells = load_cells(out)
    assert sorted(c.patch for c in cells) == sorted(np.unique(labels).tolist())
    assert set(json.loads(timings.read_text())) == {"cells"}

    np.savez(tmp_path / "short.npz", face_labels=labels[:-1], k=4)
    np.savez(tmp_path / "nolabels.npz", k=4)
    for bad in ("short.npz", "nolabels.npz", "missing.npz"):
        capsys.readouterr()
        code = cli.main(["cells", str(tmp_path / "cyl.npz"), "--segmentation", str(tmp_path / bad),
                         "-o", str(tmp_path / "bad_out.npz")])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("error: ") and bad in err and "Traceback" not in err
        assert not (tmp_path / "bad_out.npz").exists()


def _closed_piece(vertices, faces):
    """A cell that is a whole closed piece of the input: every vertex its own, no closure."""
    x = np.asarray(vertices, np.float32)
    return Cell(0, np.asarray(faces, np.int32), x if x.ndim == 3 else x[None], np.arange(x.shape[-2], dtype=np.int32))


def test_a_slab_is_a_sheet_bent_or_rolled_and_a_bar_is_not():
    slab = trimesh.creation.box(extents=[2.0, 0.02, 0.5]).subdivide_to_size(0.1)
    bar = trimesh.creation.box(extents=[2.0, 0.3, 0.3])
    assert _closed_piece(slab.vertices, slab.faces).binding == "surface"
    assert _closed_piece(bar.vertices, bar.faces).binding == "cage"
    x, y, z = slab.vertices.T
    frames = [slab.vertices]
    for a in (0.5, 1.5, 5.5):  # bent more and more, rolled into a near-closed tube at the last
        r = 2.0 / a
        frames.append(np.stack([(r - y) * np.sin(x / r), r - (r - y) * np.cos(x / r), z], axis=1))
    assert _closed_piece(np.stack(frames), slab.faces).binding == "surface"
    assert _closed_piece(frames[-1], slab.faces).binding == "surface"
    assert _closed_piece(slab.vertices * [1, 10, 1], slab.faces).binding == "cage"  # a board 1/2.5 as thick as wide


def _pipeline_cells(anim, k):
    """The cells of ``anim`` cut into ``k`` patches, as the pipeline makes them (cleaned input, default settings)."""
    from animcollage.intake import clean
    from animcollage.segment.stage import segment

    welded = clean(anim).mesh
    return build_cells(welded, segment(welded, Settings(k=k, samples=400)).face_labels)


def _assert_sound(cell):
    """Closed (every edge used equally often each way), oriented with positive volume, closure within the bound."""
    directed = mesh.face_edges(cell.faces)
    edges, side = mesh.unique_edges(cell.faces)
    net = np.bincount(side.ravel(), weights=np.sign(directed[:, 1] - directed[:, 0]), minlength=len(edges))
    assert (net == 0).all()
    assert (geometry.signed_volume(cell.faces, cell.positions.astype(float)) > 0).all()
    assert closure_ratios(cell).max() <= DEFAULTS.closure_area + 1e-9


def test_limbs_cut_across_long_thin_triangles_are_sound_solid_cells():
    """The rigged cylinder of a first rig: long thin quads (a subdivided cylinder's sides, 50 times as tall as
    wide) bent at two joints, caps fanned from a rim vertex. The cuts zigzag along the quads' long sides; the
    closures stay within the bound, and no limb is a sheet (a closure's pleats once made them 17-38 times the
    patch's area, and every piece a 'sheet')."""
    from rigs import skin, tube

    anim, _ = skin(*tube(around=64, rows=14))
    cells = _pipeline_cells(anim, 3)
    assert len(cells) == 3
    for cell in cells:
        _assert_sound(cell)
        assert cell.binding == "cage"


@pytest.mark.parametrize("case", ["n-gon fans", "slivers", "t-junctions", "many pieces"])
def test_cells_of_degenerate_inputs_are_sound(case):
    """Zero-area triangles, n-gon fans with collinear rims, T-junctions (a vertex on a neighbour's side, no
    triangle split), and many separate pieces: every cell is closed, outward, of positive volume, within the
    closure bound, at every frame."""
    from rigs import skin, tube

    vertices, faces = tube(around=24, rows=10, caps="fan")
    if case == "n-gon fans":  # the rims' straight runs: every second rim vertex on the chord of its neighbours
        rim = np.concatenate([np.arange(24), 9 * 24 + np.arange(24)])
        odd = rim[1::2]
        vertices[odd, :2] = (vertices[odd - 1, :2] + vertices[(odd + 1 - (odd % 24 == 23) * 24)][:, :2]) / 2
    elif case == "slivers":  # each side triangle's first side split at its midpoint, closed by a sliver
        a, b, c = faces[:200].T
        middle = len(vertices) + np.arange(200)
        vertices = np.concatenate([vertices, (vertices[a] + vertices[b]) / 2])
        faces = np.concatenate([faces[200:], np.stack([a, middle, c], 1), np.stack([middle, b, c], 1),
                                np.stack([b, middle, a], 1)])
    elif case == "t-junctions":  # the same midpoints, the slivers left out: the triangles across keep their sides
        a, b, c = faces[:200].T
        middle = len(vertices) + np.arange(200)
        vertices = np.concatenate([vertices, (vertices[a] + vertices[b]) / 2])
        faces = np.concatenate([faces[200:], np.stack([a, middle, c], 1), np.stack([middle, b, c], 1)])
    anim, _ = skin(vertices, faces, frames=6)
    if case == "many pieces":  # forty small tubes in a row, each bent by its own chain
        small = [skin(*tube(around=8, rows=4, radius=0.05, length=0.5), frames=6, length=0.5)[0] for _ in range(40)]
        anim = MeshAnimation(np.concatenate([a.faces + i * a.n_vertices for i, a in enumerate(small)]),
                             np.concatenate([a.positions + [0.2 * i, 0, 0] for i, a in enumerate(small)], axis=1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", InputWarning)  # T-junctions and pieces beyond k are warned about
        cells = _pipeline_cells(anim, 6)
    assert len(cells) == 6
    for cell in cells:
        _assert_sound(cell)


def test_a_thin_piece_cut_in_two_is_two_sheets(shared_data):
    """The chicken's largest thin piece (578 triangles, 0.006 of its breadth thick) cut across into two patches,
    as the segmentation may: each half is a sheet, as the whole piece is, though its closure down to a skeleton of
    vertex-sampled balls (which pass between the slab's vertices) reads each half 0.08 of its breadth thick."""
    from animcollage.io import load_animation

    d = shared_data / "chicken-crossing"
    whole = load_animation(d / "chicken.pc2", base=d / "base.obj")
    anim = MeshAnimation(whole.faces, whole.positions[::20])  # 20 frames spread over its walk
    piece = mesh.face_components(anim.faces)
    thin = 18
    assert (piece == thin).sum() == 578
    centre = anim.positions[0][anim.faces].mean(axis=1)
    labels = np.where(piece == thin, 100 + (centre[:, 0] > np.median(centre[piece == thin, 0])), piece)
    cells = {c.patch: c for c in build_cells(anim, labels)}
    assert cells[100].binding == cells[101].binding == "surface"


def test_one_depth_frame_is_the_reference_frame_s_depth_in_every_frame(cylinder):
    anim, _ = cylinder
    one = MedialSkeleton(anim, reference_frame=2)  # the default: one key frame
    np.testing.assert_array_equal(one.key_frames, [2])
    every = MedialSkeleton(anim, reference_frame=2, depth_frames=16)
    np.testing.assert_array_equal(every.key_frames, np.arange(anim.n_frames))
    np.testing.assert_array_equal(one.depths[0], every.depths[2])  # the same balls at the reference frame
    assert not np.allclose(every.depths[0], every.depths[2])  # the cylinder bends: its depths change
