"""The panel's loop after the first bake redoes only what changed (issue 30), on the demo creature.

A Bake with nothing changed keeps every part; a new Stiffness gives every part a new cage and binding
but keeps the shapes as matched and placed (their meshes too), as a bake from scratch would make
them; a shape left out is matched again only in the cells that had it, and Bake then remakes only
those parts. The source is read once while nothing about it changes, and the collage is not evaluated
while it is read.
"""

import bpy
import numpy as np
import pytest

from bl_ext.dev.animcollage import animcollage
from bl_ext.dev.animcollage.animcollage.data.creature import make_creature
from bl_ext.dev.animcollage.operators import bake, collages, names, reuse, scene_io, stages

K, SAMPLES, FRAMES = 8, 400, 12

pytestmark = pytest.mark.usefixtures("addon")


@pytest.fixture(scope="module")
def creature():
    return make_creature(n_frames=FRAMES).animation


def baked_scene(creature):
    """A new file with the creature as the source, after Run All."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    obj = scene_io.animation_to_object(creature, scene.collection, "creature")
    scene.frame_start, scene.frame_end = 1, FRAMES
    s = scene.animcollage
    s.auto_k, s.k, s.samples, s.source = False, K, SAMPLES, obj
    assert bpy.ops.animcollage.run_all() == {'FINISHED'}
    return scene


def parts(scene):
    """{cell: (part object, its mesh, its cage, its deform modifier's bound state, its viewport mesh's mesh)}."""
    out = {}
    for obj in stages.part_objects(scene):
        modifier = collages.deform_modifier(obj)
        out[obj[names.CELL]] = (obj, obj.data, collages.cage_of(modifier), modifier.is_bound,
                                collages.viewport_mesh(obj).data)
    return out


def cage_frames(scene):
    """{cell: (N, k, 3) the frames its cage plays, world space}."""
    out = {}
    for cell, (obj, _, cage, _, _) in parts(scene).items():
        matrix = np.array(cage.matrix_world)
        out[cell] = scene_io.played_frames(cage) @ matrix[:3, :3].T + matrix[:3, 3]
    return out


def fits(scene):
    return {e.cell: (e.shape, tuple(e.matrix), e.reference_frame) for e in scene.animcollage.cells}


def test_a_new_stiffness_recages_every_part_as_a_bake_from_scratch_and_keeps_the_shapes(creature, monkeypatch):
    scene = baked_scene(creature)
    s = scene.animcollage
    before, matched = parts(scene), fits(scene)
    assert bpy.ops.animcollage.bake() == {'FINISHED'}  # nothing changed: every part kept as it is
    assert parts(scene) == before
    monkeypatch.setattr(animcollage.pipeline.Pipeline, "fit", lambda self: pytest.fail("matched again"))
    monkeypatch.setattr(scene_io, "read_steps", lambda *a, **k: pytest.fail("the source read again"))
    diagonal = float(np.linalg.norm(np.ptp(creature.positions[0], axis=0)))
    s.auto_offset, s.offset = False, 0.04 * diagonal  # the default is 1.5 % of it
    assert bpy.ops.animcollage.bake() == {'FINISHED'}
    after = parts(scene)
    assert fits(scene) == matched and after.keys() == before.keys()
    precision = stages.core_settings(s).precision
    for cell, (obj, mesh, cage, bound, light) in after.items():
        assert bound and obj != before[cell][0] and cage != before[cell][2]
        assert mesh == before[cell][1] and light == before[cell][4]  # the placed shape's meshes, looks and all
        assert collages.deform_modifier(obj).precision == precision
        assert collages.deform_modifier(collages.viewport_mesh(obj)).precision == bake.viewport_precision(precision)
    recaged = cage_frames(scene)
    monkeypatch.undo()
    collages.remove_collage(scene, s.source)  # the same settings, from scratch
    assert bpy.ops.animcollage.bake() == {'FINISHED'}
    fresh = cage_frames(scene)
    size = np.ptp(creature.positions[0], axis=0).max()
    for cell in fresh:
        assert recaged[cell].shape == fresh[cell].shape
        assert np.abs(recaged[cell] - fresh[cell]).max() < 1e-5 * size


def binds(monkeypatch):
    """The names of the objects whose deform modifier is bound from now on (a list that fills)."""
    bound, original = [], bake._bind_modifier

    def recorded(target, modifier):
        bound.append(target.name)
        return original(target, modifier)

    monkeypatch.setattr(bake, "_bind_modifier", recorded)
    return bound


def test_a_shape_left_out_refits_and_rebakes_only_the_cells_that_had_it(creature, monkeypatch):
    scene = baked_scene(creature)
    s = scene.animcollage
    before, matched = parts(scene), fits(scene)
    shape = max({e.shape for e in s.cells}, key=lambda n: (sum(e.shape == n for e in s.cells), n))
    had = {cell for cell, (name, _, _) in matched.items() if name == shape}
    assert bpy.ops.animcollage.toggle_shape(name=shape) == {'FINISHED'}
    assert bpy.ops.animcollage.match() == {'FINISHED'}
    now = fits(scene)
    assert {cell for cell in now if now[cell] != matched[cell]} == had
    assert all(now[cell][0] != shape for cell in had)
    bound = binds(monkeypatch)
    assert bpy.ops.animcollage.bake() == {'FINISHED'}
    after = parts(scene)
    assert sorted(bound) == sorted(o.name for cell in had for o in (after[cell][0], collages.viewport_mesh(after[cell][0])))
    assert after.keys() == before.keys()
    for cell, (obj, mesh, cage, bound, _) in after.items():
        assert bound and obj[names.SHAPE] == now[cell][0]
        if cell in had:  # new objects, bound anew
            assert obj != before[cell][0] and cage != before[cell][2] and mesh != before[cell][1]
        else:  # the same objects, binding untouched
            assert (obj, mesh, cage) == before[cell][:3]
    assert stages.stage_states(s)["bake"][0] == stages.DONE
    assert bpy.ops.animcollage.toggle_shape(name=shape) == {'FINISHED'}  # back in: matched as at first
    assert bpy.ops.animcollage.match() == {'FINISHED'} and fits(scene) == matched


def test_the_source_is_read_and_cleaned_again_only_when_it_changed(creature, monkeypatch):
    scene = baked_scene(creature)
    s = scene.animcollage
    reads, cleans = [], []
    original, clean = scene_io.read_steps, animcollage.pipeline.clean

    def read_steps(scene_, obj, *args):
        reads.append(obj.name)
        return (yield from original(scene_, obj, *args))

    monkeypatch.setattr(scene_io, "read_steps", read_steps)
    monkeypatch.setattr(animcollage.pipeline, "clean", lambda anim, settings: cleans.append(anim) or clean(anim, settings))
    assert bpy.ops.animcollage.bake() == {'FINISHED'} and reads == [] and cleans == []
    s.source.location.x += 0.5  # an edit of the source: read and cleaned again
    bpy.context.view_layer.update()
    assert bpy.ops.animcollage.bake() == {'FINISHED'} and reads == [s.source.name] and len(cleans) == 1
    assert bpy.ops.animcollage.bake() == {'FINISHED'} and len(reads) == 1 and len(cleans) == 1
    s.source.data.shape_keys.key_blocks[1].data[0].co.z += 0.1  # frame 0's mesh, not the current frame's
    s.source.data.update()
    bpy.context.view_layer.update()
    assert bpy.ops.animcollage.bake() == {'FINISHED'} and len(reads) == 2
    reuse._reads.clear()
    scene.frame_set(3)
    reuse.remember_read(scene, s.source, animcollage.MeshAnimation(creature.faces, creature.positions * 2))
    assert bpy.ops.animcollage.bake() == {'FINISHED'} and len(reads) == 3  # a reading unlike its current frame
