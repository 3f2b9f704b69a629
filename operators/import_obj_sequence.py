"""File > Import > OBJ Sequence as Shape Keys: a folder of OBJ frames becomes one animated object.

Like Blender's own OBJ importer, the files' axes are turned to Blender's (Forward and Up, by
default -Z forward and Y up, as OBJ files usually are) through the object's transform; the
object becomes the Collage panel's Source.
"""

from pathlib import Path

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ImportHelper, axis_conversion, orientation_helper

from .. import animcollage
from .needs import Needs
from .scene_io import animation_to_object


@orientation_helper(axis_forward='-Z', axis_up='Y')
class ANIMCOLLAGE_OT_import_obj_sequence(Needs, bpy.types.Operator, ImportHelper):
    """Import a folder of OBJ files, one per frame (natural order), as one object with a shape key per frame, and
    make it the Collage panel's Source"""

    bl_idname = "animcollage.import_obj_sequence"
    bl_label = "Import OBJ Sequence"
    bl_options = {'REGISTER', 'UNDO'}
    needs = ("idle", "object_mode")

    directory: StringProperty(name="Folder", subtype='DIR_PATH', description="Folder of OBJ frames")
    filter_glob: StringProperty(default="*.obj", options={'HIDDEN'})
    filter_folder: BoolProperty(default=True, options={'HIDDEN'})
    set_frame_range: BoolProperty(
        name="Set Frame Range", default=True,
        description="Make the scene's frame range 1..N, the frames of the sequence",
    )

    def execute(self, context):
        path = Path(bpy.path.abspath(self.directory or self.filepath))
        folder = path if path.is_dir() or not path.suffix else path.parent
        if not folder.is_dir():
            self.report({'ERROR'}, f"{folder}: no such folder")
            return {'CANCELLED'}
        scene, wm = context.scene, context.window_manager
        wm.progress_begin(0.0, 1.0)
        try:
            anim = animcollage.io.read_obj_sequence(folder, fps=scene.render.fps / scene.render.fps_base,
                                                    progress=wm.progress_update)
        except (animcollage.InputError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        finally:
            wm.progress_end()
        obj = animation_to_object(anim, context.collection, anim.name)
        obj.matrix_world = axis_conversion(from_forward=self.axis_forward, from_up=self.axis_up).to_4x4()
        if self.set_frame_range:
            scene.frame_start, scene.frame_end = 1, anim.n_frames
        for other in context.selected_objects:
            other.select_set(False)
        obj.select_set(True)
        context.view_layer.objects.active = obj
        scene.animcollage.source = obj
        self.report({'INFO'}, f"{obj.name}: {anim.n_frames} frames, {anim.n_vertices} vertices, "
                              f"{anim.n_faces} triangles; the Collage panel's Source")
        return {'FINISHED'}


def menu_func_import(self, context):
    self.layout.operator(ANIMCOLLAGE_OT_import_obj_sequence.bl_idname, text="OBJ Sequence as Shape Keys (.obj)")
