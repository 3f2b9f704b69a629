"""Rigid segmentation: known answers on real and synthetic data, invariants, the CLI contract."""

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from sklearn.metrics import adjusted_rand_score

from animcollage.animation import MeshAnimation
from animcollage.cli import main
from animcollage.errors import InputError, InputWarning
from animcollage.io import write_npz
from animcollage.mesh import face_adjacency
from animcollage.segment.patches import disconnected_patches, merge_patches
from animcollage.segment.spectral import pair_motion, sample_vertices
from animcollage.output.palette import patch_palette
from animcollage.segment.rigid import rigid_residual
from animcollage.segment.stage import analyse_motion, segment
from animcollage.settings import Settings


def vertex_labels(faces, face_labels, n_vertices):
    """(V,) label of the majority of each vertex's triangles."""
    votes = np.zeros((n_vertices, face_labels.max() + 1))
    np.add.at(votes, (faces.ravel(), np.repeat(face_labels, 3)), 1)
    return votes.argmax(axis=1)


def rigidly_moved(anim, n_frames=4, seed=0):
    """An animation whose every frame is a rigid motion of ``anim``'s frame 0."""
    rng = np.random.default_rng(seed)
    p = anim.positions[0]
    frames = [p @ Rotation.random(random_state=i).as_matrix().T + rng.normal(size=3) for i in range(n_frames)]
    return MeshAnimation(anim.faces, np.stack([p] + frames), name="rigid")


@pytest.fixture(scope="module")
def creature():
    from animcollage.data.creature import make_creature

    return make_creature()


@pytest.fixture(scope="module")
def quadruped():
    from rigs import quadruped

    return quadruped(leg_bones=3, blend=0.3, seed=0)


def test_cylinder_recovers_the_dominant_bones(cylinder):
    anim, bones = cylinder
    seg = segment(anim, Settings(k=4))
    assert seg.k == 4 and seg.requested_k == 4 and seg.eigengap_k is None
    assert adjusted_rand_score(bones, vertex_labels(anim.faces, seg.face_labels, anim.n_vertices)) >= 0.9
    corner = bones[anim.faces]  # a triangle's bone: most of its corners' (bench/segment.py's goal)
    assert adjusted_rand_score(np.where(corner[:, 1] == corner[:, 2], corner[:, 1], corner[:, 0]),
                               seg.face_labels) >= 0.95
    assert rigid_residual(anim, seg.face_labels) < rigid_residual(anim, segment(anim, Settings(k=4), refine=False).face_labels)


def blended_sphere(subdivisions=3, frames=12):
    """An ico sphere (radius 1) skinned to 3 bones along z (heads -0.9, -0.3, 0.3), every vertex blended.

    Each cap bone's weight falls with |z| as Blender's bone heat gives a UV sphere (bench/corpus.py's
    uvsphere: 1 at its pole, 0.95 at z = 0.98, 0.59 at 0.71, 0.36 at 0.56, 0.11 at the equator), the middle
    bone has the rest; bone i turns by the corpus rig's keyed bend. Returns the MeshAnimation and (T,) the
    dominant bone of each triangle (argmax of the weights summed over its corners, as the corpus's truth).
    """
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    at = [0, 0.195, 0.383, 0.556, 0.707, 0.831, 0.924, 0.981, 1]
    near, far = [0.11, 0.16, 0.23, 0.36, 0.59, 0.75, 0.86, 0.95, 1], [0.11, 0.07, 0.05, 0.02, 0, 0, 0, 0, 0]
    z = v[:, 2]
    low = np.where(z < 0, np.interp(-z, at, near), np.interp(z, at, far))
    up = np.where(z > 0, np.interp(z, at, near), np.interp(-z, at, far))
    weights = np.stack([low, 1 - low - up, up], axis=1)
    heads = [-0.9, -0.3, 0.3]
    frames_out = []
    for frame in range(1, frames + 1):
        world, moved = np.eye(4), np.zeros_like(v)
        for i in range(3):  # each bone turns at its head, after its parent
            turn, head, rest = np.eye(4), np.eye(4), np.eye(4)
            turn[:3, :3] = Rotation.from_euler("xyz", [0.6 * np.sin(frame / 4 + i), 0,
                                                       0.3 * np.cos(frame / 5 + i)]).as_matrix()
            head[2, 3] = heads[i] - (heads[i - 1] if i else 0.0)
            rest[2, 3] = heads[i]
            world = world @ head @ turn
            m = world @ np.linalg.inv(rest)
            moved += weights[:, i:i + 1] * (v @ m[:3, :3].T + m[:3, 3])
        frames_out.append(moved)
    return MeshAnimation(f, np.stack(frames_out), name="sphere"), weights[f].sum(axis=1).argmax(axis=1)


