"""The procedural demo creature: a closed labelled surface with an articulated, looping gallop."""

import numpy as np
import pytest

from animcollage.data.creature import PART_NAMES, make_creature
from animcollage.geometry import signed_volume
from animcollage.mesh import face_adjacency, face_components


@pytest.fixture(scope="module")
def creature():
    return make_creature()


def rigid_fit(positions):
    """Best rigid motion (Kabsch) of frame 0 onto each frame of (N, V, 3) points.

    Returns the rotations (N, 3, 3), in the row-vector convention ``x0 @ rot``, and the RMS distance
    of the points to the fitted motion.
    """
    a = positions[0] - positions[0].mean(axis=0)
    b = positions - positions.mean(axis=1, keepdims=True)
    u, _, vt = np.linalg.svd(np.einsum("vi,nvj->nij", a, b))
    u[:, :, 2] *= np.sign(np.linalg.det(u @ vt))[:, None]
    rot = u @ vt
    return rot, float(np.sqrt(np.mean(np.sum((a @ rot - b) ** 2, axis=2))))


def part_vertices(faces, labels, part):
    return np.unique(faces[labels == part])


def test_surface_is_one_closed_manifold(creature):
    report = creature.animation.manifold_report()
    assert report["closed"], report
    assert report["components"] == 1
    assert report["degenerate_faces"] == 0 and report["unused_vertices"] == 0


def test_outward_orientation_and_near_constant_volume(creature):
    anim = creature.animation
    vol = signed_volume(anim.faces, anim.positions)
    assert (vol > 0).all()
    assert vol.max() / vol.min() < 1.05  # skinning barely changes the volume


def test_size_axes_and_timing(creature):
    anim = creature.animation
    assert 5000 <= anim.n_faces <= 20000
    assert anim.n_frames == 48 and anim.fps == 24
    lo, hi = anim.bounds()
    size = hi - lo
    assert 1.0 < size[2] < 2.5  # long along Z (forward), like the horse data
    assert size[1] > size[0]  # Y up: taller than wide
    feet = anim.positions[:, :, 1].min(axis=1)
    assert np.all(np.abs(feet) < 0.15)  # plays in place, near the ground plane y = 0
    torso = anim.positions[:, creature.vertex_weights[:, 0] == 1].mean(axis=1)
    assert np.ptp(torso[:, 2]) < 0.02 and np.ptp(torso[:, 1]) < 0.1  # no travelling, a slight bob


def test_labels_cover_parts_each_one_piece(creature):
    anim, labels = creature.animation, creature.face_labels
    assert creature.part_names == PART_NAMES and len(PART_NAMES) == 12
    assert labels.shape == (anim.n_faces,)
    assert set(np.unique(labels)) == set(range(len(PART_NAMES)))
    comp = face_components(anim.faces, labels)
    for part, name in enumerate(PART_NAMES):
        assert len(np.unique(comp[labels == part])) == 1, name


def test_weights_rigid_away_from_joints_and_match_labels(creature):
    w, faces = creature.vertex_weights, creature.animation.faces
    assert w.shape == (creature.animation.n_vertices, len(PART_NAMES))
    assert (w >= 0).all() and np.allclose(w.sum(axis=1), 1)
    assert (w.max(axis=1) == 1).mean() > 0.7  # most vertices follow exactly one bone
    corner_bones = w.argmax(axis=1)[faces]
    majority = (corner_bones == creature.face_labels[:, None]).sum(axis=1) >= 2
    assert majority.mean() > 0.99


@pytest.mark.slow
def test_deterministic_and_seeded(creature):
    again = make_creature()
    assert np.array_equal(again.animation.faces, creature.animation.faces)
    assert np.array_equal(again.animation.positions, creature.animation.positions)
    assert np.array_equal(again.face_labels, creature.face_labels)
    assert np.array_equal(again.vertex_weights, creature.vertex_weights)
    other = make_creature(seed=1)
    assert other.animation.manifold_report()["closed"]
    same_shape = other.animation.positions.shape == creature.animation.positions.shape
    assert not same_shape or not np.allclose(other.animation.positions, creature.animation.positions)


def test_loops_and_depends_only_on_phase(creature):
    p = creature.animation.positions
    step = np.linalg.norm(np.diff(p, axis=0), axis=2).max(axis=1)  # largest vertex move per frame step
    wrap = np.linalg.norm(p[0] - p[-1], axis=1).max()
    assert step.min() > 0
    assert wrap <= 1.2 * step.max()  # frame 47 -> 0 is an ordinary step, no jump
    double = make_creature(n_frames=96).animation.positions
    np.testing.assert_allclose(double[::2], p, atol=1e-9)


def test_parts_rigid_whole_body_articulated(creature):
    anim, labels = creature.animation, creature.face_labels
    diag = anim.diagonal()
    part_res = [rigid_fit(anim.positions[:, part_vertices(anim.faces, labels, k)])[1] / diag
                for k in range(len(PART_NAMES))]
    whole = rigid_fit(anim.positions)[1] / diag
    assert max(part_res) < 0.01, dict(zip(PART_NAMES, part_res))
    assert whole > 0.03 and whole > 5 * max(part_res)


def test_every_part_turns_relative_to_its_neighbours(creature):
    anim, labels = creature.animation, creature.face_labels
    adj = face_adjacency(anim.faces).tocoo()
    pairs = {tuple(sorted(p)) for p in zip(labels[adj.row], labels[adj.col]) if p[0] != p[1]}
    assert len(pairs) >= len(PART_NAMES) - 1  # the skeleton's joints at least
    rot = [rigid_fit(anim.positions[:, part_vertices(anim.faces, labels, k)])[0] for k in range(len(PART_NAMES))]
    for a, b in pairs:
        cos = (np.einsum("nij,nij->n", rot[a], rot[b]) - 1) / 2  # trace(Ra^T Rb) gives the relative angle
        angle = np.degrees(np.arccos(np.clip(cos, -1, 1))).max()
        assert angle > 10, (PART_NAMES[a], PART_NAMES[b], angle)


@pytest.mark.slow
def test_cli_info_reports_closed_demo(capsys):
    from animcollage.cli import main

    assert main(["info", "demo"]) == 0
    out = capsys.readouterr().out
    assert "manifold:   closed;" in out and "1 component(s)" in out
