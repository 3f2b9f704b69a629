"""POV-Ray export: the core writer (known answers, rendered with the real POV-Ray) and the Blender export of a bake.

POV-Ray 3.7 is Debian's ``povray``, installed by the set-up (``make test``).
POV-Ray reads and writes only below its working directory (and /tmp), so renders run in the scene's folder.
"""

import subprocess

import bpy
import numpy as np
import pytest
import trimesh

from bl_ext.dev.animcollage.animcollage.output import pov
from bl_ext.dev.animcollage.animcollage.errors import InputError
from bl_ext.dev.animcollage.animcollage.library.model import PATTERNS, Material
from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes
from bl_ext.dev.animcollage.operators.pov_export import export_pov
from test_render import SIZE, check_colours, check_picture, part_masks, read_png


def run_povray(povray, folder, arguments):
    """Run POV-Ray in ``folder`` (no display, PNG output); fails the test with POV-Ray's messages on an error."""
    done = subprocess.run([povray, "-D", "+FN", *arguments], cwd=folder, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def render_pov(povray, folder, scene, size, antialias=False):
    """Render one scene file of ``folder`` to an (H, W, 3) float image."""
    run_povray(povray, folder, [f"+I{scene}", "+Oout.png", f"+W{size[0]}", f"+H{size[1]}",
                                "+A0.3" if antialias else "-A"])
    return read_png(folder / "out.png")


def sphere(center, radius=0.5):
    """A PovMesh tuple's geometry: (vertices (n, 3), faces (m, 3), normals (n, 3)) of an icosphere."""
    s = trimesh.creation.icosphere(subdivisions=3, radius=radius)
    return s.vertices + center, s.faces, s.vertex_normals


def camera(location=(0, -6, 0), look_at=(0, 0, 0), angle_deg=40.0, aspect=4 / 3):
    return {"location": np.array(location, float), "look_at": np.array(look_at, float), "up": (0, 0, 1),
            "angle_deg": angle_deg, "aspect": aspect}


SUN = {"location": (3, -6, 6), "color": (1, 1, 1), "energy": 3.0, "direction": (-3, 6, -6)}
HEADLIGHT = {"location": (0, -6, 0), "color": (1, 1, 1), "energy": 3.0, "direction": (0, 1, 0)}
"""A sun along the view of :func:`camera`'s default: everything seen is lit."""


# ----------------------------------------------------------------------------- core

def test_split_corners_merges_only_equal_normals():
    corners = np.array([[0, 1, 2], [2, 1, 3]])
    smooth = np.tile([0.0, 0.0, 1.0], (2, 3, 1))
    index, normals, faces = pov.split_corners(corners, smooth)
    assert len(index) == 4 and np.array_equal(index[faces], corners)
    flat = smooth.copy()
    flat[1] = [0.0, 0.6, 0.8]  # the second triangle is tilted: its corners on the shared edge split
    index, normals, faces = pov.split_corners(corners, flat)
    assert len(index) == 6 and np.array_equal(index[faces], corners)
    assert np.allclose(normals[faces[1]], [0.0, 0.6, 0.8])


def test_pattern_transform_recovers_an_affine_map():
    rng = np.random.default_rng(0)
    s = rng.normal(size=(50, 3))
    a = np.vstack([2.0 * trimesh.transformations.random_rotation_matrix(rng.random(3))[:3, :3].T, [1.0, -2.0, 3.0]])
    assert np.allclose(pov.pattern_transform(s, np.column_stack([s, np.ones(50)]) @ a), a)
    with pytest.raises(InputError):
        pov.pattern_transform(s, s[:10])


def test_ini_renders_consecutive_frames_through_a_driver(tmp_path):
    pov.write_pov_ini(tmp_path / "anim.ini", "f_####.pov", range(3, 6), 80, 60, antialias=None)
    ini = (tmp_path / "anim.ini").read_text()
    for line in ("Input_File_Name=anim.pov", "Initial_Frame=3", "Final_Frame=5", "Width=80", "Height=60",
                 "Antialias=off", "Output_File_Name=anim_"):
        assert line in ini.splitlines()
    assert 'concat("f_", str(frame_number, -4, 0), ".pov")' in (tmp_path / "anim.pov").read_text()
    for pattern, frames in (("f_####.pov", [1, 3]), ("f.pov", [1]), ("f_##_##.pov", [1]), ("f_##.pov", [])):
        with pytest.raises(InputError):
            pov.write_pov_ini(tmp_path / "bad.ini", pattern, frames, 80, 60)
    assert not (tmp_path / "bad.ini").exists()


@pytest.mark.render
def test_compact_frames_render_as_the_full_mesh(povray, tmp_path):
    """A part's faces written once as an include, then the part moved: only its positions are in the frame, and it
    renders as the same mesh written in full (POV-Ray's normals from the positions: the area-weighted ones)."""
    v, f, n = sphere((0, 0, 0), radius=1.0)
    v = v * [1.0, 0.6, 1.3]  # not round, so a turn shows
    n = trimesh.Trimesh(v, f).vertex_normals
    red = Material((0.8, 0.1, 0.1), 0.5)
    pov.write_pov_include(tmp_path / "part.inc", ("egg", v, f, n, red))
    turn = trimesh.transformations.rotation_matrix(0.7, [1, 1, 0])[:3, :3]
    moved = ("egg", v @ turn.T + [0.3, 0, -0.2], f, n @ turn.T, red)
    pov.write_pov_scene(tmp_path / "full.pov", [moved], camera(), [SUN])
    pov.write_pov_scene(tmp_path / "compact.pov", [moved], camera(), [SUN], includes=["part.inc"])
    assert (tmp_path / "compact.pov").stat().st_size < 0.5 * (tmp_path / "full.pov").stat().st_size
    full, compact = (render_pov(povray, tmp_path, f"{kind}.pov", (80, 60)) for kind in ("full", "compact"))
    assert np.abs(full - compact).max() < 0.02 and full.std() > 0.05


def test_scene_rejects_mismatched_normals(tmp_path):
    v, f, n = sphere((0, 0, 0))
    with pytest.raises(InputError, match="ball"):
        pov.write_pov_scene(tmp_path / "s.pov", [("ball", v, f, n[:-1], Material((1, 0, 0), 0.5))], camera(), [SUN])
    assert not (tmp_path / "s.pov").exists()


@pytest.mark.render
def test_camera_and_axes_land_where_a_pinhole_puts_them(povray, tmp_path):
    """Red ball at +x, green at +z, seen from -y, z up: red right of centre, green above, at the projected pixels."""
    red, green = Material((0.8, 0.02, 0.02), 0.6), Material((0.02, 0.8, 0.02), 0.6)
    centers = {"red": np.array([1.5, 0, 0]), "green": np.array([0, 0, 1.2])}
    meshes = [(name, *sphere(c), mat) for (name, c), mat in zip(centers.items(), (red, green))]
    pov.write_pov_scene(tmp_path / "axes.pov", meshes, camera(), [HEADLIGHT])
    image = render_pov(povray, tmp_path, "axes.pov", (80, 60))
    half = np.tan(np.radians(20))  # half-width of the picture at unit depth
    for channel, c in zip((0, 1), centers.values()):
        depth = c[1] + 6
        expected = (40 + 40 * c[0] / depth / half, 30 - 40 * c[2] / depth / half)  # square pixels
        other = 1 - channel
        rows, cols = np.nonzero((image[..., channel] > 0.15) & (image[..., channel] > 2 * image[..., other]))
        assert len(rows) > 30
        assert np.allclose((cols.mean() + 0.5, rows.mean() + 0.5), expected, atol=1.5), (cols.mean(), rows.mean())


@pytest.mark.render
def test_lights_follow_cycles_units(povray, tmp_path):
    """A white matte plane facing the light: a sun of strength S gives S/π, a point light of P watts P cosθ/(4π²r²).

    (Cycles gives exactly these radiances; the plane's POV-Ray diffuse is 0.9, its specular 0.)
    """
    plane = (np.array([[-3.0, 0, -3], [3, 0, -3], [3, 0, 3], [-3, 0, 3]]), np.array([[0, 1, 2], [0, 2, 3]]),
             np.tile([0.0, -1, 0], (4, 1)), Material((1, 1, 1), 1.0))
    # where each pixel's central ray meets the plane y = 0, seen from (0, -6, 0)
    step = 6 * np.tan(np.radians(20)) / 8
    x, z = np.meshgrid((np.arange(16) - 7.5) * step, (5.5 - np.arange(12)) * step)
    r = np.sqrt(x ** 2 + z ** 2 + 4)  # from the point light at (0, -2, 0)
    for light, expected in (({"location": (0, -3, 0), "energy": 2.0, "direction": (0, 1, 0)}, 2.0 / np.pi),
                            ({"location": (0, -2, 0), "energy": 60.0}, 60.0 / (4 * np.pi ** 2) * 2 / r ** 3)):
        pov.write_pov_scene(tmp_path / "plane.pov", [("plane", *plane)], camera(), [light], background=(0, 0, 0))
        run_povray(povray, tmp_path, ["+Iplane.pov", "+Oout.png", "+W16", "+H12", "-A", "File_Gamma=1.0"])
        image = read_png(tmp_path / "out.png")[..., 0]
        assert np.allclose(image, 0.9 * expected, atol=0.006)


@pytest.mark.render
def test_every_pattern_shows_in_povray(povray, tmp_path):
    """One shape per pattern, turned and moved: each pattern changes about its share of the shape's pixels.

    Without anti-aliasing a pixel shows the mark where its central ray meets it, so the share is
    the pattern's area share (Cycles, sampling whole pixels, also counts marks smaller than one).
    """
    by_pattern = {}
    for shape in builtin_shapes():
        by_pattern.setdefault(shape.material.pattern, shape)
    turn = trimesh.transformations.rotation_matrix(0.4, [0, 0, 1])[:3, :3]
    patterned, plain = [], []
    for i, name in enumerate(PATTERNS):
        s = by_pattern[name]
        vertices = 0.8 * s.vertices @ turn.T + (1.1 * i - 2.2, 0, 0)
        normals = trimesh.Trimesh(vertices, s.faces, process=False).vertex_normals
        m = s.material
        patterned.append((s.name, vertices, s.faces, normals, m, s.vertices))
        plain.append((s.name, vertices, s.faces, normals, Material(m.base_color, m.roughness, m.metallic), s.vertices))
    view = camera(location=(0, -9, 1), aspect=4.0)
    pov.write_pov_scene(tmp_path / "patterned.pov", patterned, view, [SUN])
    pov.write_pov_scene(tmp_path / "plain.pov", plain, view, [SUN])
    images = [render_pov(povray, tmp_path, f"{kind}.pov", (320, 80)) for kind in ("patterned", "plain")]
    changed = np.abs(images[0] - images[1]).max(axis=2) > 0.05
    background = np.abs(images[1] - images[1][0, 0]).max(axis=2) < 0.02  # the plain shapes stand out
    assert not changed[background].any()
    # each shape's pixels: the non-background ones nearest to its centre's column
    columns = 160 + 160 * (1.1 * np.arange(5) - 2.2) / (9 * np.tan(np.radians(20)))
    nearest = np.abs(np.arange(320)[:, None] - columns).argmin(axis=1)
    for i, name in enumerate(PATTERNS):
        mask = ~background & (nearest == i)[None, :]
        r = pov.PATTERN_MARK[name]  # dots: the share of space within r of the nearest of one point per unit volume
        expected = 1 - np.exp(-4 / 3 * np.pi * r ** 3) if name in ("seeds", "speckles") else r
        assert 0.5 < changed[mask].mean() / expected < 1.6, (name, changed[mask].mean(), expected)


@pytest.mark.render
def test_pattern_follows_the_shape(povray, tmp_path):
    """A gas cylinder (rings along its own z) laid along scene x, then along z: its rings cross its length."""
    s = next(s for s in builtin_shapes() if s.name == "gas_cylinder")
    plain = Material(s.material.base_color, s.material.roughness)
    for axis, lay in (("x", trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0])[:3, :3]), ("z", np.eye(3))):
        vertices = 2.5 * s.vertices @ lay.T
        normals = trimesh.Trimesh(vertices, s.faces, process=False).vertex_normals
        images = []
        for material in (s.material, plain):
            mesh = ("cylinder", vertices, s.faces, normals, material, s.vertices)
            pov.write_pov_scene(tmp_path / "cylinder.pov", [mesh], camera(), [HEADLIGHT])
            images.append(render_pov(povray, tmp_path, "cylinder.pov", (80, 60)))
        changed = np.abs(images[0] - images[1]).max(axis=2) > 0.05
        if axis == "x":
            along, across = changed[30, 20:60], changed[25:36, 40]
        else:
            along, across = changed[10:50, 40], changed[30, 35:46]
        # 1.5 band pairs along the cylinder's length, none across it
        assert np.count_nonzero(np.diff(along)) >= 2 and np.count_nonzero(np.diff(across)) == 0, axis


