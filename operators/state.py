"""The collage's state in the .blend, ``scene.animcollage``: settings, stage results, per-cell choices.

Stage results live where they survive save and reload: the patch labels as the int face
attribute of the segmentation preview object (:data:`names.LABELS`), cells are rebuilt from
them when needed, and every cell's shape, fit and the artist's edits are an entry of
``cells``. The source object itself is never written to. Version counters let the panel tell
a stage whose input changed since it ran.
"""

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, FloatVectorProperty,
                       IntProperty, PointerProperty, StringProperty)

from .. import animcollage
from . import collages, jobs, live_k, names, shapes

IDENTITY = tuple(float(i == j) for i in range(4) for j in range(4))


def _core(setting, **changes):
    """Keyword arguments of the property for core setting ``setting``: its default, range and help, then ``changes``.

    A setting whose core default is not a number (None or "auto": the core chooses) has an Auto toggle beside its
    property (:func:`_auto`); the number starts at the range's low end and counts only with Auto off.
    """
    option = animcollage.settings.OPTIONS[setting]
    low, high = option.metadata["low"], option.metadata["high"]
    automatic = option.default is None or option.default == "auto"
    keywords = dict(default=low if automatic else option.default, description=option.metadata["help"].capitalize())
    keywords.update({k: v for k, v in (("min", low), ("max", high)) if v is not None})
    keywords.update(changes)
    return keywords


def _auto(setting, **changes):
    """Keyword arguments of the Auto toggle of core setting ``setting``: on when the core's default is to choose."""
    default = animcollage.settings.OPTIONS[setting].default
    return dict(dict(name="Auto", default=default is None or default == "auto"), **changes)


def _is_source(self, obj):
    """A mesh that is not one of the extension's own objects (those of its collections: :data:`names.OWNER`)."""
    return obj.type == 'MESH' and not any(c.get(names.OWNER) for c in obj.users_collection)


def _resegment(self, context):
    """A new k (or Auto) re-segments from the cached motion analysis once Segment has run, when the slider has
    rested (:func:`live_k.resegment_soon`): the update itself returns at once.

    Not while a job runs (a restore of the settings sets k too), nor for the k segmented already.
    """
    if not jobs.busy() and live_k.ready(context.scene) and (self.auto_k or self.k != self.patches):
        live_k.resegment_soon(context.scene)


def _auto_k_switched(self, context):
    """Auto switched off starts the slider at the patch count segmented last (the eigengap's choice); then as a new
    k (:func:`_resegment`). Not while a job runs (a restore of the settings sets both)."""
    if not jobs.busy() and not self.auto_k and self.patches:
        self.k = self.patches
    _resegment(self, context)


def _select_part(self, context):
    """Picking a cell in the list selects its part in the viewport, when it is baked."""
    if not 0 <= self.active_cell < len(self.cells):
        return
    root = collages.collage_root(context.scene, self.source)
    cell = self.cells[self.active_cell].cell
    for obj in root.objects if root is not None else ():
        if obj.get(names.CELL) == cell and obj.name in context.view_layer.objects:
            for other in context.selected_objects:
                other.select_set(False)
            obj.select_set(True)
            context.view_layer.objects.active = obj


class ANIMCOLLAGE_PG_name(bpy.types.PropertyGroup):
    """Just a ``name`` (an excluded shape)."""


class ANIMCOLLAGE_PG_cell(bpy.types.PropertyGroup):
    """One cell's shape and fit, and what the artist did to it."""

    cell: IntProperty(name="Cell", description="Patch label of the cell")
    shape: StringProperty(name="Shape", description="Library shape riding the cell")
    chosen: BoolProperty(name="Chosen", description="Shape picked by the artist: re-matching keeps it and refits it")
    locked: BoolProperty(name="Locked", description="Re-matching leaves this cell's shape and fit as they are")
    reference_frame: IntProperty(name="Reference Frame", min=0,
                                 description="Frame t_m (0-based, from the scene's start) the shape was fitted at")
    matrix: FloatVectorProperty(name="Fit", size=16, default=IDENTITY,
                                description="Placement of the library shape at the reference frame, 4x4 row by row")
    offset: FloatVectorProperty(name="Offset", size=16, default=IDENTITY,
                                description="The artist's move of the part (its world matrix at the last rebind), "
                                            "4x4 row by row")
    distance: FloatProperty(name="Descriptor Distance", description="Matching distance of the shape, radians")
    iou: FloatProperty(name="IoU", description="Volume overlap of the placed shape and the cell at the reference frame")
    iou_mean: FloatProperty(name="Mean IoU", description="Volume overlap of the part and its cell, mean over all "
                                                         "frames of the last bake (0: not baked)")
    iou_min: FloatProperty(name="Least IoU", description="Volume overlap of the part and its cell at its worst frame "
                                                         "of the last bake")


