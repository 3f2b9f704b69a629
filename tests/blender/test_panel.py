"""The Collage sidebar headless: every panel's draw on a recording layout, the shape picker's
thumbnails and toggles, user shapes, and the preferences' fallback.

The recording layout checks each call against Blender's own UILayout signature, and that every
property, operator, operator property and icon it names exists, so a typo fails here.
"""

import dataclasses
from pathlib import Path
from types import SimpleNamespace

import bpy
import numpy as np
import pytest

from bl_ext.dev.animcollage import animcollage, operators
from bl_ext.dev.animcollage import panels
from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes
from bl_ext.dev.animcollage.animcollage.output.thumbnail import render_thumbnail
from bl_ext.dev.animcollage.operators import names, preferences, shapes, stages, thumbnails

UI = bpy.types.UILayout.bl_rna
ICONS = set(UI.functions["label"].parameters["icon"].enum_items.keys())
LAYOUTS = {"row", "column", "box", "split", "grid_flow", "column_flow"}


class Operator:
    """What ``layout.operator`` returns: only the operator's own properties may be set."""

    def __init__(self, idname):
        module, name = idname.split(".")
        try:
            rna = getattr(getattr(bpy.ops, module), name).get_rna_type()
        except KeyError:
            pytest.fail(f"no operator {idname}")
        object.__setattr__(self, "_props", set(rna.properties.keys()) - {"rna_type"})
        object.__setattr__(self, "values", {})

    def __setattr__(self, key, value):
        assert key in self._props, f"operator has no property {key!r}"
        self.values[key] = value


class Layout:
    """Records every call as (function, args, kwargs) in ``calls`` (shared with sub-layouts)."""

    def __init__(self, calls):
        object.__setattr__(self, "calls", calls)

    def __setattr__(self, key, value):
        assert key in UI.properties, f"UILayout has no attribute {key!r}"

    def __getattr__(self, name):
        assert name in UI.functions, f"UILayout has no function {name!r}"
        parameters = UI.functions[name].parameters

        def call(*args, **kwargs):
            assert len(args) <= len(parameters) and set(kwargs) <= set(parameters.keys()), (name, args, kwargs)
            bound = dict(zip(parameters.keys(), args), **kwargs)
            if "icon" in bound:
                assert bound["icon"] in ICONS, f"no icon {bound['icon']!r}"
            for data, prop in (("data", "property"), ("dataptr", "propname"), ("active_dataptr", "active_propname")):
                if data in bound:
                    assert bound[prop] in bound[data].bl_rna.properties, f"no property {bound[prop]!r}"
            if name == "template_icon_view":
                assert bound["data"].bl_rna.properties[bound["property"]].type == 'ENUM'
            if name == "template_list":
                assert getattr(bpy.types, bound["listtype_name"], None) is not None
            self.calls.append((name, bound))
            if name == "operator":
                op = Operator(bound["operator"])
                bound["op"] = op
                return op
            return Layout(self.calls) if name in LAYOUTS else None

        return call


def draw(panel, context):
    calls = []
    panel.draw(SimpleNamespace(layout=Layout(calls)), context)
    return calls


def texts(calls, function):
    return [bound.get("text") for name, bound in calls if name == function]


pytestmark = pytest.mark.usefixtures("addon")


@pytest.fixture
def scene():
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    return bpy.context.scene


def _cube(scene, name, collection=None, open_top=False):
    vertices = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(vertices, [], quads[:-1] if open_top else quads)
    obj = bpy.data.objects.new(name, mesh)
    (collection or scene.collection).objects.link(obj)
    return obj


def test_panel_properties_take_defaults_ranges_and_help_from_the_core_settings():
    props = operators.state.ANIMCOLLAGE_PG_settings.bl_rna.properties
    options = animcollage.settings.OPTIONS
    for prop, setting in (("samples", "samples"), ("seed", "seed"), ("representatives", "representatives")):
        option = options[setting]
        assert props[prop].default == option.default and props[prop].hard_min == option.metadata["low"], prop
        assert props[prop].description.lower() == option.metadata["help"].lower()
    assert options["k"].default == "auto" and options["offset"].default is None  # the core chooses: Auto on
    assert props["auto_k"].default is True and props["auto_offset"].default is True
    for prop in ("k", "offset"):  # the number, with Auto off, starts at the core's low end
        assert props[prop].default == props[prop].hard_min == options[prop].metadata["low"], prop
    assert props["precision"].hard_max == options["precision"].metadata["high"]
    assert props["viewport_vertices"].default == options["viewport_vertices"].default
    assert props["viewport_vertices"].hard_min == options["viewport_vertices"].metadata["low"]
    conform = options["conform"]
    assert props["conform"].default == pytest.approx(conform.default)
    assert (props["conform"].hard_min, props["conform"].hard_max) == (conform.metadata["low"], conform.metadata["high"])
    prefs = operators.preferences.ANIMCOLLAGE_AP_preferences.bl_rna.properties
    assert prefs["precision"].default == options["precision"].default


