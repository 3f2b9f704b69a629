"""The artist's operators: the stages, run all, and the per-part edits (swap, lock, rebind), plus shape toggles.

Stage operators are :class:`.jobs.JobOperator` s over :mod:`.stages`: progress, Esc to cancel,
the scene put back on failure or cancel, one undo step. A part is picked by selecting its
object in the viewport (parts carry :data:`names.CELL` and :data:`names.SHAPE`). Every
operator's button is greyed out, its tooltip saying why, until what it needs is there (:mod:`.needs`).
"""

import random

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import collages, names, render, shapes, stages
from .. import animcollage
from .jobs import JobOperator
from .needs import Needs


class _Stage(Needs, JobOperator):
    """An operator running the job generator of :mod:`.stages` named ``stage`` (its subclass says which)."""

    needs = ("idle", "object_mode", "source")
    stage = ""

    def make_job(self, context, backup):
        return stages.Job(context, backup)

    def run(self, job):
        return (yield from getattr(stages, self.stage)(job))


class _Preview(_Stage):
    """A stage that shows a preview coloured by patch: solid-mode 3D views are switched to attribute colours
    when it starts, so that the patches are visible."""

    def invoke(self, context, event):
        space = context.space_data
        if space is not None and space.type == 'VIEW_3D' and space.shading.type == 'SOLID':
            space.shading.color_type = 'ATTRIBUTE'
        return super().invoke(context, event)


class ANIMCOLLAGE_OT_segment(_Preview, bpy.types.Operator):
    """Cut the source animation into near-rigid patches and show them on a preview copy"""

    bl_idname = "animcollage.segment"
    bl_label = "Segment"
    stage = "segment"

    live: BoolProperty(name="Live", options={'HIDDEN', 'SKIP_SAVE'},
                       description="Take the animations from the cache of the last Segment (a new k on the slider)")

    def make_job(self, context, backup):
        return stages.Job(context, backup, live=self.live)


class ANIMCOLLAGE_OT_cells_preview(_Preview, bpy.types.Operator):
    """Show the closed animation cells of the current frame as one preview object"""

    bl_idname = "animcollage.cells_preview"
    bl_label = "Cells"
    needs = (*_Stage.needs, "segmentation")
    stage = "cells_preview"


class ANIMCOLLAGE_OT_match(_Stage, bpy.types.Operator):
    """Match and fit an included library shape into every unlocked cell"""

    bl_idname = "animcollage.match"
    bl_label = "Match"
    needs = (*_Stage.needs, "segmentation")
    stage = "match"


class ANIMCOLLAGE_OT_bake(_Stage, bpy.types.Operator):
    """Animate the matched shapes and bake the collage with MeshDeform (Surface Deform on sheets), replacing the last"""

    bl_idname = "animcollage.bake"
    bl_label = "Bake"
    needs = (*_Stage.needs, "segmentation", "match")
    stage = "bake"


class ANIMCOLLAGE_OT_run_all(_Stage, bpy.types.Operator):
    """Segment, show the cells, match and bake in one go"""

    bl_idname = "animcollage.run_all"
    bl_label = "Run All"
    stage = "run_all"


def _picked(context, cell):
    """Cell labels to act on: ``cell`` if >= 0, else those of the selected (and active) part objects."""
    if cell >= 0:
        return [cell]
    cells = sorted({o[names.CELL] for o in stages.picked_parts(context)})
    if not cells:
        raise animcollage.InputError("no part picked: select a part of the collage in the viewport")
    return cells


