"""The artist's stage operators in bpy, driven through ``bpy.ops`` on the demo creature.

Covers: segment (face colours, neighbours distinct, source untouched), cells preview (closed),
match (entries, locks, hand-picked shapes), bake, swap, rebind, save and reload, undo, cancel
and failure (the scene as it was), and errors reported without a traceback.
"""

import time

import bpy
import numpy as np
import pytest

from bl_ext.dev.animcollage import animcollage, operators
from bl_ext.dev.animcollage.animcollage.data.creature import make_creature
from bl_ext.dev.animcollage.animcollage.mesh import face_adjacency
from bl_ext.dev.animcollage.operators import bake, collages, jobs, live_k, names, render, scene_io, stages
from bl_ext.dev.animcollage.operators.state import IDENTITY

K, SAMPLES, FRAMES = 8, 400, 12


pytestmark = pytest.mark.usefixtures("addon")


@pytest.fixture(scope="module")
def creature():
    return make_creature(n_frames=FRAMES).animation


def fresh_scene(creature, source=True):
    """An empty file with the creature playing on frames 1..12, set as the source when ``source``."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    obj = scene_io.animation_to_object(creature, scene.collection, "creature")
    scene.frame_start, scene.frame_end = 1, FRAMES
    s = scene.animcollage
    s.auto_k, s.k, s.samples = False, K, SAMPLES
    if source:
        s.source = obj
    return scene


@pytest.fixture(scope="module")
def baked(creature, tmp_path_factory):
    """A .blend after Run All (segment, cells, match, bake)."""
    fresh_scene(creature)
    assert bpy.ops.animcollage.run_all() == {'FINISHED'}
    path = tmp_path_factory.mktemp("stages") / "baked.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return path


def open_baked(baked):
    bpy.ops.wm.open_mainfile(filepath=str(baked))
    return bpy.context.scene


def snapshot(scene):
    """Everything a stage may change: data-block names, settings, frames, stored labels, part bindings."""
    settings = jobs._save(scene.animcollage)
    settings = {k: [dict(i) for i in v] if isinstance(v, list) else v for k, v in settings.items()}
    settings = {k: getattr(v, "name", v) if isinstance(v, bpy.types.ID) else v for k, v in settings.items()}
    labels = stages.stored_labels(scene.animcollage) if scene.animcollage.segmentation else None
    return dict(objects=sorted(o.name for o in bpy.data.objects), meshes=sorted(m.name for m in bpy.data.meshes),
                collections=sorted(c.name for c in bpy.data.collections), settings=settings,
                frames=(scene.frame_start, scene.frame_end, scene.frame_current),
                labels=None if labels is None else labels.tolist(),
                bound=sorted((o.name, o.modifiers["MeshDeform"].is_bound) for o in stages.part_objects(scene)))


def pick(scene, cell):
    """Select the part of ``cell`` and make it active, as clicking it in the viewport does."""
    obj = stages.part_objects(scene, {cell})[0]
    for other in bpy.context.view_layer.objects:
        other.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    return obj


def assert_patch_colours(preview, labels, faces):
    """The preview's face colours: one per patch, different across every patch boundary."""
    colour = preview.data.attributes[names.COLOURS]
    assert colour.domain == 'FACE' and len(colour.data) == len(faces)
    rgba = np.empty(4 * len(colour.data), np.float32)
    colour.data.foreach_get("color_srgb", rgba)
    rgba = rgba.reshape(-1, 4)
    adjacent = face_adjacency(faces).tocoo()
    across = labels[adjacent.row] != labels[adjacent.col]
    assert across.any()
    assert (np.abs(rgba[adjacent.row[across]] - rgba[adjacent.col[across]]).max(axis=1) > 0.05).all()
    same = ~across
    assert np.abs(rgba[adjacent.row[same]] - rgba[adjacent.col[same]]).max() < 1e-6  # one colour per patch


OPERATORS = ("segment", "cells_preview", "match", "bake", "run_all", "swap_shape", "rebind", "lock_cell",
             "frame_subject", "export_pov", "export_alembic", "export_usd")
"""Every operator that needs something before it can run."""