class ANIMCOLLAGE_PG_settings(bpy.types.PropertyGroup):
    source: PointerProperty(name="Source", type=bpy.types.Object, poll=_is_source,
                            description="Animated mesh to rebuild as a collage (never modified)")
    segmentation_source: PointerProperty(name="Labels From", type=bpy.types.Object, poll=_is_source,
                                         description="Another object with the same mesh whose motion is "
                                                     "segmented (Segment copies its labels); empty: the source")
    k: IntProperty(**_core("k", name="Patches", soft_min=2, soft_max=60, update=_resegment,
                           description="Number of rigid patches to cut the animation into (with Auto on, the "
                                       "eigengap chooses; once segmented, a new value re-segments at once)"))
    auto_k: BoolProperty(**_auto("k", update=_auto_k_switched,
                                 description="Let the eigengap of the motion spectrum choose the number of patches"))
    eigengap_k: IntProperty(name="Eigengap Choice", description="Patch count the eigengap chose at the last auto run")
    patches: IntProperty(name="Patches Made", description="Patch count of the current segmentation")
    samples: IntProperty(**_core("samples", name="Samples", soft_max=5000))
    seed: IntProperty(**_core("seed", name="Seed"))
    offset: FloatProperty(**_core("offset", name="Stiffness", subtype='DISTANCE', precision=4, step=0.1,
                                  description="Offset of the cages from the cells (larger is stiffer)"))
    auto_offset: BoolProperty(**_auto("offset", description="Offset the cages by a share of the source's diagonal "
                                                            "(offset_share)"))
    conform: FloatProperty(**_core("conform", name="Conform", subtype='FACTOR'))
    precision: IntProperty(**_core("precision", name="Precision", default=0, min=0,
                                   description="MeshDeform precision; 0: the add-on preferences' default"))
    representatives: IntProperty(**_core("representatives", name="Representative Frames", soft_max=12))
    viewport_vertices: IntProperty(**_core("viewport_vertices", name="Viewport Vertices", soft_max=5000))
    excluded_shapes: CollectionProperty(type=ANIMCOLLAGE_PG_name)
    user_collection: PointerProperty(name="User Shapes", type=bpy.types.Collection,
                                     description="Closed meshes in this collection join the library")
    segmentation: PointerProperty(type=bpy.types.Object, description="Preview object holding the patch labels")
    cells_preview: PointerProperty(type=bpy.types.Object, description="Preview object of the cells")
    cells: CollectionProperty(type=ANIMCOLLAGE_PG_cell)
    active_cell: IntProperty(name="Cell", update=_select_part)
    picked_shape: EnumProperty(name="Shape", items=lambda self, context: shapes.enum_items(self),
                               description="Shape to give the picked part")
    rebake: EnumProperty(name="Rebake", default='PART',
                         items=[('PART', "Part", "Rebake only the changed part"),
                                ('ALL', "All", "Rebake the whole collage")])
    segment_version: IntProperty(description="Bumped whenever the patch labels change")
    cells_input: IntProperty(description="segment_version the cells preview was made from")
    match_version: IntProperty(description="Bumped whenever a cell's shape or fit changes")
    match_input: IntProperty(description="segment_version at the last match")
    bake_input: IntProperty(description="match_version the collage was baked from")


classes = (ANIMCOLLAGE_PG_name, ANIMCOLLAGE_PG_cell, ANIMCOLLAGE_PG_settings)

RENAMED = {"frames": "representatives", "offset_radius": "offset"}
"""Settings renamed to the core's names, by the name files saved before hold them under: their values are taken
over when such a file opens (:func:`read_old_names`)."""


@bpy.app.handlers.persistent
def read_old_names(_=None):
    """Take over the values of :data:`RENAMED` settings that the open file's scenes hold under the old names (a
    load_post handler). The old ``offset_radius`` 0 meant the core's default: Auto. A k never set with Auto off
    (the slider's old start, 17, which a file does not hold) is the patch count segmented, when there is one."""
    for scene in bpy.data.scenes:
        s = scene.animcollage
        if not s.auto_k and "k" not in s.keys() and s.patches:
            s.k = s.patches
        for old, new in RENAMED.items():
            if old not in s.keys():
                continue
            value = s[old]
            del s[old]
            if new == "offset":
                s.auto_offset = not value > 0
                if value > 0:
                    s.offset = value
            else:
                setattr(s, new, value)


def register():
    bpy.types.Scene.animcollage = PointerProperty(type=ANIMCOLLAGE_PG_settings)
    bpy.app.handlers.load_post.append(read_old_names)


def unregister():
    bpy.app.handlers.load_post.remove(read_old_names)
    del bpy.types.Scene.animcollage
