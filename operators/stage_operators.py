"""The artist's operators: the stages, run all, and the per-part edits (swap, lock, rebind), plus shape toggles.

Stage operators are :class:`.jobs.JobOperator` s over :mod:`.stages`: progress, Esc to cancel,
the scene put back on failure or cancel, one undo step. A part is picked by selecting its
object in the viewport (parts carry ``animcollage_cell`` and ``animcollage_shape``).
"""

import bpy
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from . import bake, render, shapes, stages
from .. import animcollage
from .jobs import JobOperator


def _show_face_colours(context):
    """Solid-mode 3D views show attribute colours, so the previews' patches are visible."""
    space = context.space_data
    if space is not None and space.type == 'VIEW_3D' and space.shading.type == 'SOLID':
        space.shading.color_type = 'ATTRIBUTE'


class _Stage(JobOperator):
    def make_job(self, context, backup):
        return stages.Job(context, backup)


class ANIMCOLLAGE_OT_segment(_Stage, bpy.types.Operator):
    """Cut the source animation into near-rigid patches and show them on a preview copy"""

    bl_idname = "animcollage.segment"
    bl_label = "Segment"

    live: BoolProperty(name="Live", options={'HIDDEN', 'SKIP_SAVE'},
                       description="Take the animations from the cache of the last Segment (a new k on the slider)")

    def make_job(self, context, backup):
        return stages.Job(context, backup, live=self.live)

    def invoke(self, context, event):
        _show_face_colours(context)
        return super().invoke(context, event)

    def run(self, job):
        return (yield from stages.segment(job))


class ANIMCOLLAGE_OT_cells_preview(_Stage, bpy.types.Operator):
    """Show the closed animation cells of the current frame as one preview object"""

    bl_idname = "animcollage.cells_preview"
    bl_label = "Cells"

    def invoke(self, context, event):
        _show_face_colours(context)
        return super().invoke(context, event)

    def run(self, job):
        return (yield from stages.cells_preview(job))


class ANIMCOLLAGE_OT_match(_Stage, bpy.types.Operator):
    """Match and fit an included library shape into every unlocked cell"""

    bl_idname = "animcollage.match"
    bl_label = "Match"

    def run(self, job):
        return (yield from stages.match(job))


class ANIMCOLLAGE_OT_bake(_Stage, bpy.types.Operator):
    """Animate the matched shapes and bake the collage with MeshDeform (Surface Deform on sheets), replacing the last"""

    bl_idname = "animcollage.bake"
    bl_label = "Bake"

    def run(self, job):
        return (yield from stages.bake(job))


class ANIMCOLLAGE_OT_run_all(_Stage, bpy.types.Operator):
    """Segment, show the cells, match and bake in one go"""

    bl_idname = "animcollage.run_all"
    bl_label = "Run All"

    def run(self, job):
        return (yield from stages.run_all(job))


def _picked(context, cell):
    """Cell labels to act on: ``cell`` if >= 0, else those of the selected (and active) part objects."""
    if cell >= 0:
        return [cell]
    objects = list(context.selected_objects or ())
    if context.active_object is not None and context.active_object not in objects:
        objects.append(context.active_object)
    cells = sorted({o["animcollage_cell"] for o in objects if "animcollage_cell" in o})
    if not cells:
        raise animcollage.InputError("no part picked: select a part of the collage in the viewport")
    return cells