class ANIMCOLLAGE_OT_swap_shape(_Stage, bpy.types.Operator):
    """Give the picked part another library shape, refit it into its cell and rebake it"""

    bl_idname = "animcollage.swap_shape"
    bl_label = "Swap Shape"
    needs = (*_Stage.needs, "segmentation", "match")

    shape: StringProperty(name="Shape", description="Library shape name; empty: the shape picker's choice")
    cell: IntProperty(name="Cell", default=-1, min=-1, description="Cell label; -1: the active part's")
    rebake: EnumProperty(name="Rebake", default='PART',
                         items=[('PART', "Part", "Rebake only this part"), ('ALL', "All", "Rebake the whole collage")])

    def run(self, job):
        cell = self.cell
        if cell < 0:
            active = bpy.context.active_object
            if active is None or names.CELL not in active:
                raise animcollage.InputError("no part picked: make a part of the collage the active object")
            cell = active[names.CELL]
        shape = self.shape or job.settings.picked_shape
        if not shape:
            raise animcollage.InputError("no shape chosen: pick one in the shape picker")
        return (yield from stages.swap(job, cell, shape, self.rebake == 'ALL'))


class ANIMCOLLAGE_OT_rebind(_Stage, bpy.types.Operator):
    """Keep where you moved, turned or scaled the selected parts: store it and rebind them to their cages there"""

    bl_idname = "animcollage.rebind"
    bl_label = "Rebind"
    needs = ("idle", "object_mode", "match", "part")

    def run(self, job):
        cells = _picked(bpy.context, -1)
        return (yield from stages.rebind(job, stages.part_objects(job.scene, set(cells))))


class _Setting(Needs, bpy.types.Operator):
    """An operator that changes a setting of the scene's collage at once (one undo step)."""

    bl_options = {'REGISTER', 'UNDO'}
    needs = ("idle",)


class ANIMCOLLAGE_OT_lock_cell(_Setting):
    """Lock the picked parts' cells against re-matching (or unlock them)"""

    bl_idname = "animcollage.lock_cell"
    bl_label = "Lock Cell"
    needs = ("idle", "match")

    cell: IntProperty(name="Cell", default=-1, min=-1, description="Cell label; -1: the selected parts'")
    action: EnumProperty(name="Action", default='TOGGLE',
                         items=[('TOGGLE', "Toggle", ""), ('LOCK', "Lock", ""), ('UNLOCK', "Unlock", "")])

    def execute(self, context):
        settings = context.scene.animcollage
        try:
            cells = _picked(context, self.cell)
            known = stages.entries(settings)
            missing = [c for c in cells if c not in known]
            if missing:
                raise animcollage.InputError(f"cells {', '.join(map(str, missing))} have no shape yet: run Match first")
        except animcollage.InputError as e:
            self.report({'ERROR'}, f"{self.bl_label}: {e}")
            return {'CANCELLED'}
        for c in cells:
            known[c].locked = not known[c].locked if self.action == 'TOGGLE' else self.action == 'LOCK'
        states = ", ".join(f"{c} {'locked' if known[c].locked else 'unlocked'}" for c in cells)
        self.report({'INFO'}, f"{self.bl_label}: cell {states}")
        return {'FINISHED'}


class ANIMCOLLAGE_OT_frame_subject(Needs, bpy.types.Operator):
    """Make the collage's camera frame the baked collage on every frame (and the scene's camera), following it
    if it travels; your own cameras stay in the scene"""

    bl_idname = "animcollage.frame_subject"
    bl_label = "Frame Subject"
    bl_options = {'REGISTER', 'UNDO'}
    needs = ("idle", "collage")

    def execute(self, context):
        try:
            scene = context.scene
            camera = render.frame_subject(scene, collages.collage_points(scene, scene.animcollage.source), remake=True)
        except animcollage.InputError as e:
            self.report({'ERROR'}, f"{self.bl_label}: {e}")
            return {'CANCELLED'}
        how = "follows the collage" if camera.animation_data else "frames the collage"
        self.report({'INFO'}, f"{self.bl_label}: {camera.name} {how}")
        return {'FINISHED'}


