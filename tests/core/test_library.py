"""Shape library: every built-in shape is a clean closed solid; selection, user shapes and the library CLI."""

import re

import numpy as np
import pytest
import trimesh

from animcollage.cli import main
from animcollage.errors import InputError
from animcollage.io import write_obj
from animcollage.library.colour import srgb_to_linear
from animcollage.library.model import DEFAULT_MATERIAL, PATTERNS, Material, select_shapes, user_shape
from animcollage.library.catalogue import builtin_shapes
from animcollage.library.load import library_shapes, load_shapes_dir
from animcollage.geometry import signed_volume
from animcollage.mesh import edge_face_counts, face_components, face_edges

SHAPES = builtin_shapes()
TETRA = np.array([[0, 0, 0], [2, 0, 0], [0, 1, 0], [0, 0, 1]], float)
TETRA_FACES = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def test_at_least_20_shapes_with_unique_file_safe_names_and_tags():
    names = [s.name for s in SHAPES]
    assert len(names) >= 20 and len(set(names)) == len(names)
    assert all(re.fullmatch(r"[a-z][a-z0-9_]*", n) for n in names)
    tags = {t for s in SHAPES for t in s.tags}
    assert not tags & set(names)  # a selection word is never both a name and a tag
    assert {"fruit", "industrial"} <= tags
    for s in SHAPES:
        assert sum(t in s.tags for t in ("round", "long", "flat")) == 1, s.name


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_shape_is_a_clean_closed_solid(shape):
    v, f = shape.vertices, shape.faces
    assert v.dtype == np.float64 and f.dtype == np.int64 and v.shape[1] == 3 and f.shape[1] == 3
    assert 500 <= len(f) <= 5000
    assert (edge_face_counts(f) == 2).all()  # watertight and 2-manifold
    assert len(np.unique(face_edges(f), axis=0)) == 3 * len(f)  # consistently oriented
    assert signed_volume(f, v) > 0  # outward
    assert (face_components(f) == 0).all()  # one piece
    assert np.array_equal(np.unique(f), np.arange(len(v)))  # no unused vertices
    mesh = trimesh.Trimesh(v, f, process=False)
    assert mesh.is_watertight and mesh.is_volume
    assert mesh.area_faces.min() > 1e-8
    # genus 1 exactly for shapes with a hole (V - E + F = 2 - 2 genus)
    assert mesh.euler_number == (0 if "hole" in shape.tags else 2)


@pytest.mark.parametrize("shape", SHAPES, ids=lambda s: s.name)
def test_shape_is_normalised_and_its_form_tag_fits_its_extents(shape):
    lo, hi = shape.vertices.min(axis=0), shape.vertices.max(axis=0)
    np.testing.assert_allclose(lo + hi, 0, atol=1e-12)
    assert (hi - lo).max() == pytest.approx(1.0)
    if "curved" in shape.tags:  # a bent shape's box says little about its thickness
        return
    e1, e2, e3 = np.sort(hi - lo)[::-1]
    form = "long" if e1 >= 1.7 * e2 else "flat" if e3 <= 0.55 * e2 else "round"
    assert form in shape.tags