def test_the_panel_settings_reach_the_core(scene):
    s = scene.animcollage
    s.k, s.auto_k, s.samples, s.seed, s.representatives, s.conform = 9, False, 700, 3, 5, 0.25
    s.auto_offset, s.offset = False, 0.02
    s.viewport_vertices = 250
    core = stages.core_settings(s)
    assert (core.k, core.samples, core.seed, core.representatives, core.viewport_vertices) == (9, 700, 3, 5, 250)
    assert core.offset == pytest.approx(0.02) and core.conform == pytest.approx(0.25)
    s.auto_offset = True  # the core's share of the diagonal
    assert stages.core_settings(s).offset is None


def test_a_file_saved_with_the_old_setting_names_opens_with_their_values(scene, tmp_path):
    """``frames`` and ``offset_radius`` (their names before they took the core's) are read on opening a file; an old
    ``offset_radius`` of 0 (the core's default then) opens as Auto."""
    for frames, radius, auto in ((6, 0.03, False), (2, 0.0, True)):
        s = scene.animcollage
        s["frames"], s["offset_radius"] = frames, radius  # as a file saved before holds them (no property now)
        s.auto_offset, s.offset, s.representatives = not auto, 0.5, 4
        path = tmp_path / f"old-{frames}.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(path))
        bpy.ops.wm.open_mainfile(filepath=str(path))
        scene = bpy.context.scene
        s = scene.animcollage
        assert (s.representatives, s.auto_offset) == (frames, auto) and not {"frames", "offset_radius"} & set(s.keys())
        assert s.offset == pytest.approx(0.5 if auto else radius)


def test_a_file_segmented_at_the_old_slider_start_opens_with_that_k(scene, tmp_path):
    """A file saved with Auto off and k never moved (the old start, 17, not held in the file) segmented at 17."""
    s = scene.animcollage
    s["auto_k"], s["patches"] = False, 17  # set as stored values: no update callback runs, as in such a file
    assert "k" not in s.keys()
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "old.blend"))
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "old.blend"))
    s = bpy.context.scene.animcollage
    assert (s.auto_k, s.k) == (False, 17)


def test_switching_auto_k_off_starts_the_slider_at_the_patches_segmented(scene):
    s = scene.animcollage
    s.auto_k, s.k = True, 3
    s.patches = 12  # as the eigengap chose them
    s.auto_k = False
    assert s.k == 12


def test_every_panel_draws_before_anything_ran(scene):
    context = SimpleNamespace(scene=scene, active_object=None)
    main = draw(panels.ANIMCOLLAGE_PT_main, context)
    buttons = [b for n, b in main if n == "operator"]
    stage = {b["operator"]: b for b in buttons}
    assert [stage[f"animcollage.{op}"]["text"] for op in ("segment", "cells_preview", "match", "bake")] == [
        "Segment", "Cells", "Match", "Bake"]
    assert [stage[f"animcollage.{op}"]["icon"] for op in ("segment", "cells_preview", "match", "bake")] == [
        stages.TODO] * 4
    assert {"animcollage.run_all", "animcollage.shuffle_seed", "animcollage.frame_subject"} <= set(stage)
    rows = [b["operator"] for b in buttons][-8:]  # the Render, Export and Apply rows
    assert rows == ["animcollage.frame_subject", "render.render", "render.render", "animcollage.export_pov",
                    "animcollage.export_alembic", "animcollage.export_usd"] + ["animcollage.apply_collage"] * 2
    assert [b["op"].values for b in buttons[-7:-5]] == [{}, {"animation": True}]  # image, animation
    assert [b["op"].values for b in buttons[-2:]] == [{"mode": 'FRAME'}, {"mode": 'SHAPE_KEYS'}]
    props = [(b["data"], b["property"]) for n, b in main if n == "prop"]
    assert {"source", "k", "auto_k", "samples", "seed", "offset", "auto_offset", "conform", "precision",
            "representatives", "viewport_vertices"} <= {name for _, name in props}
    assert (scene.render, "engine") in props and (scene.cycles, "samples") not in props  # EEVEE has its own
    scene.render.engine = 'CYCLES'
    scene.animcollage.source = _cube(scene, "horse")
    main = draw(panels.ANIMCOLLAGE_PT_main, context)
    shown = next(b for n, b in main if n == "prop" and b["property"] == "hide_render")
    assert shown["data"] == scene.animcollage.source and shown["invert_checkbox"] and shown["text"] == "Show Source"
    assert any(n == "prop" and b["data"] == scene.cycles and b["property"] == "samples" for n, b in main)

    picker = draw(panels.ANIMCOLLAGE_PT_shapes, context)
    toggles = [b for n, b in picker if n == "operator" and b["operator"] == "animcollage.toggle_shape"]
    assert [b["op"].values["name"] for b in toggles] == [s.name for s in builtin_shapes()]
    assert all(b["depress"] for b in toggles)  # everything included by default
    assert sum(n == "template_icon" for n, _ in picker) == len(builtin_shapes())
    assert {b["op"].values["tag"] for n, b in picker if n == "operator" and "tag" in b["op"].values} >= {"fruit",
                                                                                                        "industrial"}

    cells = draw(panels.ANIMCOLLAGE_PT_cells, context)
    assert [(n, b["listtype_name"], b["propname"]) for n, b in cells] == [("template_list", "ANIMCOLLAGE_UL_cells",
                                                                           "cells")]
    part = draw(panels.ANIMCOLLAGE_PT_part, context)
    assert texts(part, "label") == ["Select a part of the collage in the viewport"]