def waiting_for(scene):
    """{operator: why its button is greyed out} for the operators of :data:`OPERATORS` that cannot run now.

    The reason is the poll message, which is also the error of a script calling the operator; that call must
    change nothing.
    """
    reasons = {}
    for name in OPERATORS:
        operator = getattr(bpy.ops.animcollage, name)
        if not operator.poll():
            before = snapshot(scene)
            with pytest.raises(RuntimeError) as error:
                operator()
            assert snapshot(scene) == before
            reasons[name] = str(error.value).partition("poll() ")[2]
    return reasons


def test_buttons_wait_for_what_they_need_and_say_what_it_is(creature):
    scene = fresh_scene(creature, source=False)
    s = scene.animcollage
    source, match, bake_first = "Pick the animated mesh as Source", "Run Match first", "Bake the collage first"
    assert waiting_for(scene) == {**dict.fromkeys(("segment", "cells_preview", "match", "bake", "run_all",
                                                    "swap_shape"), source),
                                  "rebind": match, "lock_cell": match,
                                  **dict.fromkeys(("frame_subject", "export_pov", "export_alembic", "export_usd"),
                                                  bake_first)}
    s.source = bpy.data.objects["creature"]
    assert {name: waiting_for(scene).get(name) for name in ("segment", "run_all", "cells_preview", "match", "bake",
                                                             "swap_shape")} == {
        "segment": None, "run_all": None, **dict.fromkeys(("cells_preview", "match", "bake", "swap_shape"),
                                                          "Run Segment first")}
    labels = scene_io.mesh_object(creature.positions[0], creature.faces, scene.collection, "labels")
    labels.data.attributes.new(names.LABELS, 'INT', 'FACE')
    s.segmentation = labels  # what Segment leaves
    reasons = waiting_for(scene)
    assert "cells_preview" not in reasons and "match" not in reasons
    assert [reasons[name] for name in ("bake", "swap_shape", "rebind", "lock_cell")] == [match] * 4
    s.cells.add()  # what Match leaves
    reasons = waiting_for(scene)
    assert not {"bake", "swap_shape", "lock_cell"} & set(reasons)
    assert reasons["rebind"] == "Select a part of the collage in the viewport"
    part = scene_io.mesh_object(creature.positions[0], creature.faces, scene.collection, "part")
    part[names.CELL] = 0
    part.select_set(True)
    collages.new_collection("Collage", names.COLLAGE, scene.collection)[names.SOURCE] = s.source  # what Bake leaves
    assert waiting_for(scene) == {}

    bpy.context.view_layer.objects.active = s.source
    bpy.ops.object.mode_set(mode='EDIT')
    try:
        reasons = waiting_for(scene)
    finally:
        bpy.ops.object.mode_set(mode='OBJECT')
    assert set(reasons) == {"segment", "cells_preview", "match", "bake", "run_all", "swap_shape", "rebind"}
    assert set(reasons.values()) == {"Switch to Object Mode"}
    jobs._running.append(None)  # while a job runs, none starts
    try:
        reasons = waiting_for(scene)
    finally:
        jobs._running.remove(None)
    assert reasons == dict.fromkeys(OPERATORS, "Wait for the running collage job to end (Esc cancels it)")


def test_segment_reports_the_cores_warning_of_patches_in_pieces(capsys):
    """Three separate balls and k=2: one patch gathers two balls, and the operator says so (in the panel: the
    status bar and the Info editor), then its result."""
    import trimesh

    ball = trimesh.creation.icosphere(subdivisions=1, radius=0.4)
    n = len(ball.vertices)
    vertices = np.concatenate([ball.vertices + [i, 0, 0] for i in range(3)])
    lift = np.zeros((6, 3 * n, 3))
    lift[:, :n, 2] = lift[:, 2 * n:, 1] = 0.1 * np.arange(6)[:, None]
    beads = animcollage.MeshAnimation(np.concatenate([ball.faces + i * n for i in range(3)]),
                                      (vertices + lift).astype(np.float32), name="beads")
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 6
    s = scene.animcollage
    s.source = scene_io.animation_to_object(beads, scene.collection, "beads")
    s.auto_k, s.k, s.samples = False, 2, 100
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    reports = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("Segment:")]
    assert len(reports) == 2 and reports[0].startswith("Warning: Segment: beads has 3 separate pieces, more than k=2")
    assert reports[1] == "Warning: Segment: 2 patches (1 warning)"


