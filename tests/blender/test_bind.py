"""A bake never aborts on a bind: a part whose bind fails falls back, with one warning, until it moves with its cell."""

import warnings

import bpy
import numpy as np
import trimesh

from bl_ext.dev.animcollage import animcollage
from bl_ext.dev.animcollage.animcollage.animate.collage import Collage
from bl_ext.dev.animcollage.animcollage.errors import InputWarning
from bl_ext.dev.animcollage.operators import bake, collages, names, scene_io


def played(obj, scene, frame):
    """Part ``obj``'s vertices as renders see them at scene frame ``frame``, world space."""
    scene.frame_set(frame)
    with collages.whole_in_viewport([obj]):
        return scene_io.evaluated_mesh(obj, bpy.context.evaluated_depsgraph_get())[0]


def bake_with_failures(collage, shapes, failures, monkeypatch, precision=bake.DEFAULT_PRECISION):
    """Bake ``collage`` (MeshDeform at ``precision``) in an empty scene where the first ``failures`` bind attempts
    fail; (scene, parts, warnings)."""
    real, calls = bake._bind_modifier, []

    def failing(target, modifier):
        calls.append(target.name)
        return False if len(calls) <= failures else real(target, modifier)

    monkeypatch.setattr(bake, "_bind_modifier", failing)
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        bake.bake_collage(scene, collage, shapes, precision=precision)
    parts = sorted(collages.collage_root(scene).objects, key=lambda o: o[names.CELL])
    return scene, parts, [str(w.message) for w in caught if issubclass(w.category, InputWarning)]


def test_a_part_whose_first_bind_fails_binds_at_the_next_precision(toy_collage, monkeypatch):
    """Baked at the lowest precision (3; each step up costs about 8 times the bind's time)."""
    collage, shapes = toy_collage
    scene, parts, said = bake_with_failures(collage, shapes, 1, monkeypatch, precision=3)
    first = parts[0]
    assert len(said) == 1 and said[0].startswith(first.name) and "precision 4" in said[0], said
    assert collages.deform_modifier(first).is_bound and collages.deform_modifier(first).precision == 4
    assert all(collages.deform_modifier(p).is_bound and collages.deform_modifier(p).precision == 3 for p in parts[1:])
    for f in range(4):
        np.testing.assert_allclose(played(first, scene, 1 + f), collage.parts[0].positions[f], atol=0.02)


def test_a_part_that_binds_nowhere_plays_frames_of_its_own(toy_collage, monkeypatch):
    """Every MeshDeform attempt fails for the first part (its precision 4, the one above it, then the coarser cage:
    its round cage, a third as thick as wide, needs no grid finer than 3): it plays the core's frames by shape keys,
    without a modifier or a cage left behind; the others bind as usual; binding it again does nothing and says
    nothing."""
    collage, shapes = toy_collage
    attempts = 1 + 1 + 1  # its precision, one above it, the coarser cage
    scene, parts, said = bake_with_failures(collage, shapes, attempts, monkeypatch)
    first = parts[0]
    assert len(said) == 1 and said[0].startswith(first.name) and "frames of its own" in said[0], said
    assert collages.deform_modifier(first) is None and not collages.helpers(first)
    assert not [o for o in collages.cages_of(collages.collage_root(scene)).objects if o.name.startswith(first.name)]
    assert all(collages.deform_modifier(p).is_bound for p in parts[1:])
    for f in range(4):
        np.testing.assert_allclose(played(first, scene, 1 + f), collage.parts[0].positions[f], atol=1e-4)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        bake.bind(first)
    assert caught == [] and collages.deform_modifier(first) is None and len(first.data.shape_keys.key_blocks) == 4


def test_the_precision_a_cage_needs_resolves_its_thickness():
    """A grid of 2^precision cells across a cage has cells half its thickness: 3 for a ball (thickness a third of
    its width), 7 for a slab a fortieth as thick as it is wide."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    precisions = []
    for mesh in (trimesh.creation.icosphere(subdivisions=3), trimesh.creation.box((4.0, 4.0, 0.1))):
        anim = animcollage.MeshAnimation(mesh.faces, np.stack([mesh.vertices] * 2))
        precisions.append(bake.resolving_precision(scene_io.animation_to_object(anim, bpy.context.scene.collection,
                                                                                "cage")))
    assert precisions == [3, 7]


def test_a_bind_that_leaves_the_part_still_is_a_failed_bind():
    """MeshDeform says it bound a ball beside its cage, but the ball stays still however the cage moves: that is
    a failed bind. The same ball inside the cage binds and follows."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    collection = bpy.context.scene.collection
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    cage = scene_io.mesh_object(sphere.vertices, sphere.faces, collection, "Cage")
    for where, follows in ((0.0, True), (3.0, False)):
        ball = scene_io.mesh_object(0.3 * sphere.vertices + [where, 0, 0], sphere.faces, collection, f"Ball {where}")
        modifier = ball.modifiers.new("MeshDeform", 'MESH_DEFORM')
        modifier.object, modifier.precision = cage, 3
        assert bake._bind_modifier(ball, modifier) is follows
        assert modifier.is_bound  # what Blender says either way