# ----------------------------------------------------------------------------- Blender export

@pytest.mark.render
@pytest.mark.usefixtures("addon")
def test_export_renders_the_collage_in_povray(povray, baked, toy_collage, tmp_path):
    """Frame scenes show the parts exactly where Blender's camera sees them; the .ini renders the animation."""
    ini = export_pov(baked, tmp_path, frames=[1, 2])
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".inc") == ["collage.ini", "collage.pov",
                                                                                "frame_0001.pov", "frame_0002.pov"]
    assert len(list(tmp_path.glob("part_*.inc"))) == len(toy_collage[0].parts)  # each part's faces once
    assert baked.frame_current == 1
    first = part_masks(baked, toy_collage[0], 0)
    check_colours(check_picture(render_pov(povray, tmp_path, "frame_0001.pov", SIZE), first))
    run_povray(povray, tmp_path, [ini.name])
    second = part_masks(baked, toy_collage[0], 1)
    assert (np.any(first, axis=0) & ~np.any(second, axis=0)).sum() > 0.2 * np.any(first, axis=0).sum()
    for frame, masks in ((1, first), (2, second)):
        image = read_png(tmp_path / f"collage_{frame}.png")
        assert image.shape == (SIZE[1], SIZE[0], 3)
        check_picture(image, masks)