def _split_tube(frames=6):
    """A capped tube (radius 0.3, z 0..2) whose two halves meet at z=1 in two copies of the ring there (a seam, as
    an OBJ's UV seam may leave it); the top half turns about the x axis by 0.15 rad a frame, the seam ring half as
    far, so its copies coincide in every frame. Returns the MeshAnimation."""
    ring = 12
    angles = 2 * np.pi * np.arange(ring) / ring
    circle = 0.3 * np.column_stack([np.cos(angles), np.sin(angles)])
    heights = (0.0, 0.5, 1.0, 1.0, 1.5, 2.0)  # rings 2 and 3: the seam's two copies
    vertices = np.concatenate([np.column_stack([circle, np.full(ring, z)]) for z in heights] + [[[0, 0, 0], [0, 0, 2]]])
    faces = []
    for lo in (0, 1, 3, 4):  # the quads between consecutive rings of one half
        for i in range(ring):
            a, b, c, d = lo * ring + i, lo * ring + (i + 1) % ring, (lo + 1) * ring + (i + 1) % ring, (lo + 1) * ring + i
            faces += [(a, b, c), (a, c, d)]
    bottom, top = 6 * ring, 6 * ring + 1
    faces += [(bottom, (i + 1) % ring, i) for i in range(ring)]
    faces += [(top, 5 * ring + i, 5 * ring + (i + 1) % ring) for i in range(ring)]
    weight = np.where(vertices[:, 2] > 1, 1.0, np.where(vertices[:, 2] == 1, 0.5, 0.0))
    positions = []
    for f in range(frames):
        angle = 0.15 * f * weight
        y, z = vertices[:, 1], vertices[:, 2] - 1
        positions.append(np.column_stack([vertices[:, 0], y * np.cos(angle) - z * np.sin(angle),
                                          1 + y * np.sin(angle) + z * np.cos(angle)]))
    return animcollage.MeshAnimation(np.array(faces), np.array(positions, np.float32), name="tube")


def test_segment_colours_patches_apart_where_they_meet_only_across_a_seam():
    """A tube in two pieces welded by the intake at their seam: the two patches meet only there, and the preview
    colours them apart (its palette is the cleaned mesh's, whose labels the stages segment)."""
    tube = _split_tube()
    mesh = animcollage.intake.clean(tube).mesh
    assert (tube.n_vertices - mesh.n_vertices, mesh.n_faces) == (12, tube.n_faces)  # the seam welded, nothing dropped
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, tube.n_frames
    s = scene.animcollage
    s.source = scene_io.animation_to_object(tube, scene.collection, "tube")
    s.auto_k, s.k, s.samples = False, 2, 100
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    labels = stages.stored_labels(s, tube.n_faces)
    assert s.patches == 2 and len(set(labels[tube.faces.min(axis=1) < 2 * 12])) == 1  # the bottom's faces: one patch
    assert_patch_colours(s.segmentation, labels, mesh.faces)


def test_segment_colours_patches_on_a_preview_and_leaves_the_source_alone(creature):
    scene = fresh_scene(creature)
    source = scene.animcollage.source

    def state_of(obj):
        co = np.empty(3 * len(obj.data.vertices), np.float32)
        obj.data.vertices.foreach_get("co", co)
        return (sorted(obj.data.attributes.keys()), len(obj.data.shape_keys.key_blocks), co.tolist(),
                [tuple(r) for r in obj.matrix_world], [c.name for c in obj.users_collection])

    before = state_of(source)
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    s = scene.animcollage
    preview = s.segmentation
    assert preview.name in stages.previews(scene).objects and preview is not source
    assert stages.previews(scene).hide_render  # never in a render
    assert state_of(source) == before

    labels = stages.stored_labels(s, creature.n_faces)
    assert s.patches == labels.max() + 1 == K
    assert_patch_colours(preview, labels, creature.faces)
    scene.frame_set(7)  # the patches play with the source
    depsgraph = bpy.context.evaluated_depsgraph_get()
    shown, playing = (scene_io.evaluated_mesh(obj, depsgraph)[0] for obj in (preview, source))
    np.testing.assert_allclose(shown, playing, atol=1e-5)
    assert np.abs(playing - creature.positions[0]).max() > 0.01 and state_of(source) == before

    s.auto_k = True  # the eigengap's choice is made and recorded: the creature's 12 rigid parts
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    assert s.eigengap_k == s.patches == 12