def test_a_viewport_mesh_still_a_precision_lower_binds_at_its_parts(toy_collage, monkeypatch):
    """A viewport mesh (the banana, over the vertex budget) that its lower precision leaves still binds at its
    part's precision, without a warning; its part keeps its own."""
    collage, shapes = toy_collage
    real = bake._follow
    monkeypatch.setattr(bake, "_follow", lambda target, modifier: modifier.precision > 3 and real(target, modifier))
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", InputWarning)
        bake.bake_collage(scene, collage, shapes, precision=4, viewport_vertices=200)
    assert [w for w in caught if issubclass(w.category, InputWarning)] == []
    lights = [collages.viewport_mesh(p) for p in collages.collage_root(scene).objects]
    assert any(lights)
    for part, light in zip(collages.collage_root(scene).objects, lights):
        assert collages.deform_modifier(part).is_bound and collages.deform_modifier(part).precision == 4
        if light is not None:
            assert collages.deform_modifier(light).is_bound and collages.deform_modifier(light).precision == 4


def sheet_part(sliver: bool):
    """A shape pressed onto a bending sheet, its cell with (``sliver``) or without a zero-area triangle under the
    shape (Surface Deform looks at the triangles near what it binds): triangle (a, b, c) split at the midpoint m of
    its side ab, and the sliver (b, m, a) closing the split against the triangle across ab. (part, shape)."""
    from bl_ext.dev.animcollage.animcollage.cells.cell import Cell
    from bl_ext.dev.animcollage.animcollage.animate.collage import animate_part
    from bl_ext.dev.animcollage.animcollage.fit.stage import Fit
    from bl_ext.dev.animcollage.animcollage.fit.register import fit_shape
    from bl_ext.dev.animcollage.animcollage.fit.conform import place
    from bl_ext.dev.animcollage.animcollage.library.catalogue import builtin_shapes
    from bl_ext.dev.animcollage.animcollage.library.model import select_shapes

    sheet = trimesh.creation.box(extents=[2.0, 0.02, 0.5]).subdivide_to_size(0.1)
    x, y, z = sheet.vertices.T
    frames = np.stack([sheet.vertices] + [np.stack([(r - y) * np.sin(x / r), r - (r - y) * np.cos(x / r), z], axis=1)
                                          for r in (5.0, 2.5, 1.7)])
    faces = sheet.faces
    if sliver:
        t = int(np.argmin(np.linalg.norm(frames[1][faces].mean(axis=1) - frames[1].mean(axis=0), axis=1)))
        a, b, c = faces[t]
        frames = np.concatenate([frames, (frames[:, [a]] + frames[:, [b]]) / 2], axis=1)
        m = len(x)
        faces = np.vstack([np.delete(faces, t, axis=0), [[a, m, c], [m, b, c], [b, m, a]]])
    cell = Cell(0, faces.astype(np.int32), frames.astype(np.float32), np.arange(frames.shape[1], dtype=np.int32),
                "surface")
    apple = select_shapes(builtin_shapes(), "apple")[0]
    fit = Fit(0, apple.name, 1, fit_shape(apple.vertices, apple.faces, frames[1], sheet.faces), 0.0, 0.0)
    part = animate_part(cell, place(apple, fit, cell), apple.faces, 1, 0.05, shape=apple.name)
    assert part.binding == "surface"
    return part, apple


def test_surface_deform_on_a_cell_with_a_degenerate_triangle_binds_without_it(monkeypatch):
    """Surface Deform refuses a cell with a zero-area triangle (Blender: "concave polygons"): the part binds to
    the cell without it, with one warning, and rides the sheet as the core's part does."""
    part, apple = sheet_part(sliver=True)
    scene, (obj,), said = bake_with_failures(Collage([part], np.zeros(1, np.int32)), {apple.name: apple}, 0,
                                             monkeypatch)
    assert len(said) == 1 and "without its degenerate triangles" in said[0], said
    deform = collages.deform_modifier(obj)
    assert deform.type == 'SURFACE_DEFORM' and deform.is_bound
    assert len(deform.target.data.polygons) == len(part.cage_faces) - 1
    for f in range(4):
        np.testing.assert_allclose(played(obj, scene, 1 + f), part.positions[f], atol=0.004)


def test_surface_deform_that_fails_on_a_sound_cell_binds_to_a_remeshed_copy(monkeypatch):
    """A sound cell whose bind fails anyway: the part binds to a remeshed copy of the cell (a voxel of 1/64 of its
    length out) and still rides it, within two such voxels of the core's part."""
    part, apple = sheet_part(sliver=False)
    scene, (obj,), said = bake_with_failures(Collage([part], np.zeros(1, np.int32)), {apple.name: apple}, 1,
                                             monkeypatch)
    assert len(said) == 1 and "remeshed copy" in said[0], said
    deform = collages.deform_modifier(obj)
    assert deform.is_bound and len(deform.target.data.vertices) != part.cage_positions.shape[1]
    for f in range(4):
        np.testing.assert_allclose(played(obj, scene, 1 + f), part.positions[f], atol=2 * 2.0 / 64)