@pytest.mark.usefixtures("addon")
def test_export_operator(baked, tmp_path):
    done = bpy.ops.animcollage.export_pov(filepath=str(tmp_path / "shot.ini"), frame_start=2, frame_end=3)
    assert done == {'FINISHED'}
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix != ".inc") == ["frame_0002.pov", "frame_0003.pov",
                                                                                "shot.ini", "shot.pov"]
    assert "Initial_Frame=2" in (tmp_path / "shot.ini").read_text()
    with pytest.raises(RuntimeError, match="5..4 is empty"):
        bpy.ops.animcollage.export_pov(filepath=str(tmp_path / "late" / "x.ini"), frame_start=5, frame_end=4)
    baked.camera.data.type = 'ORTHO'
    try:
        with pytest.raises(RuntimeError, match="only perspective"):
            bpy.ops.animcollage.export_pov(filepath=str(tmp_path / "ortho" / "x.ini"))
    finally:
        baked.camera.data.type = 'PERSP'
    empty = bpy.data.scenes.new("Empty")
    with bpy.context.temp_override(scene=empty):
        # bpy.ops raises on an ERROR report (CANCELLED)
        with pytest.raises(RuntimeError, match="Bake the collage first"):  # the greyed-out button's tooltip
            bpy.ops.animcollage.export_pov(filepath=str(tmp_path / "none" / "x.ini"))
    assert not any((tmp_path / d).exists() for d in ("late", "ortho", "none"))
