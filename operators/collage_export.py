"""Alembic and USD export of a baked collage: its parts, deformed on every frame, through Blender's own exporters.

File > Export > Animation Collage (Alembic / USD), and ``bake … --alembic OUT.abc --usd OUT.usdc``.
The exporters evaluate each part (its MeshDeform on the shape-keyed cage) on every frame of the
scene's range and write the meshes as they deform, so other tools need neither the cages nor
the add-on. A part's topology never changes (its render mesh is the whole shape, never its viewport
mesh), so both formats keep its faces, UVs and materials once and its positions per frame; no normals
are written (they would be a face-corner normal per corner and frame, six times the positions): each
part is split along its sharp edges while it is exported (:func:`split_sharp_edges`), so that smooth
shading of what is written, which importers and renderers give a mesh without normals, is Blender's
shading of the part.
"""

import contextlib
from pathlib import Path

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from . import compat
from .. import animcollage
from .collages import collage_parts
from .needs import Needs

USD_SUFFIXES = (".usd", ".usdc", ".usda")
EDGE_SPLIT = "Export Edge Split"
"""The Edge Split modifier a part has while it is exported (:func:`split_sharp_edges`)."""


@contextlib.contextmanager
def split_sharp_edges(parts):
    """Meanwhile each of ``parts`` is split along its sharp edges in renders (an Edge Split modifier at the end of its
    stack, renders only): its normals are then those of its points, smooth, as an importer shades a mesh without
    normals. The vertex count changes only with the sharp edges, which do not change from frame to frame."""
    added = []
    try:
        for obj in parts:
            modifier = obj.modifiers.new(EDGE_SPLIT, 'EDGE_SPLIT')
            modifier.use_edge_angle, modifier.use_edge_sharp, modifier.show_viewport = False, True, False
            added.append((obj, modifier))
        yield
    finally:
        for obj, modifier in added:
            obj.modifiers.remove(modifier)


def export_collage(scene, path, source=None):
    """Write the parts of the collage of ``source`` (:func:`collages.collage_root`) as Alembic (``.abc``) or USD
    (``.usd``, ``.usdc``, ``.usda``), atomically.

    Every part is written with its mesh as evaluated (render settings) on each frame of the
    scene's range, split along its sharp edges and without normals (:func:`split_sharp_edges`), in
    world space and scene units, with its UVs and materials (USD: images written beside the file, in
    ``textures/``). Only the parts are selected during the export; the selection is restored after it.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix != ".abc" and suffix not in USD_SUFFIXES:
        raise animcollage.InputError(f"{path}: the collage exports to .abc (Alembic) or {', '.join(USD_SUFFIXES)} (USD)")
    parts = collage_parts(scene, source)
    layer = bpy.context.view_layer
    selected, active = [o for o in layer.objects if o.select_get()], layer.objects.active
    try:
        for obj in layer.objects:
            obj.select_set(obj in parts)
        layer.objects.active = parts[0]
        with animcollage.io.atomic_output(path) as tmp, split_sharp_edges(parts):
            if suffix == ".abc":
                done = bpy.ops.wm.alembic_export(filepath=str(tmp), selected=True, start=scene.frame_start,
                                                 end=scene.frame_end, evaluation_mode='RENDER', normals=False,
                                                 as_background_job=False)
            else:
                done = bpy.ops.wm.usd_export(filepath=str(tmp), selected_objects_only=True, export_animation=True,
                                             evaluation_mode='RENDER', convert_world_material=False,
                                             export_normals=False, **compat.usd_texture_export())
            if done != {'FINISHED'}:
                raise animcollage.InputError(f"{path}: Blender's exporter did not finish ({', '.join(done)})")
    finally:
        for obj in layer.objects:
            obj.select_set(obj in selected)
        layer.objects.active = active
    return path


class _ExportCollage(Needs, ExportHelper):
    needs = ("idle", "collage")

    def execute(self, context):
        try:
            path = export_collage(context.scene, bpy.path.abspath(self.filepath), context.scene.animcollage.source)
        except (animcollage.InputError, OSError, RuntimeError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        scene = context.scene
        self.report({'INFO'}, f"{path}: the collage, frames {scene.frame_start}..{scene.frame_end}")
        return {'FINISHED'}


class ANIMCOLLAGE_OT_export_alembic(bpy.types.Operator, _ExportCollage):
    """Export the baked collage's parts, deformed on every frame, as Alembic"""

    bl_idname = "animcollage.export_alembic"
    bl_label = "Export Collage to Alembic"

    filename_ext = ".abc"
    filter_glob: StringProperty(default="*.abc", options={'HIDDEN'})


class ANIMCOLLAGE_OT_export_usd(bpy.types.Operator, _ExportCollage):
    """Export the baked collage's parts, deformed on every frame, as USD"""

    bl_idname = "animcollage.export_usd"
    bl_label = "Export Collage to USD"

    filename_ext = ".usdc"
    filter_glob: StringProperty(default=";".join(f"*{suffix}" for suffix in USD_SUFFIXES), options={'HIDDEN'})


classes = (ANIMCOLLAGE_OT_export_alembic, ANIMCOLLAGE_OT_export_usd)


def menu_func_export(self, context):
    self.layout.operator(ANIMCOLLAGE_OT_export_alembic.bl_idname, text="Animation Collage (Alembic .abc)")
    self.layout.operator(ANIMCOLLAGE_OT_export_usd.bl_idname, text="Animation Collage (USD .usdc)")