CATALOGUE = [
    ('apple', 1562, 3120, 0.42308),
    ('pear', 1602, 3200, 0.1441),
    ('banana', 2102, 4200, 0.01274),
    ('lemon', 1242, 2480, 0.20456),
    ('orange', 1298, 2592, 0.48869),
    ('cherry', 1766, 3528, 0.15729),
    ('plum', 1162, 2320, 0.44802),
    ('grape', 1082, 2160, 0.36103),
    ('grapes', 2116, 4228, 0.11554),
    ('strawberry', 1402, 2800, 0.1621),
    ('watermelon', 1234, 2464, 0.26348),
    ('pumpkin', 1862, 3720, 0.31952),
    ('carrot', 1538, 3072, 0.01277),
    ('leaf', 2126, 4248, 0.01149),
    ('potato', 1874, 3744, 0.18093),
    ('onion', 1362, 2720, 0.21476),
    ('cucumber', 1730, 3456, 0.02218),
    ('eggplant', 1362, 2720, 0.13025),
    ('chili', 1906, 3808, 0.01301),
    ('screw', 2082, 4160, 0.02313),
    ('bolt', 2060, 4116, 0.02378),
    ('nut', 2112, 4224, 0.18033),
    ('washer', 1280, 2560, 0.04735),
    ('spring', 1812, 3620, 0.02139),
    ('barrel', 2312, 4620, 0.33287),
    ('bottle', 1922, 3840, 0.04417),
    ('can', 2066, 4128, 0.26401),
    ('gear', 1600, 3200, 0.11062),
    ('pipe', 2288, 4576, 0.04039),
    ('light_bulb', 2322, 4640, 0.17817),
    ('gas_cylinder', 1602, 3200, 0.06289),
    ('tire', 2320, 4640, 0.17369),
    ('traffic_cone', 1826, 3648, 0.08411),
    ('dumbbell', 1766, 3528, 0.02694),
]
"""The built-in catalogue as made when it was last changed on purpose: each shape's name, vertex and triangle counts
and volume (the shapes have unit extent), in the library's order."""
FINGERPRINT = ("import json; from animcollage.library import builtin_shapes; from animcollage.geometry import "
               "signed_volume; print(json.dumps([[s.name, len(s.vertices), len(s.faces), "
               "float(signed_volume(s.faces, s.vertices))] for s in builtin_shapes()]))")
"""A script printing :data:`CATALOGUE`'s columns of the catalogue it builds, as JSON."""


def _check_catalogue(rows):
    """``rows`` ([name, vertices, triangles, volume], …) are :data:`CATALOGUE`: same shapes, order and counts,
    volumes within 1e-5."""
    assert [tuple(row[:3]) for row in rows] == [row[:3] for row in CATALOGUE]
    np.testing.assert_allclose([row[3] for row in rows], [row[3] for row in CATALOGUE], atol=1e-5)


@pytest.mark.slow
def test_shapes_are_deterministic_read_only_constants():
    """The catalogue is the known one (:data:`CATALOGUE`), here and in another process with another hash seed (no
    unseeded randomness, no set order), and a caller can change neither the shapes nor the library's list."""
    import json
    import os
    import subprocess
    import sys

    _check_catalogue([[s.name, len(s.vertices), len(s.faces), signed_volume(s.faces, s.vertices)] for s in SHAPES])
    run = subprocess.run([sys.executable, "-c", FINGERPRINT], capture_output=True, text=True, check=True,
                         env={**os.environ, "PYTHONHASHSEED": "12345"}, cwd=os.getcwd())
    _check_catalogue(json.loads(run.stdout))
    with pytest.raises(ValueError):
        SHAPES[0].vertices[0, 0] = 1.0
    again = builtin_shapes()
    again.pop()
    assert len(builtin_shapes()) == len(SHAPES)


def test_materials_are_valid_and_patterns_complete():
    for s in SHAPES:
        m = s.material
        assert all(0 <= c <= 1 for c in m.base_color) and 0 <= m.roughness <= 1 and 0 <= m.metallic <= 1
        assert m.pattern is None or (m.pattern in PATTERNS and m.pattern_color is not None)
    assert {s.name: s.material.pattern for s in SHAPES}["strawberry"] == "seeds"
    with pytest.raises(InputError, match="pattern"):
        Material((0.5, 0.5, 0.5), 0.5, pattern="plaid", pattern_color=(1, 1, 1))
    with pytest.raises(InputError, match="colour"):
        Material((2.0, 0.5, 0.5), 0.5)


def test_select_by_names_and_tags_in_library_order():
    assert [s.name for s in select_shapes(SHAPES, "Apple")] == ["apple"]
    assert [s.name for s in select_shapes(SHAPES, "fastener")] == ["screw", "bolt", "nut", "washer"]
    picked = select_shapes(SHAPES, " screw , fruit")
    assert picked[-1].name == "screw" and {"fruit"} == {t for s in picked[:-1] for t in s.tags if t == "fruit"}
    assert len(picked) == 1 + sum("fruit" in s.tags for s in SHAPES)
    assert len(select_shapes(SHAPES, None)) == len(SHAPES)


@pytest.mark.parametrize("spec, message", [("fruit,kiwi", "'kiwi'"), (" , ", "no shape names")])
def test_select_rejects_unknown_words_and_lists_the_valid_ones(spec, message):
    with pytest.raises(InputError, match=message) as err:
        select_shapes(SHAPES, spec)
    assert "banana" in str(err.value) and "fastener" in str(err.value)