def test_a_sphere_whose_caps_are_all_blend_keeps_its_caps_to_their_bones():
    # Every cap vertex is part middle bone, so a plain fit of a cap patch leans to the middle bone's motion
    # and refinement grows the caps past the dominant-bone line; depth-weighted fits keep them.
    anim, bones = blended_sphere()
    seg = segment(anim, Settings(k=3))
    assert adjusted_rand_score(bones, seg.face_labels) >= 0.8
    assert disconnected_patches(anim.faces, seg.face_labels) == 0



def test_a_quadruped_at_k_bones_finds_its_bones_in_k_connected_patches(quadruped):
    # 17 bones; the body, half the triangles, blends into six joints. Pieces that straddle a joint, or a
    # merge price that grows with the patches' size, split the body and join bones across joints instead.
    anim, bones, n_bones = quadruped
    seg = segment(anim, Settings(k=n_bones))
    assert seg.k == n_bones and set(np.unique(seg.face_labels)) == set(range(n_bones))
    assert disconnected_patches(anim.faces, seg.face_labels) == 0
    assert adjusted_rand_score(bones, seg.face_labels) >= 0.9


@pytest.mark.parametrize("cut", [25, 50, 75])
def test_merging_rejoins_a_body_cut_in_two_rather_than_bones_at_a_joint(quadruped, cut):
    # The quadruped's bones, its body cut across at a percentile of its length: one merge down to the bone
    # count must give the bones back (the body's halves disagree only along their blended borders).
    anim, bones, n_bones = quadruped
    x = anim.positions[0][anim.faces].mean(axis=1)[:, 0]
    labels = bones.copy()
    labels[(bones == 0) & (x > np.percentile(x[bones == 0], cut))] = n_bones
    merged = merge_patches(analyse_motion(anim, Settings(k=n_bones)), labels, n_bones)
    assert adjusted_rand_score(bones, merged) == 1.0


def test_cylinder_auto_k_finds_four_bones(cylinder):
    seg = segment(cylinder[0], Settings(k="auto"))
    assert seg.eigengap_k == 4 and seg.requested_k is None


@pytest.mark.slow
def test_horse_beats_dem_bones_with_connected_patches(horse):
    seg = segment(horse, Settings(k=17))
    labels = seg.face_labels
    assert labels.dtype == np.int32 and labels.shape == (horse.n_faces,)
    assert set(np.unique(labels)) == set(range(seg.k)) and seg.k == 17
    assert disconnected_patches(horse.faces, labels) == 0
    assert rigid_residual(horse, labels) < 0.00788  # Dem Bones at k=17, see shared/data/README.md


@pytest.mark.slow
def test_creature_parts_are_recovered(creature):
    n_parts = len(creature.part_names)
    seg = segment(creature.animation, Settings(k=n_parts))
    assert adjusted_rand_score(creature.face_labels, seg.face_labels) > 0.95
    assert disconnected_patches(creature.animation.faces, seg.face_labels) == 0
    auto = segment(creature.animation, Settings(k="auto"), analysis=seg.analysis)
    assert auto.eigengap_k == auto.k == n_parts


@pytest.mark.parametrize("k", [3, 8, 15])
def test_k_patches_exactly_each_edge_connected(creature, k):
    seg = segment(creature.animation, Settings(k=k, samples=500))
    assert seg.k == k and set(np.unique(seg.face_labels)) == set(range(k))
    assert disconnected_patches(creature.animation.faces, seg.face_labels) == 0