def test_panels_draw_a_picked_part_and_its_cell_row(scene):
    s = scene.animcollage
    for cell, shape in enumerate(("apple", "gear")):
        entry = s.cells.add()
        entry.cell, entry.shape, entry.iou = cell, shape, 0.5
    s.cells[1].locked = True
    part = _cube(scene, "01_gear")
    part[names.CELL] = 1
    context = SimpleNamespace(scene=scene, active_object=part)
    calls = draw(panels.ANIMCOLLAGE_PT_part, context)
    assert texts(calls, "label")[0] == "Cell 1: gear"
    assert any(n == "template_icon_view" for n, _ in calls)
    swap = next(b for n, b in calls if n == "operator" and b["operator"] == "animcollage.swap_shape")
    assert swap["op"].values == {"shape": s.picked_shape, "rebake": 'PART'} and s.picked_shape == "apple"
    lock = next(b for n, b in calls if n == "operator" and b["operator"] == "animcollage.lock_cell")
    assert lock["icon"] == 'LOCKED' and lock["depress"]
    main = draw(panels.ANIMCOLLAGE_PT_main, context)
    assert "Match (2/0)" in texts(main, "operator")  # entries without a segmentation: partial

    row = []
    panels.ANIMCOLLAGE_UL_cells.draw_item(None, context, Layout(row), s, s.cells[1], 0, s, "active_cell")
    assert texts(row, "label")[0].split() == ["1", "gear"] and row[-1][1]["icon"] == 'LOCKED'


def test_toggles_include_and_exclude_shapes_and_tags(scene):
    s = scene.animcollage
    assert bpy.ops.animcollage.toggle_shape(name="apple") == {'FINISHED'}
    assert not shapes.is_included(s, "apple")
    assert "apple" not in [item[0] for item in shapes.enum_items(s)]
    bpy.ops.animcollage.toggle_tag(tag="fruit")  # not all fruit on: the tag switches them all on
    fruit = [x.name for x in builtin_shapes() if "fruit" in x.tags]
    assert all(shapes.is_included(s, n) for n in fruit)
    bpy.ops.animcollage.toggle_tag(tag="fruit")
    assert not any(shapes.is_included(s, n) for n in fruit)
    assert len(shapes.included(s, builtin_shapes())) == len(builtin_shapes()) - len(fruit)
    calls = draw(panels.ANIMCOLLAGE_PT_shapes, SimpleNamespace(scene=scene, active_object=None))
    depressed = {b["op"].values["name"]: b["depress"] for n, b in calls if n == "operator" and "name" in b["op"].values}
    assert [n for n, on in depressed.items() if not on] == fruit
    with pytest.raises(RuntimeError, match="no shape has the tag"):
        bpy.ops.animcollage.toggle_tag(tag="nonsense")


