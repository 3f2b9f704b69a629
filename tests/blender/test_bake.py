"""The bake command: a .blend that plays the collage through MeshDeform, beside the source animation."""

import json
import os
import subprocess
import sys
from pathlib import Path

import bpy
import numpy as np
import pytest
import trimesh

from bl_ext.dev.animcollage.animcollage import cli
from bl_ext.dev.animcollage.animcollage.errors import InputError
from bl_ext.dev.animcollage.animcollage.metrics import coverage_precision
from bl_ext.dev.animcollage.animcollage.settings import OPTIONS, from_arguments
from bl_ext.dev.animcollage.operators import bake, collages, commands, names, scene_io
from bl_ext.dev.animcollage.operators.commands import main

ROOT = Path(__file__).resolve().parents[2]


def evaluated(obj):
    return scene_io.evaluated_mesh(obj, bpy.context.evaluated_depsgraph_get())


@pytest.fixture(scope="module")
def baked(tmp_path_factory):
    """``python -m animcollage bake`` as a user runs it (the core hands bake to the Blender-side script), on the
    demo creature walking 12 frames."""
    from bl_ext.dev.animcollage.animcollage.data.creature import make_creature
    from bl_ext.dev.animcollage.animcollage.io import write_npz

    folder = tmp_path_factory.mktemp("bake")
    write_npz(folder / "walk.npz", make_creature(n_frames=12).animation)
    out = folder / "demo.blend"
    run = subprocess.run([sys.executable, "-m", "animcollage", "bake", str(folder / "walk.npz"), "-k", "10",
                          "--samples", "400", "-o", str(out), "--timings", str(folder / "t.json")], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "parts; segment" in run.stdout.splitlines()[-1]
    assert sorted(p.name for p in folder.iterdir()) == ["demo.blend", "t.json", "walk.npz"]  # no temporary files
    return out, json.loads((folder / "t.json").read_text())


def test_bake_writes_a_playing_collage(baked):
    out, timings = baked
    assert set(timings) == {"segment", "cells", "fit", "animate", "bake"}
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert (scene.frame_start, scene.frame_end) == (1, 12)
    parts = list(collages.collage_root(bpy.context.scene).objects)
    cages = collages.cages_of(collages.collage_root(scene))
    helpers = list(cages.objects)
    assert len(parts) >= 10
    assert sorted(o.name for p in parts for o in collages.helpers(p)) == sorted(o.name for o in helpers)
    assert cages.hide_render
    light = [obj for obj in parts if collages.viewport_mesh(obj) is not None]
    assert light and all(len(obj.data.vertices) > bake.VIEWPORT_VERTICES for obj in light)
    for obj in parts:
        deform = obj.modifiers["MeshDeform"]
        assert deform.is_bound and deform.object.name.endswith("_cage") and obj.material_slots[0].material is not None
        viewport = collages.viewport_mesh(obj)
        if viewport is not None:  # a light copy bound to the same cage, the whole shape in renders only
            light_deform = viewport.modifiers["MeshDeform"]
            assert light_deform.is_bound and light_deform.object == deform.object and not light_deform.use_dynamic_bind
            assert len(viewport.data.vertices) <= 1.1 * bake.VIEWPORT_VERTICES and viewport.parent == obj
            assert (deform.show_viewport, deform.show_render) == (False, True)
    source = bpy.data.collections[names.SOURCE_ANIMATION].objects[0]
    assert source.data.shape_keys is not None and len(source.data.shape_keys.key_blocks) == 12

    # the parts follow the source: the collage fills the creature at frames far apart, and moves, in the
    # viewport (light copies) as in renders (whole shapes)
    centres = []
    for frame in (1, 5, 10):
        scene.frame_set(frame)
        v, t = evaluated(source)
        meshes = [evaluated(o) for o in parts]
        with collages.whole_in_viewport(parts):
            whole = [evaluated(o) for o in parts]
        assert sum(len(m[0]) for m in meshes) < sum(len(m[0]) for m in whole)
        for shown in (meshes, whole):
            coverage, precision = coverage_precision(v, t, shown, resolution=64)
            assert coverage > 0.7 and precision > 0.6, (frame, coverage, precision)
        centres.append(np.concatenate([m[0] for m in meshes]).mean(axis=0))
    assert np.linalg.norm(centres[1] - centres[0]) > 1e-3


@pytest.mark.render
def test_bake_saves_a_framed_scene_ready_to_render(baked, tmp_path):
    """Cycles, denoised, the source's frames, output beside the .blend; the collage framed on every frame
    (its parts projected) and on the first, middle and last frame rendered (film transparent, 64×48)."""
    from PIL import Image

    from bl_ext.dev.animcollage.animcollage.output import framing
    from bl_ext.dev.animcollage.operators import render

    out, _ = baked
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    assert (scene.render.engine, scene.cycles.samples, scene.cycles.use_denoising) == ('CYCLES', render.SAMPLES, True)
    assert scene.render.filepath == "//demo_" and (scene.frame_start, scene.frame_end) == (1, 12)
    assert scene.camera.name == names.CAMERA and scene.camera.data.lens == framing.LENS
    scene.render.resolution_x, scene.render.resolution_y = 64, 48
    assert render.frame_subject(scene, collages.collage_points(scene)) == scene.camera  # framed for 64×48
    frames = (1, 6, 12)
    parts = list(collages.collage_root(bpy.context.scene).objects)
    shown = []
    for frame in frames:
        scene.frame_set(frame)
        shown.append(np.concatenate([evaluated(o)[0] for o in parts]))
    every = render.picture_coordinates(scene, collages.collage_points(scene))
    fill, margin = framing.fill_and_margin(render.picture_coordinates(scene, np.stack(shown), frames))
    assert min(fill) >= framing.FILL and min(margin) > 0, (fill, margin)
    assert framing.fill_and_margin(every)[1].min() >= 1 - framing.MARGIN - 1e-3  # the parts' boxes: inside on every frame
    scene.render.film_transparent = True
    for frame, f in zip(frames, fill):
        render.render_still(scene, tmp_path / f"{frame}.png", frame, samples=1, resolution=(64, 48))
        rendered = framing.silhouette_fill(np.asarray(Image.open(tmp_path / f"{frame}.png"))[..., 3] > 0)
        assert rendered[0] >= framing.FILL and rendered[1] > 0, (frame, rendered)
        assert abs(rendered[0] - f) < 0.06, (frame, rendered, f)


@pytest.mark.render
def test_the_saved_scene_renders_without_the_addon(baked, tmp_path):
    """``blender -b OUT.blend -a`` semantics in a fresh bpy with empty user folders (no extension): two frames
    beside the .blend."""
    out = tmp_path / "demo.blend"
    out.write_bytes(baked[0].read_bytes())
    script = ("import bpy, sys\n"
              "bpy.ops.wm.open_mainfile(filepath=sys.argv[1])\n"
              "scene = bpy.context.scene\n"
              "assert not any('animcollage' in a.module for a in bpy.context.preferences.addons)\n"
              "scene.frame_end = 2; scene.render.resolution_percentage = 2; scene.cycles.samples = 2\n"
              "bpy.ops.render.render(animation=True)\n"
              # the bpy module's own teardown after a render now and then frees a null pointer (no add-on is
              # loaded here): the frames are written, so the process ends without it
              "import os; sys.stdout.flush(); os._exit(0)\n")
    run = subprocess.run([sys.executable, "-c", script, str(out)], capture_output=True, text=True, timeout=300,
                         env=dict(os.environ, **{f"BLENDER_USER_{kind}": str(tmp_path / "home" / kind.lower())
                                                 for kind in ("RESOURCES", "CONFIG", "SCRIPTS", "EXTENSIONS",
                                                              "DATAFILES")}))
    assert run.returncode == 0, run.stderr[-2000:]
    from PIL import Image

    frames = sorted(p.name for p in tmp_path.glob("demo_*.png"))
    assert frames == ["demo_0001.png", "demo_0002.png"]
    pixels = np.asarray(Image.open(tmp_path / frames[0]).convert("RGB"), float)
    assert np.ptp(pixels.reshape(-1, 3), axis=0).max() > 30  # not blank: the collage shows on the background


def test_rebake_replaces_only_the_sources_collage_and_keeps_other_objects(baked):
    """A collage per source: re-baking one replaces it alone; nothing else is touched, not even a collection named
    like it."""
    out, _ = baked
    bpy.ops.wm.open_mainfile(filepath=str(out))
    scene = bpy.context.scene
    from bl_ext.dev.animcollage.animcollage.animate.collage import Part, Collage
    from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes

    shape = builtin_shapes()[0]
    sphere = trimesh.creation.icosphere(subdivisions=2)  # the cage: radius 1 about a shape of unit extent
    cage = np.stack([sphere.vertices + [0, 0, 0.1 * f] for f in range(3)]).astype(np.float32)
    part = Part(0, shape.name, 0, shape.faces.astype(np.int32), shape.vertices.astype(np.float32),
                sphere.faces.astype(np.int32), cage)
    source = bpy.data.collections[names.SOURCE_ANIMATION].objects[0]
    other = bpy.data.objects.new("other", None)  # another source, with a collage of its own
    scene.collection.objects.link(other)
    theirs = bake.bake_collage(scene, Collage([part], np.zeros(1, np.int32)), {shape.name: shape}, source=other)
    mine = bpy.data.collections.new(collages.collage_of(scene, source).name)  # the artist's, named like a collage
    scene.collection.children.link(mine)
    others = {o.name for o in bpy.data.objects} - {o.name for o in collages.collage_of(scene, source).all_objects}
    bake.bake_collage(scene, Collage([part], np.zeros(1, np.int32)), {shape.name: shape}, source=source)
    assert len(collages.collage_of(scene, source).objects) == 1 and collages.collage_of(scene, other) == theirs
    assert len(collages.collages(scene)) == 2 and mine.name in scene.collection.children
    assert len(shape.vertices) > bake.VIEWPORT_VERTICES  # so it has a viewport mesh
    made = {o.name for o in bpy.data.objects} - others
    assert made == {o.name for o in collages.collage_of(scene, source).all_objects} and len(made) == 3  # part, cage, copy


def test_bake_takes_collages_pipeline_options_and_its_own_from_the_settings(capsys):
    """bake's parser (the Blender side's) has collage's pipeline options as they are, its input a scene file too,
    and its own settings' flags with their defaults; ``--help`` shows them all."""
    parser = commands.bake_parser()
    ours = {a.dest: a for a in parser._actions}
    collage = next(a for a in cli.build_parser()._actions if a.dest == "command").choices["collage"]
    for theirs in collage._actions:
        if theirs.dest not in ("input", "output"):
            mine = ours[theirs.dest]
            assert (mine.option_strings, mine.default, mine.help) == (theirs.option_strings, theirs.default, theirs.help)
    assert ".fbx" in ours["input"].help and "'demo'" in ours["input"].help
    assert (ours["precision"].default, ours["viewport_vertices"].default) == (4, 400)
    argv = ["demo", "-k", "8", "-o", "x.blend"]
    assert from_arguments(parser.parse_args([*argv, "--viewport-vertices", "150"])).viewport_vertices == 150
    with pytest.raises(InputError, match="viewport_vertices must be >= 20, got 5"):
        from_arguments(parser.parse_args([*argv, "--viewport-vertices", "5"]))
    with pytest.raises(InputError, match="--viewport-vertices: invalid int value"):
        parser.parse_args([*argv, "--viewport-vertices", "many"])
    assert commands.command(["bake", "--help"]) == 0
    shown = capsys.readouterr().out
    assert shown.startswith("usage: blender -c animcollage bake ")
    assert all(flag in shown for flag in ("--render", "--pov", "--usd", "--object", OPTIONS["conform"].metadata["cli"]))


def test_bake_errors(tmp_path, capsys):
    assert main(["bake", "demo", "-k", "10", "-o", str(tmp_path / "x.txt")]) == 2
    assert main(["bake", "demo", "-k", "10", "--frame", "3", "-o", str(tmp_path / "x.blend")]) == 2
    assert main(["bake", "demo", "-k", "10", "--viewport-vertices", "5", "-o", str(tmp_path / "x.blend")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 3 and all(line.startswith("error: ") for line in err)
    assert "viewport_vertices must be >= 20" in err[2]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.render
def test_bake_renders_a_still_and_exports_povray(tmp_path):
    from PIL import Image

    from bl_ext.dev.animcollage.animcollage.data.creature import make_creature
    from bl_ext.dev.animcollage.animcollage.io import write_npz

    write_npz(tmp_path / "short.npz", make_creature(n_frames=6).animation)
    png, pov = tmp_path / "still.png", tmp_path / "pov"
    assert main(["bake", str(tmp_path / "short.npz"), "-k", "8", "--samples", "300", "-o", str(tmp_path / "s.blend"),
                 "--render", str(png), "--frame", "3", "--pov", str(pov), "--viewport-vertices", "150"]) == 0
    pixels = np.asarray(Image.open(png).convert("RGB"), float)
    background = np.median(pixels.reshape(-1, 3), axis=0)
    covered = np.abs(pixels - background).sum(axis=2) > 30
    assert 0.05 < covered.mean() < 0.9  # the collage is in the picture, not all of it
    assert sorted(p.name for p in pov.glob("frame_*.pov")) == [f"frame_{f:04d}.pov" for f in range(1, 7)]
    parts = sorted(pov.glob("part_*.inc"))  # faces once per part; each frame includes them after its positions
    assert parts and all("mesh2" in p.read_text() for p in parts) and (pov / "collage.ini").is_file()
    assert (pov / "frame_0003.pov").read_text().count("#include") == len(parts)
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "s.blend"))  # --viewport-vertices: the viewport's budget
    for obj in collages.collage_root(bpy.context.scene).objects:
        assert len(obj.data.vertices) > 150 and len(collages.viewport_mesh(obj).data.vertices) <= 1.1 * 150


def test_the_viewport_budget_decides_which_parts_play_as_light_copies():
    """A part of more than ``viewport_vertices`` vertices gets a viewport mesh of about that many; a budget of the
    largest shape's size or more makes none."""
    from bl_ext.dev.animcollage.animcollage.animate.collage import Collage, Part
    from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    shapes = {s.name: s for s in builtin_shapes()[:2]}
    cage = trimesh.creation.icosphere(subdivisions=2)  # radius 1 about a shape of unit extent
    rise = np.array([0, 0, 0.1])[None, None] * np.arange(2)[:, None, None]  # two frames
    parts = [Part(i, s.name, 0, s.faces.astype(np.int32), (s.vertices + [2.0 * i, 0, 0]).astype(np.float32),
                  cage.faces.astype(np.int32), (cage.vertices[None] + rise + [2.0 * i, 0, 0]).astype(np.float32))
             for i, s in enumerate(shapes.values())]
    largest = max(len(s.vertices) for s in shapes.values())
    for budget, light in ((100, True), (largest, False)):
        bake.bake_collage(scene, Collage(parts, np.zeros(0, np.int64)), shapes, viewport_vertices=budget)
        objects = list(collages.collage_root(bpy.context.scene).objects)
        assert len(objects) == 2 and all((collages.viewport_mesh(obj) is not None) == light for obj in objects)
        if light:
            assert all(len(collages.viewport_mesh(obj).data.vertices) <= 1.1 * budget for obj in objects)


def test_collage_plays_on_the_frames_the_source_was_read_from():
    from bl_ext.dev.animcollage.animcollage.animate.collage import Collage, Part
    from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.frame_start = 10
    shape = builtin_shapes()[0]
    sphere = trimesh.creation.icosphere(subdivisions=2)  # the cage: radius 1 about a shape of unit extent
    cage = np.stack([sphere.vertices + [0, 0, 0.5 * f] for f in range(4)]).astype(np.float32)
    part = Part(0, shape.name, 2, shape.faces.astype(np.int32), (shape.vertices + [0, 0, 1.0]).astype(np.float32),
                sphere.faces.astype(np.int32), cage)
    mine = bpy.data.materials.new(f"AC {shape.name}")  # the artist's, named like the shape's
    bake.bake_collage(scene, Collage([part], np.zeros(1, np.int32)), {shape.name: shape})
    assert (scene.frame_start, scene.frame_end) == (10, 13)
    root = collages.collage_root(bpy.context.scene)
    obj = root.objects[0]
    assert obj.data.materials[0] != mine and mine.name == f"AC {shape.name}" and not mine.keys()
    # the names files hold (saved files are found again by them): the collection's kind, the part's keys
    assert (root.name, root[names.OWNER], collages.cages_of(root).name) == ("Collage", names.COLLAGE, "Collage Cages")
    assert obj.name == f"00_{shape.name}" and collages.deform_modifier(obj).object.name == f"00_{shape.name}_cage"
    keys = (names.CELL, names.SHAPE, names.REFERENCE_FRAME, names.FRAME_START)
    assert [obj[key] for key in keys] == [0, shape.name, 2, 10]
    centres = []
    for f in range(4):
        scene.frame_set(10 + f)
        centres.append(evaluated(obj)[0].mean(axis=0))
    rise = np.array(centres)[:, 2] - centres[2][2]  # bound at frame 12 (reference frame 2)
    np.testing.assert_allclose(rise, [-1.0, -0.5, 0.0, 0.5], atol=0.05)


def test_a_sheet_part_rides_its_cell_by_surface_deform():
    """A shape pressed onto a bending sheet (a feather: the core's "surface" binding) gets a Surface Deform
    modifier bound to the cell, not a MeshDeform cage, and stays inside the sheet as it bends: its played
    vertices lie within a fifth of the sheet's thickness of the core's."""
    from bl_ext.dev.animcollage.animcollage.cells.cell import Cell
    from bl_ext.dev.animcollage.animcollage.animate.collage import Collage, animate_part
    from bl_ext.dev.animcollage.animcollage.fit.stage import Fit
    from bl_ext.dev.animcollage.animcollage.fit.register import fit_shape
    from bl_ext.dev.animcollage.animcollage.fit.conform import place
    from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes
    from bl_ext.dev.animcollage.animcollage.library.model import select_shapes
    from bl_ext.dev.animcollage.animcollage.animate.mvc import winding_numbers

    sheet = trimesh.creation.box(extents=[2.0, 0.02, 0.5]).subdivide_to_size(0.1)
    x, y, z = sheet.vertices.T
    frames = [sheet.vertices]
    for a in (0.4, 0.8, 1.2):
        r = 2.0 / a
        frames.append(np.stack([(r - y) * np.sin(x / r), r - (r - y) * np.cos(x / r), z], axis=1))
    frames = np.stack(frames)
    cell = Cell(0, sheet.faces.astype(np.int32), frames.astype(np.float32), np.arange(len(x), dtype=np.int32))
    apple = select_shapes(builtin_shapes(), "apple")[0]
    fit = Fit(0, "apple", 1, fit_shape(apple.vertices, apple.faces, frames[1], sheet.faces), 0.0, 0.0)
    part = animate_part(cell, place(apple, fit, cell), apple.faces, 1, 0.05, shape="apple")
    assert part.binding == "surface"

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    bake.bake_collage(scene, Collage([part], np.zeros(len(sheet.faces), np.int32)), {apple.name: apple})
    obj = collages.collage_root(bpy.context.scene).objects[0]
    deform = collages.deform_modifier(obj)
    assert deform.type == 'SURFACE_DEFORM' and deform.is_bound and deform.target.name == f"{obj.name}_cage"
    light = collages.deform_modifier(collages.viewport_mesh(obj))  # its light copy rides the same cell
    assert light.type == 'SURFACE_DEFORM' and light.is_bound and light.target == deform.target
    assert "MeshDeform" not in obj.modifiers and collages.helpers(obj)[0] == deform.target
    for f in range(4):
        scene.frame_set(1 + f)
        with collages.whole_in_viewport([obj]):
            played = evaluated(obj)[0]
        assert np.abs(played - part.positions[f]).max() < 0.2 * 0.02, f
        assert np.mean(winding_numbers(frames[f], sheet.faces, played) > 0.5) > 0.99, f