@pytest.mark.slow
def test_a_new_k_reuses_the_motion_analysis_and_gives_what_a_fresh_run_gives(creature):
    anim = creature.animation
    first = segment(anim, Settings(k=12, samples=500))
    again = segment(anim, Settings(k=7, samples=500), analysis=first.analysis)
    assert again.analysis is first.analysis and again.k == 7
    assert np.array_equal(again.face_labels, segment(anim, Settings(k=7, samples=500)).face_labels)
    assert segment(anim, Settings(k=7, samples=500, seed=1), analysis=first.analysis).analysis is not first.analysis
    moved = MeshAnimation(anim.faces, anim.positions[::-1].copy())  # another animation: analysed afresh
    assert segment(moved, Settings(k=7, samples=500), analysis=first.analysis).analysis is not first.analysis


def separate_pieces(n_pieces=5, n_frames=6, seed=0):
    """``n_pieces`` separate tetrahedra in a row, each turning about its own random axis."""
    rng = np.random.default_rng(seed)
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    frames = []
    turns = [Rotation.random(random_state=i) for i in range(n_pieces)]
    for f in range(n_frames):
        frames.append(np.concatenate([(tetra - 0.3) @ (turns[i] ** (f / n_frames)).as_matrix().T
                                      + [3.0 * i, 0, 0] + rng.normal(0, 0.01, 3) for i in range(n_pieces)]))
    return MeshAnimation(np.concatenate([faces + 4 * i for i in range(n_pieces)]), np.stack(frames), name="pieces")


def test_more_separate_pieces_than_k_gives_k_patches_that_gather_pieces(tmp_path, capsys):
    anim = separate_pieces()
    with pytest.warns(InputWarning, match="5 separate pieces, more than k=3: [12] patch(es)? gathers? several"):
        seg = segment(anim, Settings(k=3, samples=20))
    assert seg.k == 3 and disconnected_patches(anim.faces, seg.face_labels) in (1, 2)
    assert np.array_equal(seg.face_labels.reshape(-1, 4), seg.face_labels[::4, None].repeat(4, axis=1))  # uncut
    write_npz(tmp_path / "pieces.npz", anim)
    assert main(["segment", str(tmp_path / "pieces.npz"), "-k", "3", "--samples", "20",
                 "-o", str(tmp_path / "seg.npz")]) == 0
    err = capsys.readouterr().err
    assert err.startswith("warning: pieces has 5 separate pieces") and err.count("\n") == 1


def test_scale_and_placement_do_not_matter(cylinder):
    anim = cylinder[0]
    moved = MeshAnimation(anim.faces, 250.0 * anim.positions + np.array([1e3, -2e3, 5e2]))
    assert np.array_equal(segment(anim, Settings(k=4)).face_labels, segment(moved, Settings(k=4)).face_labels)


def test_same_seed_same_labels(cylinder):
    anim = cylinder[0]
    a, b = segment(anim, Settings(k=3, samples=200, seed=5)), segment(anim, Settings(k=3, samples=200, seed=5))
    assert np.array_equal(a.face_labels, b.face_labels)
    assert np.array_equal(a.sample_vertices, b.sample_vertices)


def test_rigid_motion_has_nothing_to_segment(cylinder):
    with pytest.raises(InputError, match="no motion"):
        segment(rigidly_moved(cylinder[0]), Settings(k=2))
    still = MeshAnimation(cylinder[0].faces, np.stack([cylinder[0].positions[0]] * 3))
    with pytest.raises(InputError, match="no motion"):
        segment(still, Settings(k="auto"))


@pytest.mark.parametrize("k", [0, -2, 421, 2.5, True, "four"])
def test_bad_k_is_an_input_error(cylinder, k):
    with pytest.raises(InputError, match="k"):
        segment(cylinder[0], Settings(k=k))