class ANIMCOLLAGE_OT_apply_collage(_Stage, bpy.types.Operator):
    """Copy the collage's parts as plain meshes (no cages, no modifiers) into a collection of their own, at the
    current frame or playing by shape keys, and hide the live collage"""

    bl_idname = "animcollage.apply_collage"
    bl_label = "Apply Collage"
    needs = ("idle", "object_mode", "collage")

    mode: EnumProperty(name="Mode", default='FRAME',
                       items=[('FRAME', "Current Frame", "The parts as they are at the current frame"),
                              ('SHAPE_KEYS', "Shape Keys", "The parts playing over the scene's frames, one shape "
                                                           "key per frame")])

    def run(self, job):
        return (yield from stages.apply_collage(job, self.mode == 'SHAPE_KEYS'))


SEEDS = 10000
"""Shuffle Seed picks one of 0 … SEEDS - 1."""


class ANIMCOLLAGE_OT_shuffle_seed(_Setting):
    """Pick another random seed: Segment and Match then draw other samples (run them again to see its collage)"""

    bl_idname = "animcollage.shuffle_seed"
    bl_label = "Shuffle Seed"

    def execute(self, context):
        settings = context.scene.animcollage
        settings.seed = (settings.seed + random.randrange(1, SEEDS)) % SEEDS
        self.report({'INFO'}, f"{self.bl_label}: seed {settings.seed}")
        return {'FINISHED'}


class ANIMCOLLAGE_OT_use_style(_Setting):
    """Include just the shapes of this named style"""

    bl_idname = "animcollage.use_style"
    bl_label = "Use Style"

    style: StringProperty(name="Style", description="A named style: " + ", ".join(animcollage.library.model.STYLES))

    def execute(self, context):
        settings = context.scene.animcollage
        if self.style not in animcollage.library.model.STYLES:
            self.report({'ERROR'}, f"{self.bl_label}: no style named {self.style!r}")
            return {'CANCELLED'}
        library = shapes.library(settings)[0]
        chosen = set(shapes.style_names(library, self.style))
        shapes.set_included(settings, chosen, True)
        shapes.set_included(settings, [s.name for s in library if s.name not in chosen], False)
        self.report({'INFO'}, f"{self.bl_label}: {self.style}, {len(chosen)} shapes")
        return {'FINISHED'}


class ANIMCOLLAGE_OT_toggle_shape(_Setting):
    """Include this shape in matching, or leave it out"""

    bl_idname = "animcollage.toggle_shape"
    bl_label = "Include Shape"

    name: StringProperty(name="Shape")

    def execute(self, context):
        settings = context.scene.animcollage
        shapes.set_included(settings, [self.name], not shapes.is_included(settings, self.name))
        return {'FINISHED'}


class ANIMCOLLAGE_OT_toggle_tag(_Setting):
    """Include every shape with this tag, or leave them all out"""

    bl_idname = "animcollage.toggle_tag"
    bl_label = "Include Tag"

    tag: StringProperty(name="Tag")

    def execute(self, context):
        settings = context.scene.animcollage
        tagged = [s.name for s in shapes.library(settings)[0] if self.tag in s.tags]
        if not tagged:
            self.report({'ERROR'}, f"{self.bl_label}: no shape has the tag {self.tag!r}")
            return {'CANCELLED'}
        on = all(shapes.is_included(settings, n) for n in tagged)
        shapes.set_included(settings, tagged, not on)
        return {'FINISHED'}


classes = (ANIMCOLLAGE_OT_segment, ANIMCOLLAGE_OT_cells_preview, ANIMCOLLAGE_OT_match, ANIMCOLLAGE_OT_bake,
           ANIMCOLLAGE_OT_run_all, ANIMCOLLAGE_OT_swap_shape, ANIMCOLLAGE_OT_rebind, ANIMCOLLAGE_OT_lock_cell,
           ANIMCOLLAGE_OT_frame_subject, ANIMCOLLAGE_OT_apply_collage, ANIMCOLLAGE_OT_shuffle_seed,
           ANIMCOLLAGE_OT_use_style, ANIMCOLLAGE_OT_toggle_shape, ANIMCOLLAGE_OT_toggle_tag)