def test_resegmenting_keeps_the_entries_of_cells_that_did_not_change(baked, capsys):
    scene = open_baked(baked)
    s = scene.animcollage
    bpy.ops.animcollage.lock_cell(cell=1)
    entries = [(e.cell, e.shape, e.locked, tuple(e.matrix)) for e in s.cells]
    labels = stages.stored_labels(s)
    assert bpy.ops.animcollage.segment() == {'FINISHED'}  # same settings, same labels: everything kept
    assert "Segment:   5% segmenting creature" in capsys.readouterr().out  # the background progress line
    assert [(e.cell, e.shape, e.locked, tuple(e.matrix)) for e in s.cells] == entries
    assert stages.stage_states(s)["match"][0] == stages.DONE and stages.stage_states(s)["bake"][0] == stages.DONE
    # pretend the previous segmentation had patches 0 and 1 as one: re-segmenting changes just those two
    merged = np.where(labels == 1, 0, labels)
    s.segmentation.data.attributes[names.LABELS].data.foreach_set("value", merged)
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    np.testing.assert_array_equal(stages.stored_labels(s), labels)
    assert [(e.cell, e.shape, e.locked, tuple(e.matrix)) for e in s.cells] == entries[2:]
    assert stages.stage_states(s)["match"] == (stages.STALE, f"Match ({len(entries) - 2}/{len(entries)})")
    assert stages.stage_states(s)["cells"][0] == stages.TODO  # the cells preview showed other cells
    assert stages.stage_states(s)["bake"][0] == stages.STALE


def test_a_new_k_resegments_once_the_slider_rests_from_the_cached_motion_analysis(creature):
    scene = fresh_scene(creature)
    s = scene.animcollage
    s.k = 9  # nothing segmented yet: the slider just sets k
    assert s.segmentation is None and not live_k.ready(scene)
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    assert s.patches == 9 and live_k.ready(scene)
    analysis = live_k.cache["analysis"]
    start = time.perf_counter()
    for k in (8, 7):  # a drag on the slider: each step's update returns at once
        s.k = k
    assert time.perf_counter() - start < 0.1 and s.patches == 9
    assert bpy.app.timers.is_registered(live_k.resegment_now)
    bpy.app.timers.unregister(live_k.resegment_now)
    assert live_k.resegment_now() is None  # what the timer does once the slider rests: new patches and colours
    labels = stages.stored_labels(s, creature.n_faces)
    assert s.patches == labels.max() + 1 == 7 and live_k.cache["analysis"] is analysis
    assert stages.stage_states(s)["segment"][0] == stages.DONE
    assert_patch_colours(s.segmentation, labels, creature.faces)
    live_k.cache.clear()  # the same k from scratch gives the same labels
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    np.testing.assert_array_equal(stages.stored_labels(s), labels)
    s.seed = 3  # the cache no longer fits: a new k waits for Segment
    assert not live_k.ready(scene)
    s.k = 8
    assert not bpy.app.timers.is_registered(live_k.resegment_now)
    assert s.patches == 7 and stages.stage_states(s)["segment"][0] == stages.STALE


def test_segment_takes_the_labels_of_another_object_with_the_same_mesh(creature):
    scene = fresh_scene(creature)
    s = scene.animcollage
    source = s.source
    backwards = animcollage.MeshAnimation(creature.faces, creature.positions[::-1].copy())  # other reference pose
    other = scene_io.animation_to_object(backwards, scene.collection, "other")
    s.source = other
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    own = stages.stored_labels(s)
    s.source, s.segmentation_source = source, other
    assert bpy.ops.animcollage.segment() == {'FINISHED'}
    np.testing.assert_array_equal(stages.stored_labels(s, creature.n_faces), own)
    preview = np.empty(3 * creature.n_vertices, np.float32)
    s.segmentation.data.vertices.foreach_get("co", preview)
    shown = np.empty_like(preview)
    source.data.vertices.foreach_get("co", shown)
    np.testing.assert_allclose(preview, shown)  # shown on the source's own rest pose
    small = make_creature(n_frames=FRAMES, resolution=0.05).animation
    s.segmentation_source = scene_io.animation_to_object(small, scene.collection, "small")
    before = snapshot(scene)
    with pytest.raises(RuntimeError, match="same mesh"):
        bpy.ops.animcollage.segment()
    assert snapshot(scene) == before


