"""The extension's user interface: the "Collage" tab of the 3D View sidebar (N panel).

Panels only lay out operators (from ``operators``) and the scene's ``animcollage`` settings;
they hold no logic. A button that cannot run yet is greyed out, its tooltip saying why
(``operators.needs``). The main panel: the source, the settings, the stages, then the Render,
Export and Apply rows. Sub-panels: Shapes (named styles and the library picker with include
toggles), Cells (the per-cell list) and Part (swap, lock and rebind the picked part).
"""

import bpy

from .. import animcollage
from ..operators import names, preferences, render, shapes, stages, thumbnails


class _Collage:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Collage"


class ANIMCOLLAGE_PT_main(_Collage, bpy.types.Panel):
    bl_label = "Animation Collage"
    bl_idname = "ANIMCOLLAGE_PT_main"

    def draw(self, context):
        layout = self.layout
        s = context.scene.animcollage
        layout.operator("animcollage.import_obj_sequence", icon='IMPORT')
        row = layout.row(align=True)
        row.prop(s, "source")
        if s.source is not None:  # Bake switches the source off in renders
            row.prop(s.source, "hide_render", text="Show Source", invert_checkbox=True, toggle=True)
        layout.prop(s, "segmentation_source")

        col = layout.column(align=True)
        row = col.row(align=True)
        sub = row.row(align=True)
        sub.enabled = not s.auto_k
        sub.prop(s, "k", slider=True)
        row.prop(s, "auto_k", toggle=True)
        if s.eigengap_k:
            col.label(text=f"Eigengap's choice: {s.eigengap_k} patches", icon='INFO')
        col = layout.column(align=True)
        col.prop(s, "samples")
        row = col.row(align=True)
        row.prop(s, "seed")
        row.operator("animcollage.shuffle_seed", text="", icon='FILE_REFRESH')
        col.prop(s, "representatives")
        col = layout.column(align=True)
        row = col.row(align=True)
        sub = row.row(align=True)
        sub.enabled = not s.auto_offset
        sub.prop(s, "offset")
        row.prop(s, "auto_offset", toggle=True)
        col.prop(s, "conform", slider=True)
        col.prop(s, "precision")
        if not s.precision:
            col.label(text=f"Precision: default {preferences.get().precision}")
        col.prop(s, "viewport_vertices")

        states = stages.stage_states(s)
        col = layout.column(align=True)
        for stage, op in (("segment", "segment"), ("cells", "cells_preview"), ("match", "match"), ("bake", "bake")):
            icon, text = states[stage]
            col.operator(f"animcollage.{op}", text=text, icon=icon)
        row = layout.row()
        row.scale_y = 1.4
        row.operator("animcollage.run_all", icon='PLAY')

        col = layout.column(align=True)
        row = col.row(align=True)
        row.label(text="Render", icon='SCENE')
        row.prop(context.scene.render, "engine", text="")
        samples = render.samples_setting(context.scene)
        if samples is not None:
            row.prop(*samples, text="Samples")
        row = col.row(align=True)
        row.operator("animcollage.frame_subject", icon='VIEW_CAMERA')
        row.operator("render.render", text="Image", icon='RENDER_STILL')
        row.operator("render.render", text="Animation", icon='RENDER_ANIMATION').animation = True
        row = layout.row(align=True)
        row.label(text="Export", icon='EXPORT')
        for op, text, icon in (("export_pov", "POV-Ray", 'RENDER_STILL'), ("export_alembic", "Alembic", 'FILE_CACHE'),
                               ("export_usd", "USD", 'FILE_3D')):
            row.operator(f"animcollage.{op}", text=text, icon=icon)
        row = layout.row(align=True)
        row.label(text="Apply", icon='CHECKMARK')
        for mode, text in (('FRAME', "Current Frame"), ('SHAPE_KEYS', "Shape Keys")):
            row.operator("animcollage.apply_collage", text=text).mode = mode


