"""The first thing an artist rigs, made as the artist makes it (bench/rigs.py), baked by Run All in the panel."""

import bpy

from bench import rigs
from bl_ext.dev.animcollage.operators import collages, names


def test_run_all_bakes_a_rigged_cylinder_with_every_part_bound(addon):
    """The issue's rig: a 32-vertex cylinder (radius 0.3, depth 3) subdivided with 12 cuts (its n-gon caps
    triangulate into slivers), 3 bones along it, Parent > With Automatic Weights, each bone keyed on 24 frames."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    arm, bones = rigs.cylinder()
    rigs.rig(arm, bones)
    s = bpy.context.scene.animcollage
    s.source, s.auto_k, s.k = arm, False, 3
    assert bpy.ops.animcollage.run_all() == {'FINISHED'}
    parts = [o for o in bpy.data.objects if names.CELL in o]
    assert len(parts) == 3
    for part in parts:
        deform = collages.deform_modifier(part)
        assert deform is not None and deform.is_bound, part.name