def test_named_styles_choose_their_shapes_and_show_which_is_on(scene):
    s = scene.animcollage

    def styles():
        calls = draw(panels.ANIMCOLLAGE_PT_shapes, SimpleNamespace(scene=scene, active_object=None))
        return {b["op"].values["style"]: b["depress"] for n, b in calls if n == "operator" and "style" in b["op"].values}

    assert styles() == dict.fromkeys(("fruit", "vegetable", "industrial", "fruit+vegetable"), False)  # all shapes on
    assert bpy.ops.animcollage.use_style(style="fruit+vegetable") == {'FINISHED'}
    chosen = [x.name for x in builtin_shapes() if {"fruit", "vegetable"} & set(x.tags)]
    assert [x.name for x in shapes.included(s, builtin_shapes())] == chosen and len(chosen) == 19
    assert styles() == {"fruit": False, "vegetable": False, "industrial": False, "fruit+vegetable": True}
    bpy.ops.animcollage.use_style(style="industrial")
    assert all("industrial" in x.tags for x in shapes.included(s, builtin_shapes()))
    with pytest.raises(RuntimeError, match="no style named 'steel'"):
        bpy.ops.animcollage.use_style(style="steel")


def test_shuffle_seed_picks_another_seed(scene):
    s = scene.animcollage
    seeds = []
    for _ in range(5):
        assert bpy.ops.animcollage.shuffle_seed() == {'FINISHED'}
        seeds.append(s.seed)
    assert all(a != b for a, b in zip([0] + seeds, seeds)) and max(seeds) < 10000


def test_user_collection_shapes_join_the_library_and_bad_ones_are_listed(scene):
    s = scene.animcollage
    user = bpy.data.collections.new("My Shapes")
    scene.collection.children.link(user)
    _cube(scene, "brick", user)
    _cube(scene, "open box", user, open_top=True)
    _cube(scene, "apple", user)
    s.user_collection = user
    library, problems = shapes.library(s)
    assert library[-1].name == "brick" and library[-1].tags == ("user",)
    assert len(library) == len(builtin_shapes()) + 1
    assert len(problems) == 2 and "apple" in problems[0] and "not a closed surface" in problems[1]
    calls = draw(panels.ANIMCOLLAGE_PT_shapes, SimpleNamespace(scene=scene, active_object=None))
    assert [b["text"] for n, b in calls if n == "label" and b.get("icon") == 'ERROR'] == problems
    assert "brick" in [item[0] for item in shapes.enum_items(s)]


def test_the_shapes_panel_draws_from_a_remembered_library_until_a_user_shape_changes(scene, monkeypatch):
    s = scene.animcollage
    user = bpy.data.collections.new("My Shapes")
    scene.collection.children.link(user)
    brick = _cube(scene, "brick", user)
    s.user_collection = user
    bpy.context.view_layer.update()  # Blender tells of the new collection and brick
    looked = []
    real = shapes.user_shapes
    monkeypatch.setattr(shapes, "user_shapes", lambda *args: looked.append(1) or real(*args))
    context = SimpleNamespace(scene=scene, active_object=None)
    for _ in range(3):  # redraws
        draw(panels.ANIMCOLLAGE_PT_shapes, context)
    bpy.context.view_layer.update()  # nothing changed
    draw(panels.ANIMCOLLAGE_PT_shapes, context)
    assert len(looked) == 1
    brick.data.vertices[0].co.x -= 0.5  # the artist edits the brick
    brick.data.update()
    bpy.context.view_layer.update()
    size = np.ptp(shapes.library(s)[0][-1].vertices, axis=0)
    assert len(looked) == 2 and np.isclose(size[0] / size[1], 1.5)  # as long again as wide: the edit


def test_thumbnails_are_drawn_once_away_from_the_draw_and_cached(tmp_path, monkeypatch):
    apple = builtin_shapes()[0]
    shape = dataclasses.replace(apple, name="thumbnail_test", vertices=apple.vertices.copy())  # never seen before
    file = thumbnails.path(shape, tmp_path)
    assert thumbnails.icon(shape, tmp_path) == thumbnails.WAITING  # the panel draws on meanwhile
    assert bpy.app.timers.is_registered(thumbnails.show_drawn)
    thumbnails._drawing[file.stem].result(timeout=60)
    assert thumbnails.show_drawn() is None  # loaded; nothing left to draw
    assert file.stem in thumbnails._previews and file.is_file()
    icon = thumbnails.icon(shape, tmp_path)
    assert icon == thumbnails._previews[file.stem].icon_id != thumbnails.WAITING
    stamp = file.stat().st_mtime_ns
    monkeypatch.setattr(thumbnails.animcollage.output.thumbnail, "render_thumbnail",
                        lambda *a, **k: pytest.fail("drawn twice"))
    assert thumbnails.icon(shape, tmp_path) == icon and file.stat().st_mtime_ns == stamp
    key = file.stem
    edited = dataclasses.replace(shape, vertices=shape.vertices * [1.0, 1.0, 0.5])
    assert thumbnails.path(edited, tmp_path) != file  # an edited shape gets a picture of its own
    assert thumbnails._previews[key].image_size[:] == (thumbnails.SIZE, thumbnails.SIZE)