def test_cells_preview_is_closed_and_one_cell_per_patch(creature):
    scene = fresh_scene(creature)
    bpy.ops.animcollage.segment()
    scene.frame_set(5)
    assert bpy.ops.animcollage.cells_preview() == {'FINISHED'}
    s = scene.animcollage
    mesh = s.cells_preview.data
    tris = np.empty(3 * len(mesh.polygons), np.int32)
    mesh.polygons.foreach_get("vertices", tris)
    tris = tris.reshape(-1, 3)
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    forward = np.unique(directed, axis=0, return_counts=True)
    backward = np.unique(directed[:, ::-1], axis=0, return_counts=True)
    np.testing.assert_array_equal(forward[0], backward[0])  # closed: each edge as often both ways
    np.testing.assert_array_equal(forward[1], backward[1])
    cell = np.empty(len(mesh.polygons), np.int32)
    mesh.attributes[names.CELL].data.foreach_get("value", cell)
    assert sorted(set(cell.tolist())) == list(range(s.patches))
    assert s.cells_preview[names.PREVIEW_FRAME] == 5 and stages.stage_states(s)["cells"][0] == stages.DONE
    with pytest.raises(RuntimeError, match="Run Match first"):
        bpy.ops.animcollage.bake()
    assert stages.previews(scene) is not None and not collages.collages(scene)


def test_run_all_fills_the_entries_and_bakes_a_bound_collage(baked):
    scene = open_baked(baked)
    s = scene.animcollage
    library = {shape.name for shape in operators.shapes.library(s)[0]}
    assert [e.cell for e in s.cells] == list(range(s.patches))
    for e in s.cells:
        assert e.shape in library and not e.locked and not e.chosen and 0 <= e.reference_frame < FRAMES
        assert not np.allclose(e.matrix, IDENTITY) and e.iou > 0
    parts = stages.part_objects(scene)
    assert sorted(o[names.CELL] for o in parts) == list(range(s.patches))
    for obj in parts:
        entry = s.cells[obj[names.CELL]]
        assert obj[names.SHAPE] == entry.shape
        assert obj.modifiers["MeshDeform"].is_bound
        iou = np.array(obj[names.IOU])  # the part's IoU with its cell at every frame, on its entry too
        assert len(iou) == FRAMES and 0 < iou.min() <= iou.max() <= 1
        assert np.isclose(entry.iou_mean, iou.mean()) and np.isclose(entry.iou_min, iou.min())
    assert {state for state, _ in stages.stage_states(s).values()} == {stages.DONE}
    # ready for F12: the bake's render settings on the scene's first collage; the source off in renders
    assert (scene.render.engine, scene.cycles.samples) == ('CYCLES', render.SAMPLES) and s.source.hide_render


def test_swap_changes_the_picked_part_only(baked, monkeypatch):
    scene = open_baked(baked)
    s = scene.animcollage
    assert bpy.ops.animcollage.cells_preview() == {'FINISHED'}  # the cells built once in the session
    monkeypatch.setattr(animcollage.pipeline.Pipeline, "build_cells", lambda self: pytest.fail("cells built again"))
    obj = pick(scene, 0)
    new = "apple" if obj[names.SHAPE] != "apple" else "pear"
    others = {o.name: np.array([v.co[:] for v in o.data.vertices]) for o in stages.part_objects(scene) if o is not obj}
    assert bpy.ops.animcollage.swap_shape(shape=new) == {'FINISHED'}
    part = stages.part_objects(scene, {0})
    assert len(part) == 1 and part[0][names.SHAPE] == new and part[0].modifiers["MeshDeform"].is_bound
    assert s.cells[0].shape == new and s.cells[0].chosen
    assert bpy.context.view_layer.objects.active == part[0]
    now = {o.name: np.array([v.co[:] for v in o.data.vertices]) for o in stages.part_objects(scene) if o is not part[0]}
    assert now.keys() == others.keys() and all(np.array_equal(now[n], others[n]) for n in now)
    helpers = sorted(o.name for p in stages.part_objects(scene) for o in collages.helpers(p))  # no cage left over
    cages = collages.cages_of(collages.collage_of(scene, s.source))
    assert helpers == sorted(o.name for o in cages.objects) and len(helpers) >= s.patches
    assert stages.stage_states(s)["bake"][0] == stages.DONE
    s.active_cell = 4  # picking a row of the cell list picks the part in the viewport
    assert bpy.context.view_layer.objects.active[names.CELL] == 4