def test_rigid_residual_known_answers(cylinder):
    assert rigid_residual(rigidly_moved(cylinder[0]), np.zeros(cylinder[0].n_faces, int)) < 1e-7  # float64 sums
    # A unit square (two triangles) that doubles in size: the best rigid fit of a patch leaves
    # each vertex |x - patch centroid| off in the second frame, none in the first.
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    anim = MeshAnimation(np.array([[0, 1, 2], [0, 2, 3]]), np.stack([square, 2 * square]))
    diagonal = np.sqrt(2)
    # One patch: 4 vertices at distance sqrt(1/2), over 2 frames.
    assert rigid_residual(anim, np.array([0, 0])) == pytest.approx(np.sqrt(4 * 0.5 / 8) / diagonal)
    # Two patches: 3 + 3 (patch, vertex) pairs, the shared vertices counted in both; each
    # triangle's squared distances to its centroid sum to 4/3.
    assert rigid_residual(anim, np.array([0, 1])) == pytest.approx(np.sqrt(2 * 4 / 3 / 12) / diagonal)


def test_disconnected_patches_counts_pieces():
    faces = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 2], [4, 5, 2]])  # a fan, each triangle touching the next
    assert disconnected_patches(faces, np.array([0, 0, 1, 1])) == 0
    assert disconnected_patches(faces, np.array([0, 1, 0, 1])) == 2
    assert disconnected_patches(faces, np.array([0, 1, 1, 0])) == 1


@pytest.mark.slow
def test_every_patch_edge_connected_and_palette_distinct(creature):
    anim = creature.animation
    seg = segment(anim, Settings(k=20, samples=600))
    assert disconnected_patches(anim.faces, seg.face_labels) == 0
    colours = patch_palette(anim.faces, seg.face_labels, 0)
    assert colours.shape == (seg.k, 4) and (colours >= 0).all() and (colours <= 1).all()
    adj = face_adjacency(anim.faces).tocoo()
    a, b = seg.face_labels[adj.row], seg.face_labels[adj.col]
    cross = a != b
    assert (np.abs(colours[a[cross]] - colours[b[cross]]).sum(axis=1) > 0).all()
    assert np.array_equal(colours, patch_palette(anim.faces, seg.face_labels, 0))


def test_samples_are_spread_and_statistics_streamed(cylinder):
    anim = cylinder[0]
    s = sample_vertices(anim.faces, anim.positions[0], 50, seed=1)
    assert len(np.unique(s)) == 50
    assert len(sample_vertices(anim.faces, anim.positions[0], 10**6, 0)) == anim.n_vertices
    mean, std = pair_motion(iter(anim.positions), s)  # any iterable of frames
    d = np.linalg.norm(anim.positions[:, s[:, None]] - anim.positions[:, s[None, :]], axis=3)
    i, j = np.triu_indices(50, 1)
    size = anim.diagonal(0)  # the sums of squares are exact to about 1e-15 of size^2
    assert np.allclose(mean, d.mean(axis=0)[i, j]) and np.allclose(std, d.std(axis=0)[i, j], atol=1e-7 * size)
    frames = np.random.default_rng(0).normal(size=(50, 3, 3)) * 10 + 100
    frames = np.concatenate([frames, frames[:, :1]], axis=1)  # vertex 3 is vertex 0 in every frame
    assert pair_motion(frames, np.arange(4))[1][2] == 0  # no stretch (not rounding noise, not nan)


def test_cli_writes_labels_and_timings(tmp_path, cylinder):
    write_npz(tmp_path / "cyl.npz", cylinder[0])
    out, timings = tmp_path / "seg.npz", tmp_path / "t.json"
    assert main(["segment", str(tmp_path / "cyl.npz"), "-k", "auto", "-o", str(out), "--timings", str(timings)]) == 0
    z = np.load(out)
    assert z["face_labels"].dtype == np.int32 and z["face_labels"].shape == (cylinder[0].n_faces,)
    assert int(z["k"]) == z["face_labels"].max() + 1 == 4
    assert set(json.loads(timings.read_text())) == {"segment"}


@pytest.mark.parametrize("k", ["0", "-1", "421", "x"])
def test_cli_bad_k_exits_2_without_output(tmp_path, cylinder, capsys, k):
    write_npz(tmp_path / "cyl.npz", cylinder[0])
    out = tmp_path / "seg.npz"
    assert main(["segment", str(tmp_path / "cyl.npz"), "-k", k, "-o", str(out)]) == 2
    assert not out.exists() and list(tmp_path.iterdir()) == [tmp_path / "cyl.npz"]
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1


