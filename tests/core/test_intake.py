"""Intake hygiene: welding split vertices, dropping zero-area and repeated triangles, labels on the input's own."""

import numpy as np
import pytest
from rigs import flat_shaded, skin, tube

from animcollage.animation import MeshAnimation
from animcollage.cells.closure import build_cells
from animcollage.cli import main
from animcollage.errors import InputError
from animcollage.intake import clean
from animcollage.io import write_npz
from animcollage.segment.stage import segment
from animcollage.settings import Settings


@pytest.fixture(scope="module")
def rig():
    """A tube with fan-closed caps bent by three bones (its weights' dominant bone per vertex)."""
    return skin(*tube())


def test_a_flat_shaded_mesh_welds_back_to_the_smooth_one(rig):
    anim, _ = rig
    intake = clean(flat_shaded(anim))
    assert intake.mesh.n_vertices == anim.n_vertices and intake.mesh.n_faces == anim.n_faces
    assert intake.welded == 3 * anim.n_faces - anim.n_vertices
    # the same triangles in the same order, on the same positions in every frame
    np.testing.assert_array_equal(intake.mesh.positions[:, intake.mesh.faces], anim.positions[:, anim.faces])
    assert intake.mesh.manifold_report()["closed"] and not clean(anim).changed()


def test_vertices_that_meet_in_one_frame_only_stay_apart():
    """Two tetrahedra touching at a corner at rest that part later: a joint, not a split vertex."""
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    other = -tetra  # corner 0 at the origin too
    frames = [np.concatenate([tetra, other + [0, 0, -0.1 * f]]) for f in range(3)]
    anim = MeshAnimation(np.concatenate([faces, faces[:, ::-1] + 4]), np.stack(frames))
    assert clean(anim).mesh.n_vertices == 8
    touching = MeshAnimation(anim.faces, np.stack([frames[0]] * 3))
    assert clean(touching).mesh.n_vertices == 7


def test_zero_area_and_repeated_triangles_are_dropped_and_lend_their_labels(rig):
    anim, _ = rig
    n = anim.n_vertices
    a, b, c = anim.faces[5]
    middle = (anim.positions[:, [a]] + anim.positions[:, [b]]) / 2
    # a sliver on a side's midpoint (zero area in every frame), a repeat of triangle 7, one reversed, one with a
    # repeated corner
    faces = np.concatenate([anim.faces, [[a, n, b], anim.faces[7], anim.faces[7][::-1], [a, a, b]]])
    dirty = MeshAnimation(faces, np.concatenate([anim.positions, middle], axis=1))
    intake = clean(dirty)
    assert (intake.zero_area, intake.duplicates) == (2, 2) and intake.mesh.n_faces == anim.n_faces
    assert intake.mesh.n_vertices == anim.n_vertices  # the sliver's vertex is used by no triangle left
    labels = np.arange(intake.mesh.n_faces)
    back = intake.input_labels(labels)
    assert back.shape == (len(faces),) and np.array_equal(intake.mesh_labels(back), labels)
    assert back[-3] == back[-2] == back[7]  # repeats take their twin's label
    assert set(back[[-4, -1]]) <= set(back[np.flatnonzero((anim.faces == a).any(1) | (anim.faces == b).any(1))])
    assert "2 zero-area and 2 repeated triangles dropped" in intake.summary()


def test_tolerances_follow_the_size(rig):
    anim, _ = rig
    split = flat_shaded(anim)
    for scale in (1e-3, 1.0, 1e3):
        scaled = MeshAnimation(split.faces, scale * split.positions + 5 * scale)
        assert clean(scaled).mesh.n_vertices == anim.n_vertices, scale
    # a gap of 1e-5 of the size is an artist's gap, not a split vertex
    opened = split.positions.copy()
    opened[:, 0] += 1e-5 * np.linalg.norm(np.ptp(anim.positions[0], axis=0))
    assert clean(MeshAnimation(split.faces, opened)).mesh.n_vertices == anim.n_vertices + 1


def test_nothing_usable_is_one_error(tmp_path, capsys):
    flat = MeshAnimation(np.array([[0, 1, 2], [0, 2, 1]]), np.zeros((3, 3, 3)) + [[[0, 0, 0], [1, 0, 0], [2, 0, 0]]])
    with pytest.raises(InputError, match="zero area in every frame"):
        clean(flat)
    write_npz(tmp_path / "flat.npz", flat)
    assert main(["info", str(tmp_path / "flat.npz")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "zero area" in err and err.count("\n") == 1


@pytest.mark.slow
def test_a_flat_shaded_export_segments_as_the_smooth_mesh_and_its_labels_stay_the_input_s(rig, tmp_path, capsys):
    """The CLI runs the stages on the welded mesh: the labels of a flat-shaded copy are the smooth mesh's, one per
    input triangle, and that segmentation file builds the copy's cells."""
    anim, _ = rig
    write_npz(tmp_path / "smooth.npz", anim)
    write_npz(tmp_path / "flat.npz", flat_shaded(anim))
    for name in ("smooth", "flat"):
        assert main(["segment", str(tmp_path / f"{name}.npz"), "-k", "3", "--samples", "300",
                     "-o", str(tmp_path / f"{name}-seg.npz")]) == 0
    smooth, flat = (np.load(tmp_path / f"{n}-seg.npz")["face_labels"] for n in ("smooth", "flat"))
    assert flat.shape == (anim.n_faces,) and np.array_equal(smooth, flat)
    assert main(["cells", str(tmp_path / "flat.npz"), "--segmentation", str(tmp_path / "flat-seg.npz"),
                 "-o", str(tmp_path / "cells.npz")]) == 0
    assert main(["info", str(tmp_path / "flat.npz")]) == 0
    out = capsys.readouterr().out
    assert f"intake:     {3 * anim.n_faces - anim.n_vertices} vertices welded" in out


def test_a_segmentation_transfers_to_the_same_mesh_split_otherwise(rig):
    """Cells of the welded mesh from labels given on the input's triangles (a --segmentation file)."""
    anim, _ = rig
    intake = clean(flat_shaded(anim))
    labels = segment(intake.mesh, Settings(k=3, samples=300)).face_labels
    cells = build_cells(intake.mesh, intake.mesh_labels(intake.input_labels(labels)))
    assert len(cells) == 3