def test_locked_and_chosen_cells_survive_rematching(baked):
    scene = open_baked(baked)
    s = scene.animcollage
    assert bpy.ops.animcollage.lock_cell(cell=1) == {'FINISHED'} and s.cells[1].locked
    assert bpy.ops.animcollage.swap_shape(shape="dumbbell", cell=2, rebake='ALL') == {'FINISHED'}
    assert stages.part_objects(scene, {2})[0][names.SHAPE] == "dumbbell"
    assert stages.stage_states(s)["bake"][0] == stages.DONE and len(stages.part_objects(scene)) == s.patches
    locked = (s.cells[1].shape, tuple(s.cells[1].matrix), s.cells[1].reference_frame)
    bpy.ops.animcollage.toggle_shape(name=locked[0])  # the matcher may not pick it for unlocked cells
    assert not operators.shapes.is_included(s, locked[0])
    assert bpy.ops.animcollage.match() == {'FINISHED'}
    assert (s.cells[1].shape, tuple(s.cells[1].matrix), s.cells[1].reference_frame) == locked
    assert s.cells[2].shape == "dumbbell" and s.cells[2].chosen
    assert all(e.shape != locked[0] for e in s.cells if e.cell not in (1, 2))
    assert stages.stage_states(s)["bake"][0] == stages.STALE  # the collage is from before
    pick(scene, 1)
    assert bpy.ops.animcollage.lock_cell() == {'FINISHED'} and not s.cells[1].locked


def test_rebind_keeps_a_move_and_rebaking_reapplies_it_and_save_reload_keeps_state(baked, tmp_path):
    scene = open_baked(baked)
    s = scene.animcollage
    obj = pick(scene, 3)
    obj.location = (0.05, -0.02, 0.03)
    obj.rotation_euler = (0.0, 0.0, 0.3)
    obj.scale = (1.1, 1.1, 1.1)
    bpy.context.view_layer.update()
    moved = np.array(obj.matrix_world)
    assert bpy.ops.animcollage.rebind() == {'FINISHED'}
    np.testing.assert_allclose(stages.matrix_of(s.cells[3].offset), moved, atol=1e-6)
    scene.frame_set(s.cells[3].reference_frame + 1)  # at t_m the bound part sits exactly where it was put
    light = collages.viewport_mesh(obj)
    with collages.whole_in_viewport([obj]):
        v, _ = scene_io.evaluated_mesh(obj, bpy.context.evaluated_depsgraph_get())
    shown, _ = scene_io.evaluated_mesh(obj, bpy.context.evaluated_depsgraph_get())  # its viewport mesh
    for mesh, now in ((obj.data, v), (light.data, shown)):
        rest = np.array([p.co[:] for p in mesh.vertices]) @ moved[:3, :3].T + moved[:3, 3]
        assert np.abs(now - rest).max() < 1e-4

    bpy.ops.animcollage.lock_cell(cell=4)
    bpy.ops.animcollage.toggle_tag(tag="fruit")
    s.viewport_vertices = 100000  # above every shape: the bake makes no light copies
    assert bpy.ops.animcollage.bake() == {'FINISHED'}  # re-running the bake keeps the move
    again = stages.part_objects(scene, {3})[0]
    np.testing.assert_allclose(np.array(again.matrix_world), moved, atol=1e-6)
    assert again.modifiers["MeshDeform"].is_bound
    assert not any(collages.viewport_mesh(obj) for obj in stages.part_objects(scene))

    state = snapshot(scene)
    path = tmp_path / "edited.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert len(bpy.context.scene.animcollage.cells) == 0
    bpy.ops.wm.open_mainfile(filepath=str(path))
    scene = bpy.context.scene
    assert snapshot(scene) == state
    s = scene.animcollage
    assert s.source.name == "creature" and s.k == K and s.samples == SAMPLES and s.cells[4].locked
    assert {n.name for n in s.excluded_shapes} >= {"apple", "banana", "cherry"}
    np.testing.assert_allclose(stages.matrix_of(s.cells[3].offset), moved, atol=1e-6)