def test_cli_no_motion_exits_2_without_output(tmp_path, cylinder, capsys):
    write_npz(tmp_path / "rigid.npz", rigidly_moved(cylinder[0]))
    out = tmp_path / "seg.npz"
    assert main(["segment", str(tmp_path / "rigid.npz"), "-k", "3", "-o", str(out)]) == 2
    assert not out.exists()
    assert "no motion" in capsys.readouterr().err


@pytest.mark.slow
def test_a_triangle_soup_segments_by_its_bones_in_memory_that_grows_with_it():
    """A rig whose every triangle is a piece of its own, shrunk a little so that no vertex welds (2,048 pieces): k
    patches follow the bones, each gathering the pieces near it, in memory that grows with the pieces, not with
    their square (a dense table of the face-poses' 57,836 pieces' patch pairs would take 27 GB)."""
    import tracemalloc

    from rigs import skin, tube
    from sklearn.metrics import adjusted_rand_score

    anim, bone = skin(*tube(around=32, rows=33), frames=8)
    corners = anim.positions[:, anim.faces]  # (N, T, 3, 3)
    centre = corners.mean(axis=2, keepdims=True)
    soup = MeshAnimation(np.arange(3 * anim.n_faces).reshape(-1, 3),
                         (centre + 0.9 * (corners - centre)).reshape(anim.n_frames, -1, 3), name="soup")
    tracemalloc.start()
    with pytest.warns(InputWarning, match=f"{anim.n_faces} separate pieces, more than k=3: [123] patch"):
        seg = segment(soup, Settings(k=3, samples=600))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    truth = np.array([np.bincount(bone[f], minlength=3).argmax() for f in anim.faces])
    assert seg.k == 3 and adjusted_rand_score(truth, seg.face_labels) > 0.8
    assert peak < 100e6, peak


def test_a_piece_that_rides_a_bone_joins_its_patch():
    """An eye: a small separate piece on the third bone of a three-bone tube. At k = 3 the patches follow the
    three bones, and the eye is in the third bone's patch, not a patch of its own (which left the tube two)."""
    import trimesh
    from rigs import skin, tube

    vertices, faces = tube()
    eye = trimesh.creation.icosphere(subdivisions=2, radius=0.06)
    both = np.concatenate([vertices, eye.vertices + [0.33, 0, 2.5]])
    anim, bone = skin(both, np.concatenate([faces, eye.faces + len(vertices)]))
    seg = segment(anim, Settings(k=3, samples=400))
    labels = seg.face_labels
    main = np.arange(len(faces))
    truth = np.array([np.bincount(bone[f], minlength=3).argmax() for f in faces])
    assert adjusted_rand_score(truth, labels[main]) > 0.9
    third = np.bincount(labels[main][truth == 2]).argmax()
    assert (labels[len(faces):] == third).all()


def test_a_feather_keeps_a_patch_of_its_own_though_it_rides_a_bone():
    """A thin closed slab (a feather) riding the third bone of a three-bone tube, as the eye does: at k = 3 it is
    still a patch of its own (a sheet rides its own surface, it needs its own cell), where the eye joins its bone's
    patch; at k = 4 the tube's three patches follow its bones."""
    import trimesh
    from rigs import skin, tube

    vertices, faces = tube()
    feather = trimesh.creation.box(extents=[0.01, 0.4, 0.6]).subdivide_to_size(0.1)
    both = np.concatenate([vertices, feather.vertices + [0.32, 0, 2.5]])
    anim, bone = skin(both, np.concatenate([faces, feather.faces + len(vertices)]))
    labels = segment(anim, Settings(k=3, samples=400)).face_labels
    assert len(np.unique(labels[len(faces):])) == 1 and labels[len(faces)] not in labels[:len(faces)]
    labels = segment(anim, Settings(k=4, samples=400)).face_labels
    truth = np.array([np.bincount(bone[f], minlength=3).argmax() for f in faces])
    assert adjusted_rand_score(truth, labels[:len(faces)]) > 0.9
    assert len(np.unique(labels[len(faces):])) == 1 and labels[len(faces)] not in labels[:len(faces)]