class ANIMCOLLAGE_OT_swap_shape(_Stage, bpy.types.Operator):
    """Give the picked part another library shape, refit it into its cell and rebake it"""

    bl_idname = "animcollage.swap_shape"
    bl_label = "Swap Shape"

    shape: StringProperty(name="Shape", description="Library shape name; empty: the shape picker's choice")
    cell: IntProperty(name="Cell", default=-1, min=-1, description="Cell label; -1: the active part's")
    rebake: EnumProperty(name="Rebake", default='PART',
                         items=[('PART', "Part", "Rebake only this part"), ('ALL', "All", "Rebake the whole collage")])

    def run(self, job):
        cell = self.cell
        if cell < 0:
            active = bpy.context.active_object
            if active is None or "animcollage_cell" not in active:
                raise animcollage.InputError("no part picked: make a part of the collage the active object")
            cell = active["animcollage_cell"]
        shape = self.shape or job.settings.picked_shape
        if not shape:
            raise animcollage.InputError("no shape chosen: pick one in the shape picker")
        return (yield from stages.swap(job, cell, shape, self.rebake == 'ALL'))


class ANIMCOLLAGE_OT_rebind(_Stage, bpy.types.Operator):
    """Keep where you moved, turned or scaled the selected parts: store it and rebind them to their cages there"""

    bl_idname = "animcollage.rebind"
    bl_label = "Rebind"

    def run(self, job):
        cells = _picked(bpy.context, -1)
        return (yield from stages.rebind(job, stages.part_objects(set(cells))))


class ANIMCOLLAGE_OT_lock_cell(bpy.types.Operator):
    """Lock the picked parts' cells against re-matching (or unlock them)"""

    bl_idname = "animcollage.lock_cell"
    bl_label = "Lock Cell"
    bl_options = {'REGISTER', 'UNDO'}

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


class ANIMCOLLAGE_OT_frame_subject(bpy.types.Operator):
    """Make the collage's camera frame the baked collage on every frame (and the scene's camera), following it
    if it travels; your own cameras stay in the scene"""

    bl_idname = "animcollage.frame_subject"
    bl_label = "Frame Subject"
    bl_options = {'REGISTER', 'UNDO'}

    def execute(self, context):
        try:
            camera = render.frame_subject(context.scene, bake.collage_points(context.scene), remake=True)
        except animcollage.InputError as e:
            self.report({'ERROR'}, f"{self.bl_label}: {e}")
            return {'CANCELLED'}
        how = "follows the collage" if camera.animation_data else "frames the collage"
        self.report({'INFO'}, f"{self.bl_label}: {camera.name} {how}")
        return {'FINISHED'}


class ANIMCOLLAGE_OT_toggle_shape(bpy.types.Operator):
    """Include this shape in matching, or leave it out"""

    bl_idname = "animcollage.toggle_shape"
    bl_label = "Include Shape"
    bl_options = {'REGISTER', 'UNDO'}

    name: StringProperty(name="Shape")

    def execute(self, context):
        settings = context.scene.animcollage
        shapes.set_included(settings, [self.name], not shapes.is_included(settings, self.name))
        return {'FINISHED'}


class ANIMCOLLAGE_OT_toggle_tag(bpy.types.Operator):
    """Include every shape with this tag, or leave them all out"""

    bl_idname = "animcollage.toggle_tag"
    bl_label = "Include Tag"
    bl_options = {'REGISTER', 'UNDO'}

    tag: StringProperty(name="Tag")

    def execute(self, context):
        settings = context.scene.animcollage
        names = [s.name for s in shapes.library(settings)[0] if self.tag in s.tags]
        if not names:
            self.report({'ERROR'}, f"{self.bl_label}: no shape has the tag {self.tag!r}")
            return {'CANCELLED'}
        on = all(shapes.is_included(settings, n) for n in names)
        shapes.set_included(settings, names, not on)
        return {'FINISHED'}


classes = (ANIMCOLLAGE_OT_segment, ANIMCOLLAGE_OT_cells_preview, ANIMCOLLAGE_OT_match, ANIMCOLLAGE_OT_bake,
           ANIMCOLLAGE_OT_run_all, ANIMCOLLAGE_OT_swap_shape, ANIMCOLLAGE_OT_rebind, ANIMCOLLAGE_OT_lock_cell,
           ANIMCOLLAGE_OT_frame_subject, ANIMCOLLAGE_OT_toggle_shape, ANIMCOLLAGE_OT_toggle_tag)