def test_rebake_keeps_a_camera_the_artist_moved_and_frame_subject_remakes_it(baked, capsys):
    """Re-baking keeps a camera the artist moved (Frame Subject makes it again), and the render engine they chose."""
    scene = open_baked(baked)
    scene.render.engine = 'BLENDER_WORKBENCH'
    camera = scene.camera
    assert camera.name == names.CAMERA and camera.animation_data is None  # the creature stays in place
    framed = np.array(camera.matrix_world)
    assert bpy.ops.animcollage.bake() == {'FINISHED'}  # untouched: framed again, the same way
    np.testing.assert_allclose(np.array(camera.matrix_world), framed, atol=1e-2)
    assert scene.render.engine == 'BLENDER_WORKBENCH' 
    moved = camera.location.x + 1.0
    camera.location.x = moved
    assert bpy.ops.animcollage.bake() == {'FINISHED'}
    assert "your camera kept" in capsys.readouterr().out
    assert scene.camera == camera and np.isclose(camera.location.x, moved)
    assert bpy.ops.animcollage.frame_subject() == {'FINISHED'}
    np.testing.assert_allclose(np.array(camera.matrix_world), framed, atol=1e-2)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    with pytest.raises(RuntimeError, match="Bake the collage first"):  # one error, nothing made
        bpy.ops.animcollage.frame_subject()
    assert bpy.context.scene.camera is None


def test_apply_collage_copies_the_parts_as_plain_meshes(baked):
    """At the current frame, or playing by shape keys: the whole shapes as renders show them, with their materials,
    no modifiers; the live collage hidden."""
    scene = open_baked(baked)
    root = collages.collage_of(scene, scene.animcollage.source)
    parts = sorted(stages.part_objects(scene), key=lambda o: o[names.CELL])

    def whole(frame):
        scene.frame_set(frame)
        with collages.whole_in_viewport(parts):
            return [scene_io.evaluated_mesh(o, bpy.context.evaluated_depsgraph_get())[0] for o in parts]

    at = {frame: whole(frame) for frame in (3, 9)}
    for mode, frames in (('SHAPE_KEYS', (3, 9)), ('FRAME', (9,))):
        assert bpy.ops.animcollage.apply_collage(mode=mode) == {'FINISHED'}
        applied = bpy.data.collections[f"{root.name} Applied" + (".001" if mode == 'FRAME' else "")]
        copies = sorted(applied.objects, key=lambda o: o.name)
        assert [c.name.split(".")[0] for c in copies] == [p.name for p in parts]
        assert not any(c.modifiers or names.CELL in c for c in copies)
        assert [c.data.materials[0] for c in copies] == [p.data.materials[0] for p in parts]
        assert bool(copies[0].data.shape_keys) == (mode == 'SHAPE_KEYS')
        for frame in frames:
            scene.frame_set(frame)
            depsgraph = bpy.context.evaluated_depsgraph_get()
            for copy, expected in zip(copies, at[frame]):
                np.testing.assert_allclose(scene_io.evaluated_mesh(copy, depsgraph)[0], expected, atol=1e-4)
        assert root.hide_render and bpy.context.view_layer.layer_collection.children[root.name].hide_viewport


def test_undo_takes_a_stage_back(creature):
    fresh_scene(creature)
    bpy.ops.ed.undo_push(message="before segment")
    assert bpy.ops.animcollage.segment('EXEC_DEFAULT', True) == {'FINISHED'}  # True: push undo as the UI does
    assert bpy.context.scene.animcollage.segmentation is not None
    assert bpy.ops.ed.undo() == {'FINISHED'}
    s = bpy.context.scene.animcollage
    assert s.segmentation is None and s.patches == 0 and stages.previews(bpy.context.scene) is None
    assert s.source is not None and s.k == K


def _cancel_at(prefix):
    def listener(idname, fraction, text):
        if text.startswith(prefix):
            jobs.request_cancel()
    return listener


