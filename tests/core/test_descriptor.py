"""Spherical-harmonic descriptors: invariance, known band norms, distances, cache, CLI ``match``."""

import json

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from animcollage.cli import main
from animcollage.fit.descriptor import (
    cached_descriptor, descriptor_distance, descriptor_distances, shape_descriptor
)
from animcollage.errors import InputError
from animcollage.io import write_obj
from animcollage.library.catalogue import builtin_shapes


@pytest.fixture(scope="module")
def library():
    return {s.name: s for s in builtin_shapes()}


def _moved(vertices, seed):
    rng = np.random.default_rng(seed)
    rotation = Rotation.random(random_state=rng).as_matrix()
    return vertices @ rotation.T * rng.uniform(0.3, 3.0) + rng.uniform(-10, 10, 3)


def test_ball_has_only_band_zero_inside():
    ball = trimesh.creation.icosphere(subdivisions=4)
    d = shape_descriptor(ball.vertices, ball.faces)
    assert d.shape == (32, 16)
    inner = d[:12]  # spheres well inside the ball: occupancy 1 everywhere
    assert np.allclose(inner[:, 0], np.sqrt(4 * np.pi), rtol=1e-3)
    assert np.abs(inner[:, 1:]).max() < 1e-3
    assert d[-1].max() < 1e-6  # the outermost sphere (twice the RMS radius) is outside


def test_rotation_translation_scale_change_little_distinct_shapes_far(library):
    names = ["pear", "banana", "screw", "tire"]
    base = {n: shape_descriptor(library[n].vertices, library[n].faces) for n in names}
    for i, n in enumerate(names):
        moved = shape_descriptor(_moved(library[n].vertices, i), library[n].faces)
        assert descriptor_distance(base[n], moved) < 0.07, n
        others = [descriptor_distance(moved, base[m]) for m in names if m != n]
        assert min(others) > 2 * descriptor_distance(base[n], moved) + 0.05, n


def test_distance_is_zero_to_itself_and_symmetric(library):
    a = shape_descriptor(library["apple"].vertices, library["apple"].faces)
    b = shape_descriptor(library["bolt"].vertices, library["bolt"].faces)
    assert descriptor_distance(a, a) < 1e-12
    assert descriptor_distance(a, b) == pytest.approx(descriptor_distance(b, a))
    assert np.allclose(descriptor_distances(a, np.stack([a, b])), [descriptor_distance(a, a), descriptor_distance(a, b)])
    assert 0 < descriptor_distance(a, b) <= np.pi / 2


def test_flat_sheet_is_rejected():
    square = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    with pytest.raises(InputError, match="encloses"):
        shape_descriptor(square, np.array([[0, 1, 2], [0, 2, 3]]))


def test_cache_file_is_keyed_by_mesh_and_parameters(tmp_path, library):
    pear = library["pear"]
    d = cached_descriptor(pear.vertices, pear.faces, cache_dir=tmp_path)
    files = list((tmp_path / "descriptors").glob("*.npy"))
    assert len(files) == 1 and np.array_equal(np.load(files[0]), d)
    assert np.array_equal(d, shape_descriptor(pear.vertices, pear.faces))
    assert cached_descriptor(pear.vertices, pear.faces, cache_dir=tmp_path) is d  # in-process reuse
    other = cached_descriptor(pear.vertices, pear.faces, cache_dir=tmp_path, bandwidth=8)
    assert other.shape == (32, 8) and len(list((tmp_path / "descriptors").glob("*.npy"))) == 2


def test_cli_match_ranks_a_moved_shape_first(tmp_path, monkeypatch, capsys, library):
    monkeypatch.setenv("ANIMCOLLAGE_CACHE", str(tmp_path / "cache"))
    banana = library["banana"]
    write_obj(tmp_path / "query.obj", _moved(banana.vertices, 7), banana.faces)
    assert main(["match", str(tmp_path / "query.obj"), "--shapes", "fruit,screw"]) == 0
    ranking = json.loads(capsys.readouterr().out)
    assert ranking[0]["shape"] == "banana"
    distances = [r["distance"] for r in ranking]
    assert distances == sorted(distances)
    fruit = {s.name for s in library.values() if "fruit" in s.tags}
    assert {r["shape"] for r in ranking} == fruit | {"screw"}


@pytest.mark.slow
def test_cli_match_user_shapes_join_the_library(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ANIMCOLLAGE_CACHE", str(tmp_path / "cache"))
    torus = trimesh.creation.torus(1.0, 0.25)
    (tmp_path / "shapes").mkdir()
    write_obj(tmp_path / "shapes" / "ring.obj", torus.vertices, torus.faces)
    write_obj(tmp_path / "query.obj", _moved(torus.vertices, 3), torus.faces)
    assert main(["match", str(tmp_path / "query.obj"), "--shapes-dir", str(tmp_path / "shapes")]) == 0
    assert json.loads(capsys.readouterr().out)[0]["shape"] == "ring"


@pytest.mark.parametrize("text", ["v 0 0 0\nv 1 0 0\nf 1 2 9\n", "v 0 zero 0\n", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"])
def test_cli_match_bad_mesh_exits_2(tmp_path, monkeypatch, capsys, text):
    monkeypatch.setenv("ANIMCOLLAGE_CACHE", str(tmp_path / "cache"))
    (tmp_path / "bad.obj").write_text(text)
    assert main(["match", str(tmp_path / "bad.obj")]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err.startswith("error: ") and "Traceback" not in captured.err