def test_export_then_load_round_trip(tmp_path, capsys):
    assert main(["library", "export", str(tmp_path / "lib"), "--shapes", "fruit,nut"]) == 0
    assert "wrote" in capsys.readouterr().out
    wanted = select_shapes(SHAPES, "fruit,nut")
    assert sorted(p.name for p in (tmp_path / "lib").iterdir()) == sorted(f"{s.name}.obj" for s in wanted)
    loaded = {s.name: s for s in load_shapes_dir(tmp_path / "lib")}
    assert set(loaded) == {s.name for s in wanted}
    for s in wanted:
        u = loaded[s.name]
        assert u.tags == ("user",) and len(u.vertices) == len(s.vertices) and np.array_equal(u.faces, s.faces)
        np.testing.assert_allclose(u.vertices, s.vertices, atol=1e-6)


def test_user_shape_is_normalised_and_flipped_outward(tmp_path):
    write_obj(tmp_path / "Wedge.obj", TETRA * 5 + 7, TETRA_FACES[:, ::-1])  # inside out, off-centre, big
    (s,) = load_shapes_dir(tmp_path)
    assert s.name == "Wedge" and s.material == DEFAULT_MATERIAL
    assert signed_volume(s.faces, s.vertices) > 0
    np.testing.assert_allclose(s.vertices.min(0) + s.vertices.max(0), 0, atol=1e-12)
    assert np.ptp(s.vertices, axis=0).max() == pytest.approx(1.0)
    assert [x.name for x in select_shapes(library_shapes(tmp_path), "user")] == ["Wedge"]


@pytest.mark.parametrize("faces, message", [
    (TETRA_FACES[:3], "not a closed surface"),
    (np.vstack([TETRA_FACES[:3], TETRA_FACES[3:, ::-1]]), "not consistently oriented"),
])
def test_user_shape_rejects_open_or_misoriented_meshes(faces, message):
    with pytest.raises(InputError, match=message):
        user_shape("t", TETRA, faces, where="t.obj")


def test_shapes_folder_reads_gltf_ply_and_textured_obj_as_closed_shapes(tmp_path):
    tetra = trimesh.Trimesh(TETRA, TETRA_FACES, process=False)
    tetra.export(tmp_path / "gem.glb")
    tetra.export(tmp_path / "pebble.ply")
    # A textured OBJ: every corner has its own texture coordinate, so the reader splits the vertices at seams.
    lines = [f"v {x} {y} {z}" for x, y, z in TETRA] + [f"vt {i / 12} 0.5" for i in range(12)]
    lines += [f"f {a + 1}/{3 * i + 1} {b + 1}/{3 * i + 2} {c + 1}/{3 * i + 3}"
              for i, (a, b, c) in enumerate(TETRA_FACES)]
    (tmp_path / "Textured.obj").write_text("\n".join(lines) + "\n")
    shapes = load_shapes_dir(tmp_path)
    assert [s.name for s in shapes] == ["gem", "pebble", "Textured"]
    assert all(len(s.vertices) == 4 and len(s.faces) == 4 and signed_volume(s.faces, s.vertices) > 0 for s in shapes)


def test_textured_obj_and_gltf_keep_their_image_and_corner_coordinates(textured_shapes, tmp_path):
    folder, image, uv = textured_shapes
    (shape,) = load_shapes_dir(folder)
    assert len(shape.vertices) == 8 and shape.uv.shape == (12, 3, 2)  # closed again, seams merged
    np.testing.assert_array_equal(shape.texture[..., :3], image)
    assert (shape.texture[..., 3] == 255).all()
    flipped = signed_volume(trimesh.creation.box().faces, trimesh.creation.box().vertices) < 0
    np.testing.assert_allclose(shape.uv, uv[:, ::-1] if flipped else uv)
    red, blue = srgb_to_linear(image[0, [0, 4]] / 255)
    np.testing.assert_allclose(shape.material.base_color, (red + blue) / 2)  # the texture's mean colour
    # glTF: the same mesh and texture; its base colour factor multiplies the texture (linear)
    mesh = trimesh.load(folder / "Checker.obj", process=False)
    mesh.visual.material = mesh.visual.material.to_pbr()
    mesh.visual.material.baseColorFactor = [128, 255, 255, 255]
    (tmp_path / "gl").mkdir()
    mesh.export(tmp_path / "gl" / "Checker.glb")
    (gl,) = load_shapes_dir(tmp_path / "gl")
    assert gl.texture.shape == (8, 8, 4) and len(gl.vertices) == 8
    texel = srgb_to_linear(gl.texture[0, 0, :3] / 255)
    np.testing.assert_allclose(texel, red * (128 / 255, 1, 1), atol=0.01)