def test_cancel_leaves_the_scene_as_it_was(baked):
    scene = open_baked(baked)
    s = scene.animcollage
    s.k = K - 3  # a run that would change the segmentation, the entries and the collage
    before = snapshot(scene)
    for operator, prefix in ((bpy.ops.animcollage.segment, "showing"),
                             (bpy.ops.animcollage.run_all, "binding")):
        jobs.listeners.append(_cancel_at(prefix))
        try:
            assert operator() == {'CANCELLED'}
        finally:
            jobs.listeners.clear()
        assert snapshot(scene) == before


def test_a_failure_half_way_puts_the_scene_back(baked, monkeypatch, capsys):
    """A bug: one line in the report, its traceback on stderr (for a bug report), the scene as it was."""
    scene = open_baked(baked)
    before = snapshot(scene)
    pick(scene, 5)

    def broken(*args, **kwargs):
        raise RuntimeError("adding exploded")

    monkeypatch.setattr(bake, "add_part", broken)
    with pytest.raises(RuntimeError, match="internal error .*adding exploded"):
        bpy.ops.animcollage.swap_shape(shape="gear")
    assert snapshot(scene) == before
    error = capsys.readouterr().err
    assert error.startswith("Traceback (most recent call last):") and "RuntimeError: adding exploded" in error


def test_a_backup_puts_back_what_a_job_changed_and_made(creature):
    scene = fresh_scene(creature)
    source, engine = scene.animcollage.source, scene.render.engine
    backup = jobs.Backup(scene)
    backup.change(source, "hide_render", True)  # what Bake does to the source
    backup.change(scene.render, "engine", 'CYCLES')
    made = bpy.data.objects.new("made", None)
    scene.collection.objects.link(made)
    for idblock in (made, bpy.data.node_groups.new("made", 'GeometryNodeTree'), bpy.data.materials.new("made")):
        backup.track(idblock)
    assert source.hide_render and scene.render.engine == 'CYCLES'
    backup.restore()
    assert not source.hide_render and scene.render.engine == engine
    assert "made" not in bpy.data.objects and "made" not in bpy.data.node_groups and "made" not in bpy.data.materials


def test_jobs_run_work_in_a_thread_and_cancel_while_it_runs(job_operator):
    """The modal path's machinery (Esc is request_cancel) without the event loop."""
    import threading

    release = threading.Event()

    def run(job):
        yield 0.5, "waiting"
        thread = yield jobs.Work(lambda: (release.wait(5), threading.current_thread().name)[1])
        return f"ran in {thread}"

    context = bpy.context
    for cancel in (False, True):
        op = job_operator(jobs, run)
        op._start(context, threaded=True)
        assert op._step(context) is None and op._step(context) is None  # progress, then the Work submitted
        assert op._future is not None and op._step(context) is None  # still running: the UI would go on
        if cancel:
            jobs.request_cancel()
            assert op._step(context) == {'CANCELLED'} and op.log[-1][0] == {'WARNING'}
            release.set()
        else:
            release.set()
            while (result := op._step(context)) is None:
                time.sleep(0.01)
            assert result == {'FINISHED'} and op.log[-1] == ({'INFO'}, "Job: ran in animcollage")
        release.clear()


def test_a_jobs_input_warnings_are_reported_once_each_before_its_result(job_operator):
    """From the job and from its Work in the worker thread; other warnings are shown as usual, and the warning
    filters are as they were once the job has ended."""
    import warnings

    def run(job):
        warnings.warn("patch 2 is thin", animcollage.errors.InputWarning)
        yield jobs.Work(warnings.warn, "part 3 fell back to Surface Deform", animcollage.errors.InputWarning)
        warnings.warn("patch 2 is thin", animcollage.errors.InputWarning)
        warnings.warn("not for the artist", DeprecationWarning)
        return "done"

    filters = list(warnings.filters)
    for threaded in (False, True):
        op = job_operator(jobs, run)
        with pytest.warns(DeprecationWarning, match="not for the artist"):
            op._start(bpy.context, threaded=threaded)
            while (result := op._step(bpy.context)) is None:
                time.sleep(0.01)
        assert result == {'FINISHED'} and warnings.filters == filters
        assert op.log == [({'WARNING'}, "Job: patch 2 is thin"), ({'WARNING'}, "Job: part 3 fell back to Surface Deform"),
                          ({'WARNING'}, "Job: done (2 warnings)")]