class ANIMCOLLAGE_PT_shapes(_Collage, bpy.types.Panel):
    bl_label = "Shapes"
    bl_parent_id = "ANIMCOLLAGE_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout = self.layout
        s = context.scene.animcollage
        library, problems = shapes.library(s)
        layout.prop(s, "user_collection")
        for problem in problems:
            layout.label(text=problem, icon='ERROR')
        styles = layout.row(align=True)
        included = {shape.name for shape in shapes.included(s, library)}
        for style in animcollage.library.model.STYLES:
            on = included == set(shapes.style_names(library, style))
            styles.operator("animcollage.use_style", text=style.title(), depress=on).style = style
        layout.label(text=f"{len(included)} of {len(library)} shapes included")
        tags = layout.grid_flow(columns=4, even_columns=True, align=True)
        for tag in shapes.tags(library):
            on = all(shapes.is_included(s, shape.name) for shape in library if tag in shape.tags)
            tags.operator("animcollage.toggle_tag", text=tag, depress=on).tag = tag
        grid = layout.grid_flow(columns=3, even_columns=True, even_rows=True)
        cache = preferences.cache_dir()
        for shape in library:
            cell = grid.column(align=True)
            cell.template_icon(icon_value=thumbnails.icon(shape, cache), scale=3.0)
            cell.operator("animcollage.toggle_shape", text=shape.name.replace("_", " "),
                          depress=shapes.is_included(s, shape.name)).name = shape.name


class ANIMCOLLAGE_UL_cells(bpy.types.UIList):
    """One row per cell entry: label, shape, lock."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=f"{item.cell:2d}  {item.shape}" + ("  (chosen)" if item.chosen else ""))
        baked = f"IoU {item.iou_mean:.2f} (least {item.iou_min:.2f})"
        row.label(text=baked if item.iou_mean else f"IoU {item.iou:.2f}")
        row.prop(item, "locked", text="", emboss=False, icon='LOCKED' if item.locked else 'UNLOCKED')


class ANIMCOLLAGE_PT_cells(_Collage, bpy.types.Panel):
    bl_label = "Cells"
    bl_parent_id = "ANIMCOLLAGE_PT_main"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        s = context.scene.animcollage
        self.layout.template_list("ANIMCOLLAGE_UL_cells", "", s, "cells", s, "active_cell", rows=6)


class ANIMCOLLAGE_PT_part(_Collage, bpy.types.Panel):
    bl_label = "Part"
    bl_parent_id = "ANIMCOLLAGE_PT_main"

    def draw(self, context):
        layout, s, obj = self.layout, context.scene.animcollage, context.active_object
        picked = obj is not None and names.CELL in obj
        entry = stages.entries(s).get(obj[names.CELL]) if picked else None
        if entry is None:
            layout.label(text="Select a part of the collage in the viewport", icon='RESTRICT_SELECT_OFF')
            return
        col = layout.column(align=True)
        col.label(text=f"Cell {entry.cell}: {entry.shape}" + (" (chosen by hand)" if entry.chosen else ""))
        col.label(text=f"Fitted at frame {entry.reference_frame + context.scene.frame_start}, IoU {entry.iou:.2f}")
        if entry.iou_mean:
            col.label(text=f"IoU over all frames: mean {entry.iou_mean:.2f}, least {entry.iou_min:.2f}")
        layout.template_icon_view(s, "picked_shape", show_labels=True, scale=5.0, scale_popup=4.0)
        row = layout.row(align=True)
        row.prop(s, "rebake", expand=True)
        op = row.operator("animcollage.swap_shape", icon='FILE_REFRESH')
        op.shape, op.rebake = s.picked_shape, s.rebake
        row = layout.row(align=True)
        row.operator("animcollage.lock_cell", text="Locked" if entry.locked else "Lock",
                     icon='LOCKED' if entry.locked else 'UNLOCKED', depress=entry.locked)
        row.operator("animcollage.rebind", icon='ORIENTATION_LOCAL')


classes = (ANIMCOLLAGE_PT_main, ANIMCOLLAGE_PT_shapes, ANIMCOLLAGE_UL_cells, ANIMCOLLAGE_PT_cells,
           ANIMCOLLAGE_PT_part)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