def test_thumbnail_shows_the_texture_or_the_face_colours(textured_shapes):
    from animcollage.output.thumbnail import render_thumbnail

    (shape,) = load_shapes_dir(textured_shapes[0])
    textured = render_thumbnail(shape.vertices, shape.faces, shape.material.base_color, 64, uv=shape.uv,
                                texture=shape.texture)
    plain = render_thumbnail(shape.vertices, shape.faces, shape.material.base_color, 64)
    for picture, quadrants in ((textured, True), (plain, False)):
        rgb = picture[picture[..., 3] == 255, :3].astype(float)
        red = (rgb[:, 0] > 2 * rgb[:, 2]).mean()
        blue = (rgb[:, 2] > 2 * rgb[:, 0]).mean()
        assert (min(red, blue) > 0.3) if quadrants else (max(red, blue) == 0), (red, blue)
    by_face = render_thumbnail(shape.vertices, shape.faces, np.repeat([[1.0, 0, 0], [0, 0, 1.0]], 6, axis=0), 64)
    rgb = by_face[by_face[..., 3] == 255, :3]
    assert (rgb[:, 0] > 200).any() and (rgb[:, 2] > 200).any()


def test_load_shapes_dir_errors_name_the_folder_or_file(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_shapes_dir(tmp_path / "missing")
    with pytest.raises(InputError, match="no mesh files"):
        load_shapes_dir(tmp_path)
    write_obj(tmp_path / "good.obj", TETRA, TETRA_FACES)
    (tmp_path / "broken.obj").write_text("v 0 0 0\nv 1 x 0\n")
    with pytest.raises(InputError, match="broken.obj"):
        load_shapes_dir(tmp_path)
    (tmp_path / "broken.obj").unlink()
    write_obj(tmp_path / "apple.obj", TETRA, TETRA_FACES)
    with pytest.raises(InputError, match="apple.obj.*already exists"):
        library_shapes(tmp_path)


def test_cli_list_prints_name_tags_and_triangles(tmp_path, capsys):
    write_obj(tmp_path / "wedge.obj", TETRA, TETRA_FACES)
    assert main(["library", "list", "--shapes-dir", str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == len(SHAPES) + 1
    for line, s in zip(lines, SHAPES + [None]):
        name, tags, count, unit = line.split()
        if s is None:
            assert (name, tags, count) == ("wedge", "user", "4")
        else:
            assert (name, tags.split(","), int(count)) == (s.name, list(s.tags), len(s.faces))


def test_cli_errors_follow_the_contract(tmp_path, capsys):
    assert main(["library", "list", "--shapes", "kiwi"]) == 2
    assert "error: unknown shape or tag 'kiwi'" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert main(["library", "export", str(tmp_path / "file")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["library"]) == 2


def _ring_radius_spread(shape, z_lo, z_hi):
    """Largest spread of the distance to the z axis within one horizontal vertex ring with z_lo < z < z_hi."""
    v = shape.vertices[(shape.vertices[:, 2] > z_lo) & (shape.vertices[:, 2] < z_hi)]
    r, z = np.hypot(v[:, 0], v[:, 1]), np.round(v[:, 2], 9)
    return max(np.ptp(r[z == h]) for h in np.unique(z))


def test_light_bulb_glass_is_round_and_only_its_base_is_threaded():
    bulb = {s.name: s for s in SHAPES}["light_bulb"]
    assert _ring_radius_spread(bulb, 0.0, 0.45) < 1e-9  # glass: surface of revolution
    assert _ring_radius_spread(bulb, -0.4, -0.3) > 0.005  # Edison screw base
