"""The names the extension gives its data in a .blend, in one place.

The extension finds its own data again by custom properties (:data:`OWNER` and the part's keys),
never by a name an artist may also use; the names of collections, objects and modifiers are what
the artist sees. Files saved before hold these names: changing one leaves those files' data
unfound.
"""

# ----------------------------------------------------------------------------- custom property keys

OWNER = "animcollage"
"""Of every collection, material and node group the extension makes: its kind (:data:`COLLAGE`, :data:`CAGES`, …)."""
SOURCE = "animcollage_source"
"""Of a collage's collection: the object whose animation it rebuilds (none for a collage of no object)."""
CELL = "animcollage_cell"
"""Of a part object: its cell's label; also the int face attribute of the cells preview (each triangle's cell)."""
SHAPE = "animcollage_shape"
"""Of a part object: its library shape's name; of a material or image made for a shape: that shape's name."""
REFERENCE_FRAME = "animcollage_reference_frame"
"""Of a part object: the frame its shape was fitted at (0-based in the animation), where it binds."""
FRAME_START = "animcollage_frame_start"
"""Of a part object: the scene frame that plays the animation's first frame."""
IOU = "animcollage_iou"
"""Of a part object: its volume overlap with its cell at every frame."""
BOUNDS = "animcollage_bounds"
"""Of a part object: its vertices' bounding box at every frame, (N, 2, 3) in its own coordinates, flattened."""
MATERIAL = "animcollage_material"
"""Of a material made for a library shape: the library material, as JSON."""
FRAMING = "animcollage_framing"
"""Of the camera the extension made: a digest of its lens, orientation and path as made."""
PLACEMENT = "animcollage_placement"
"""Of a part object: the key of its placed shape (``reuse.placement_key``): a Bake with the same key reuses its meshes."""
CAGE_KEY = "animcollage_cage"
"""Of a part object: the key of its cage and motion (``reuse.cage_key``): a Bake with the same key keeps the part."""
VIEWPORT_BUDGET = "animcollage_viewport_vertices"
"""Of a part object: the vertex budget its viewport mesh was made for."""
PREVIEW = "animcollage_preview"
"""Of a preview object: what it shows, :data:`SEGMENTATION_PREVIEW` or :data:`CELLS_PREVIEW`."""
PREVIEW_FRAME = "animcollage_frame"
"""Of the cells preview: the scene frame it shows."""

# ----------------------------------------------------------------------------- kinds (values of OWNER)

COLLAGE, CAGES, PREVIEWS = "collage", "cages", "previews"
"""The kinds of a collage's collection, of its child collection of cages and viewport meshes, and of the previews'."""
SEGMENTATION_PREVIEW, CELLS_PREVIEW = "segmentation", "cells"
"""The kinds of the two previews (values of :data:`PREVIEW`): the patches on a copy of the source, the cells."""
VIEWPORT_GROUP, FOLLOW_GROUP, PATCHES_MATERIAL = "viewport", "follow", "patches"
"""The kinds of the node groups :data:`VIEWPORT_MESH` and :data:`FOLLOW` and of the material :data:`PREVIEW_MATERIAL`."""

# ----------------------------------------------------------------------------- collections and objects

SOURCE_ANIMATION = "Source Animation"
"""The collection of the input animation in a baked .blend (hidden in renders and the viewport)."""
PREVIEW_COLLECTION = "Collage Preview"
"""The collection of the segmentation and cells previews (never rendered)."""
CAMERA = "Collage Camera"
"""The camera the extension makes to frame the collage."""
MESH_DEFORM, SURFACE_DEFORM = "MeshDeform", "SurfaceDeform"
"""The modifiers that move a part with its cage (an offset cage), or with its cell (a sheet)."""
VIEWPORT_MESH = "Viewport Mesh"
"""A part's geometry-nodes modifier that shows its viewport mesh, and its node group."""
FOLLOW = "Follow Source"
"""The segmentation preview's geometry-nodes modifier that makes it follow the source, and its node group."""
PREVIEW_MATERIAL = "Collage Patches"
"""The material of both previews, showing :data:`COLOURS`."""
LABELS = "animcollage_patch"
"""Int face attribute of the segmentation preview: the patch label of every triangle (the labels the stages use)."""
COLOURS = "Patches"
"""Face colour attribute of both previews (sRGB bytes), read by their material."""
VIEWPORT_COLOURS = "Patches Viewport"
"""The same colours on the face corners: the active colour attribute, shown by solid-mode views."""
SHAPE_COORDINATES = "shape_co"
"""Point attribute of a part's mesh: its vertices in the library shape's coordinates (the patterns' space)."""


def collage_name(source):
    """The name of the collage collection of object ``source`` (None: of no object)."""
    return "Collage" if source is None else f"{source.name} Collage"


def cages_name(collage_name):
    """The name of the child collection of cages and viewport meshes of the collage ``collage_name``."""
    return f"{collage_name} Cages"


def applied_name(collage_name):
    """The name of the collection of the plain copies of the collage ``collage_name`` (Apply Collage)."""
    return f"{collage_name} Applied"


def preview_name(kind, source_name):
    """The name of the preview of kind ``kind`` (:data:`SEGMENTATION_PREVIEW`, :data:`CELLS_PREVIEW`) of the
    animation ``source_name``."""
    return f"{source_name} {'patches' if kind == SEGMENTATION_PREVIEW else kind}"


def part_name(cell, shape):
    """The name of the part object of cell label ``cell`` holding the library shape ``shape``."""
    return f"{cell:02d}_{shape}"


def cage_name(part_name):
    """The name of the cage of the part ``part_name``."""
    return f"{part_name}_cage"


def viewport_copy_name(part_name):
    """The name of the viewport mesh of the part ``part_name``."""
    return f"{part_name}_viewport"


def material_name(shape):
    """The name of the material (and of the texture image) made for the library shape ``shape``."""
    return f"AC {shape}"