def test_thumbnail_of_a_cube_shows_it_lit_on_a_clear_background():
    vertices = np.array([(x, y, z) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    faces = np.array([(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
                      (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)])
    picture = render_thumbnail(vertices, faces, (0.8, 0.1, 0.1), size=64, azimuth=0, elevation=0)
    assert picture.shape == (64, 64, 4) and picture.dtype == np.uint8
    alpha = picture[..., 3]
    assert alpha[0, 0] == 0 and alpha[32, 32] == 255
    assert abs((alpha > 127).mean() - 0.81) < 0.03  # seen face-on: a square of 90 % of the width
    r, g, b = picture[32, 32, :3].astype(int)
    assert r > 2 * g and g == b  # the base colour, shaded (sRGB)
    side = render_thumbnail(vertices, faces, (0.8, 0.1, 0.1), size=64, azimuth=45, elevation=30)
    assert len(np.unique(side[side[..., 3] == 255][:, 0])) >= 3  # three faces, three shades


def test_preferences_are_the_enabled_extensions_and_the_cache_is_blenders_folder_for_it(tmp_path, monkeypatch):
    """The panel's cache: the preferences' folder, else the extension's user folder (Blender removes it with the
    extension), whatever $ANIMCOLLAGE_CACHE says; the command-line scripts, which do not load the package as an
    extension, keep the command line's ($ANIMCOLLAGE_CACHE)."""
    prefs = preferences.get()
    assert preferences.ADDON == "bl_ext.dev.animcollage" and prefs is not preferences.DEFAULTS
    assert prefs.precision == preferences.DEFAULTS.precision == 4  # the core's MeshDeform precision
    own = Path(bpy.utils.user_resource('EXTENSIONS'), ".user", "dev", "animcollage", "cache")
    monkeypatch.setenv("ANIMCOLLAGE_CACHE", str(tmp_path / "cli"))
    assert preferences.cache_dir() == own
    calls = []
    preferences.ANIMCOLLAGE_AP_preferences.draw(SimpleNamespace(layout=Layout(calls), bl_rna=prefs.bl_rna,
                                                                cache_folder=""), None)
    assert [b["property"] for n, b in calls if n == "prop"] == ["cache_folder", "precision"]
    assert texts(calls, "label") == [f"In use: {own}"]
    prefs.cache_folder = str(tmp_path / "mine")
    try:
        assert preferences.cache_dir() == tmp_path / "mine"
    finally:
        prefs.cache_folder = ""
    monkeypatch.setattr(preferences, "ADDON", "animcollage_extension")  # as animcollage_cli.py loads it
    assert preferences.cache_dir() == tmp_path / "cli"


def test_the_extension_registers_its_command_line_with_blender(tmp_path, monkeypatch, capsys):
    """``blender -c animcollage …`` runs the command line with Blender (bake included): registered on enable,
    unregistered on disable; bad input is one error line and exit code 2."""
    calls = []

    def recorded(name):
        real = getattr(bpy.utils, name)

        def call(*args):
            calls.append((name, args, real(*args)))
            return calls[-1][2]
        return call

    for name in ("register_cli_command", "unregister_cli_command"):
        monkeypatch.setattr(bpy.utils, name, recorded(name))
    for _ in range(2):
        bpy.ops.preferences.addon_disable(module=preferences.ADDON)
        bpy.ops.preferences.addon_enable(module=preferences.ADDON)
    assert [name for name, _, _ in calls] == ["unregister_cli_command", "register_cli_command"] * 2
    assert calls[1][1] == calls[3][1] == ("animcollage", operators.commands.command)
    assert calls[2][1] == (calls[1][2],)  # disabling unregisters what enabling registered
    run = operators.commands.command

    assert run(["library", "list", "--shapes", "fruit"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert listed == [shape.name for shape in builtin_shapes() if "fruit" in shape.tags]
    assert run(["--help"]) == 0 and "bake" in capsys.readouterr().out
    out = tmp_path / "x.blend"
    assert run(["bake", str(tmp_path / "missing"), "-k", "3", "-o", str(out)]) == 2
    error = capsys.readouterr().err.splitlines()
    assert len(error) == 1 and error[0].startswith("error: ") and "missing" in error[0] and not out.exists()
