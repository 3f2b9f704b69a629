"""The pipeline's stages in the scene, as job generators (see :mod:`.jobs`) over the core's pipeline.

Each stage rebuilds a core :class:`animcollage.pipeline.Pipeline` from ``scene.animcollage``
(see :mod:`.state`: settings, the stored labels, the per-cell entries as choices), runs one of
its stages in a :class:`~.jobs.Work`, and only then changes the scene, recording every change
in the job's :class:`~.jobs.Backup`. What survives a re-run (unchanged cells, locks,
hand-picked shapes) is the pipeline's rule, not this module's:

- :func:`segment`: the patches, shown on a copy of the source (the segmentation preview, which
  keeps the labels), with entries of cells that did not change kept;
- :func:`cells_preview`: the closed cells at the current frame as one object;
- :func:`match`: a shape and fit per cell;
- :func:`bake`: the animated parts, bound with MeshDeform (Surface Deform on sheets), the artist's moves re-applied, and
  the extension's camera framing them (a camera the artist made or changed is kept);
- :func:`swap` and :func:`rebind`: the per-part edits.
"""

import dataclasses
import os

import bpy
import numpy as np
from mathutils import Matrix
from threadpoolctl import threadpool_limits

from .. import animcollage
from . import bake as baking
from . import collages, compat, live_k, names, preferences, render, reuse, scene_io, shapes
from .jobs import Work
from .state import IDENTITY

_cells = {}
"""The cells built last: ``key`` (a digest of the animation and the labels) and ``cells``."""
_intake = {}
"""The source cleaned last: ``anim`` (the animation read, :func:`reuse.read_cache` gives the same object while it
is unchanged), ``settings`` (the weld and zero-area settings) and ``intake`` (:func:`animcollage.intake.clean`)."""


class Job:
    """What one operator run works on: the scene, and the core pipeline its stages share.

    Every stage starts with ``yield from job.read()``, which reads the animations it needs once
    (frame by frame, with progress); then :attr:`anim` and :attr:`motion` hold them.

    Attributes
    ----------
    scene, view_layer, settings, backup
        The scene and view layer, the scene's ``animcollage`` settings, the run's :class:`~.jobs.Backup`.
    span : (float, float)
        Part of the operator's progress bar the current stage fills (see :meth:`progress`).
    live : bool
        Take the animations from the cache of the last Segment when it still fits (a new k on
        the slider), instead of reading the objects again.
    anim, motion : MeshAnimation or None
        The source's animation over the scene's frame range; the animation whose motion is
        segmented (the labels' source's, else the source's). None until :meth:`read`.
    cells_key : str or None
        A digest of the animation and labels of :meth:`cells` (what the cells depend on); None until then.
    """

    def __init__(self, context, backup, live=False):
        self.scene, self.settings, self.backup = context.scene, context.scene.animcollage, backup
        self.view_layer = context.view_layer
        self.span = (0.0, 1.0)
        self.live = live and live_k.ready(self.scene)
        self.anim = self.motion = self._library = self._pipeline = self.cells_key = None

    def progress(self, fraction, text):
        lo, hi = self.span
        return lo + (hi - lo) * fraction, text

    def read(self, motion=False):
        """Job steps reading :attr:`anim` (and with ``motion`` also :attr:`motion`), each once."""
        if self.anim is None:
            if self.live:
                self.anim = live_k.cache["source"]
            else:
                self.anim = yield from self._read(self.settings.source)
        if motion and self.motion is None:
            other = self.settings.segmentation_source
            if self.live:
                self.motion = live_k.cache["motion"]
            elif other is None:
                self.motion = self.anim
            else:
                self.motion = yield from self._read(other)

    def _read(self, obj):
        """Job steps reading the animation of object ``obj`` over the scene's frames, in the first 5 % of the span;
        the last reading when nothing about ``obj`` changed since (:func:`reuse.read_cache`), the scene then
        evaluated once at its current frame."""
        if obj is None:
            raise animcollage.InputError("no source object: pick the animated mesh in the Collage panel")
        if obj.type == 'MESH':
            anim = reuse.read_cache(self.scene, self.view_layer, obj)
            if anim is not None:
                # the whole scene evaluated at its frame, as a reading leaves it: bpy 5.0 corrupted its heap now
                # and then when a bake followed a cached reading without it (bench/RESULTS.md)
                self.scene.frame_set(self.scene.frame_current, subframe=self.scene.frame_subframe)
                return anim
        steps = scene_io.read_steps(self.scene, obj)
        try:
            while True:
                try:
                    fraction = next(steps)
                except StopIteration as done:
                    reuse.remember_read(self.scene, obj, done.value)
                    return done.value
                yield self.progress(0.05 * fraction, f"reading {obj.name}")
        finally:
            steps.close()

    def library(self):
        """Every shape of the scene's library by name (included or not)."""
        if self._library is None:
            self._library = {s.name: s for s in shapes.library(self.settings)[0]}
        return self._library

    def pipeline(self):
        """The core pipeline of the scene (made once, after :meth:`read`): its settings, the stored labels and the
        entries as choices.

        Entries count only with labels that fit the source; hand-picked shapes no longer in the
        library are matched afresh.
        """
        if self._pipeline is None:
            s, library, anim = self.settings, self.library(), self.anim
            try:
                labels = stored_labels(s, anim.n_faces)
            except animcollage.InputError:
                labels = None  # none, or for another mesh: Segment makes new ones, other stages ask for them
            choices = {} if labels is None else {
                e.cell: animcollage.pipeline.Choice(e.shape if e.chosen and e.shape in library else None, e.locked,
                                                    _fit_of(e)) for e in s.cells}
            core = core_settings(s)
            cleaning = (core.weld, core.zero_area)
            same = _intake.get("anim") is anim and _intake.get("settings") == cleaning
            self._pipeline = animcollage.pipeline.Pipeline(
                anim, list(library.values()), core,
                candidates=[x.name for x in shapes.included(s, library.values())],
                cache_dir=preferences.cache_dir(), face_labels=labels, choices=choices,
                analysis=live_k.cache.get("analysis"),  # used only if made from the same motion, samples and seed
                intake=_intake["intake"] if same else None)
            _intake.update(anim=anim, settings=cleaning, intake=self._pipeline.intake)
        return self._pipeline

    def face_labels(self):
        """The current segmentation's labels (T,) int32; InputError if there is none that fits the source."""
        p = self.pipeline()
        if p.face_labels is None:
            p.use_labels(stored_labels(self.settings, self.anim.n_faces))  # raises the reason
        return p.face_labels

    def cells(self):
        """A job step giving the cells of the current segmentation: ``cells = yield from job.cells()``.

        Built once for an animation and its labels: a later job on the same ones (a Swap after the
        Bake) takes them from memory (:data:`_cells`).
        """
        labels, p = self.face_labels(), self.pipeline()
        if p.cells is None or self.cells_key is None:
            self.cells_key = reuse.digest(self.anim.faces, self.anim.positions, labels)
        if p.cells is None:
            key = self.cells_key
            if _cells.get("key") == key:
                p.cells = _cells["cells"]
            else:
                yield Work(p.build_cells)
                _cells.update(key=key, cells=p.cells)
        return p.cells


def core_settings(settings):
    """The core :class:`animcollage.Settings` of the scene's ``animcollage`` settings."""
    return animcollage.Settings(k="auto" if settings.auto_k else settings.k, samples=settings.samples,
                                seed=settings.seed, representatives=settings.representatives,
                                offset=None if settings.auto_offset else settings.offset, conform=settings.conform,
                                precision=settings.precision or preferences.get().precision,
                                viewport_vertices=settings.viewport_vertices)


def stored_labels(settings, n_faces=None):
    """The patch labels (T,) int32 kept on the segmentation preview.

    Raises InputError when there is no segmentation, or it has another triangle count than ``n_faces``.
    """
    obj = settings.segmentation
    attribute = obj.data.attributes.get(names.LABELS) if obj is not None and obj.type == 'MESH' else None
    if attribute is None:
        raise animcollage.InputError("no segmentation yet: run Segment first")
    labels = np.empty(len(attribute.data), np.int32)
    attribute.data.foreach_get("value", labels)
    if n_faces is not None and len(labels) != n_faces:
        raise animcollage.InputError(f"the segmentation has {len(labels)} triangles, the source {n_faces}: "
                                     f"run Segment again")
    return labels


def entries(settings):
    """The per-cell entries by cell label."""
    return {e.cell: e for e in settings.cells}


def matrix_of(values):
    """A 4x4 numpy matrix from 16 row-major values."""
    return np.asarray(values, float).reshape(4, 4)


def flat(matrix):
    """16 row-major values of a 4x4 matrix (numpy or mathutils)."""
    return tuple(float(v) for row in matrix for v in row)


# ----------------------------------------------------------------------------- previews

def previews(scene):
    """The collection of the segmentation and cells previews of ``scene`` (kind :data:`names.PREVIEWS`), or None."""
    return collages.owned(scene.collection.children, names.PREVIEWS)


def _preview_collection(job):
    """:func:`previews`, made if missing (never rendered), and shown in the viewport."""
    collection = previews(job.scene)
    if collection is None:
        collection = collages.new_collection(names.PREVIEW_COLLECTION, names.PREVIEWS, job.scene.collection)
        collection.hide_render = True
        job.backup.track(collection)
    layer = job.view_layer.layer_collection.children.get(collection.name)
    if layer is not None:
        layer.hide_viewport = False
    return collection


def _preview_material(job):
    """A material showing the face colours of :data:`names.COLOURS` (in Material Preview and renders)."""
    mat = collages.owned(bpy.data.materials, names.PATCHES_MATERIAL)
    if mat is None:
        mat = bpy.data.materials.new(names.PREVIEW_MATERIAL)
        mat[names.OWNER] = names.PATCHES_MATERIAL
        job.backup.track(mat)
        tree = compat.node_tree(mat)
        attribute = tree.nodes.new("ShaderNodeAttribute")
        attribute.attribute_name = names.COLOURS
        tree.links.new(attribute.outputs["Color"], tree.nodes["Principled BSDF"].inputs["Base Color"])
    return mat


def _enabled(sockets, name):
    """The socket called ``name`` of a node's ``sockets`` that its data type shows (some nodes keep one per type)."""
    return next(socket for socket in sockets if socket.name == name and socket.enabled)


def _follow_group(job):
    """The geometry-nodes group :data:`names.FOLLOW` (made once): it moves each vertex of the geometry to the place of the
    vertex of the same index of its input "Source" as evaluated, relative to the modified object."""
    group = collages.owned(bpy.data.node_groups, names.FOLLOW_GROUP)
    if group is None:
        group = bpy.data.node_groups.new(names.FOLLOW, 'GeometryNodeTree')
        group[names.OWNER] = names.FOLLOW_GROUP
        job.backup.track(group)
        group.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
        group.interface.new_socket("Source", in_out='INPUT', socket_type='NodeSocketObject')
        group.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
        given, info, sample, position, index, move, output = (group.nodes.new(kind) for kind in (
            "NodeGroupInput", "GeometryNodeObjectInfo", "GeometryNodeSampleIndex", "GeometryNodeInputPosition",
            "GeometryNodeInputIndex", "GeometryNodeSetPosition", "NodeGroupOutput"))
        info.transform_space = 'RELATIVE'
        sample.data_type, sample.domain = 'FLOAT_VECTOR', 'POINT'
        link = group.links.new
        link(given.outputs["Source"], info.inputs["Object"])
        link(info.outputs["Geometry"], sample.inputs["Geometry"])
        link(position.outputs["Position"], _enabled(sample.inputs, "Value"))
        link(index.outputs["Index"], sample.inputs["Index"])
        link(given.outputs["Geometry"], move.inputs["Geometry"])
        link(_enabled(sample.outputs, "Value"), move.inputs["Position"])
        link(move.outputs["Geometry"], output.inputs["Geometry"])
    return group


def _preview_object(job, vertices, faces, face_groups, colours, name, kind, attribute):
    """A preview mesh in :func:`previews`: face colours ``colours[face_groups]`` and int attribute ``attribute``."""
    obj = scene_io.mesh_object(vertices, faces, _preview_collection(job), name)
    job.backup.track(obj)
    mesh = obj.data
    if len(mesh.polygons) != len(faces):
        raise animcollage.InputError(f"{name}: {len(faces) - len(mesh.polygons)} repeated or degenerate "
                                     f"triangles were dropped; the preview cannot show the {kind}")
    mesh.attributes.new(attribute, 'INT', 'FACE').data.foreach_set("value", face_groups.astype(np.int32))
    face_colours = colours[face_groups].astype(np.float32)
    mesh.color_attributes.new(names.COLOURS, 'BYTE_COLOR', 'FACE').data.foreach_set("color_srgb", face_colours.ravel())
    # solid-mode views show only point or corner colours: the same colours per corner
    corner = mesh.color_attributes.new(names.VIEWPORT_COLOURS, 'BYTE_COLOR', 'CORNER')
    corner.data.foreach_set("color_srgb", np.repeat(face_colours, 3, axis=0).ravel())
    mesh.color_attributes.active_color = corner
    mesh.materials.append(_preview_material(job))
    obj[names.PREVIEW] = kind
    obj.show_in_front = True  # over the source it shows
    return obj


def segment(job):
    """Segment the source (or the motion of the labels' source); show and keep the labels, and the motion analysis.

    The labels are shown as face colours on a copy of the source that follows it as it plays
    (:func:`_follow_group`); the source's own mesh is only read.

    The entries of cells that did not change are kept. Patches that are not edge-connected (a mesh
    of more separate pieces than patches) are the core's warning, which the operator reports.
    """
    s = job.settings
    yield from job.read(motion=True)
    anim, motion, p = job.anim, job.motion, job.pipeline()
    old = p.face_labels
    yield job.progress(0.05, f"segmenting {motion.name} ({motion.n_frames} frames, {motion.n_faces} triangles)")
    yield Work(p.segment, motion)
    seg, labels = p.segmentation, p.face_labels  # labels: of the source's own triangles (seg's: the cleaned mesh's)
    live_k.cache.update(key=live_k.analysis_key(job.scene, s), source=anim, motion=motion, analysis=p.analysis)
    yield job.progress(0.9, "showing the patches")
    if old is None or not np.array_equal(old, labels):
        dropped = [i for i, e in enumerate(s.cells) if e.cell not in p.choices]
        for i in reversed(dropped):
            s.cells.remove(i)
        s.segment_version += 1
        if dropped:
            s.match_version += 1  # the collage, if any, is now out of date
        if s.cells_preview is not None:
            job.backup.set_aside(s.cells_preview)
    if s.segmentation is not None:
        job.backup.set_aside(s.segmentation)
    palette = animcollage.output.palette.patch_palette(p.mesh.faces, p.labels, s.seed)  # patches as the core sees them
    s.segmentation = _preview_object(job, anim.positions[0], anim.faces, labels, palette,
                                     names.preview_name(names.SEGMENTATION_PREVIEW, anim.name),
                                     names.SEGMENTATION_PREVIEW, names.LABELS)
    follow = s.segmentation.modifiers.new(names.FOLLOW, 'NODES')  # the patches play with the source
    follow.node_group = _follow_group(job)
    compat.set_modifier_input(follow, "Source", s.source)
    s.patches = seg.k
    if seg.eigengap_k is not None:
        s.eigengap_k = seg.eigengap_k
    chosen = f" (the eigengap chose {seg.eigengap_k})" if seg.eigengap_k is not None else ""
    return f"{seg.k} patches{chosen}" + (f" from {motion.name}" if motion is not anim else "")


def cells_preview(job):
    """Show the cells of the current frame as one object, coloured like the patches."""
    s = job.settings
    yield from job.read()
    anim = job.anim
    yield job.progress(0.1, "building cells")
    cells = yield from job.cells()
    frame = min(max(job.scene.frame_current - job.scene.frame_start, 0), anim.n_frames - 1)
    sizes = np.array([len(c.positions[frame]) for c in cells])
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    vertices = np.concatenate([c.positions[frame] for c in cells])
    faces = np.concatenate([c.faces + start for c, start in zip(cells, starts)])
    which = np.concatenate([np.full(len(c.faces), c.patch) for c in cells])
    p = job.pipeline()
    palette = animcollage.output.palette.patch_palette(p.mesh.faces, p.labels, s.seed)
    if s.cells_preview is not None:
        job.backup.set_aside(s.cells_preview)
    s.cells_preview = _preview_object(job, vertices, faces, which, palette,
                                      names.preview_name(names.CELLS_PREVIEW, anim.name), names.CELLS_PREVIEW,
                                      names.CELL)
    s.cells_preview[names.PREVIEW_FRAME] = job.scene.frame_current
    s.cells_input = s.segment_version
    return f"{len(cells)} cells at frame {job.scene.frame_current}"


# ----------------------------------------------------------------------------- match

def _fit_of(entry):
    """The core Fit an entry holds."""
    return animcollage.fit.stage.Fit(entry.cell, entry.shape, entry.reference_frame, matrix_of(entry.matrix),
                               entry.distance, entry.iou)


def _write_fit(entry, fit):
    entry.cell, entry.shape, entry.reference_frame = fit.cell, fit.shape, fit.reference_frame
    entry.matrix, entry.distance, entry.iou = flat(fit.matrix), fit.distance, fit.iou


def match(job):
    """Give every cell its shape by the pipeline's rules: locked cells kept, hand-picked shapes refitted.

    A cell matched freely by an earlier match of the same cells and settings, among candidates that
    held all of today's, keeps that fit while its shape is still a candidate (:func:`reuse.base_fits`):
    after shapes were left out, only the cells whose shape left are matched again.
    """
    s = job.settings
    yield from job.read()
    yield job.progress(0.05, "building cells")
    cells = yield from job.cells()
    p = job.pipeline()
    if not p.candidates:
        raise animcollage.InputError("no shapes included: switch some on in the Shapes panel")
    key = reuse.match_key(job.cells_key, p.settings, job.library())
    base, candidates = reuse.base_fits(key, p.candidates), set(p.candidates)
    free, kept = [], set()
    for cell in cells:
        choice = p.choices.get(cell.patch, animcollage.pipeline.Choice())
        if choice.shape is None and not (choice.locked and choice.fit is not None):
            free.append(cell.patch)
            if cell.patch in base and base[cell.patch].shape in candidates:  # kept as a lock, for this match only
                p.choices[cell.patch] = animcollage.pipeline.Choice(locked=True, fit=base[cell.patch])
                kept.add(cell.patch)
    yield job.progress(0.1, f"matching {len(cells) - len(kept)} cells")
    fits = yield Work(p.fit)
    reuse.remember_match(key, p.candidates, {f.cell: f for f in fits if f.cell in free})
    existing = {c.patch for c in cells}
    for i in reversed(range(len(s.cells))):
        if s.cells[i].cell not in existing:
            s.cells.remove(i)
    for fit in fits:  # looked up afresh each time: adding to a collection may move its items
        entry = entries(s).get(fit.cell)
        if entry is None:
            entry = s.cells.add()
        elif entry.shape != fit.shape:
            entry.offset = IDENTITY  # the artist's move was for another shape
        _write_fit(entry, fit)
        _use_entry_fit(job, entry, fit)
        reuse.remember_placed(_placement_key(job, cells, entry), fit.vertices)
    _sort_entries(s.cells)
    s.match_version += 1
    s.match_input = s.segment_version
    locked = sum(p.choices[c.patch].locked for c in cells) - len(kept)
    return (f"{len(fits) - locked - len(kept)} cells matched" + (f", {len(kept)} kept" if kept else "")
            + (f", {locked} locked" if locked else ""))


def _use_entry_fit(job, entry, fit):
    """The pipeline goes on with the fit as ``entry`` holds it (its matrix in single precision, as a later job reads
    it), placed as ``fit`` was."""
    job.pipeline().choices[entry.cell].fit = dataclasses.replace(_fit_of(entry), vertices=fit.vertices)


def _placement_key(job, cells, entry):
    """The :func:`reuse.placement_key` of the fit of ``entry`` in its cell (one of ``cells``)."""
    cell = next(c for c in cells if c.patch == entry.cell)
    fit = _fit_of(entry)
    return reuse.placement_key(cell, job.library()[fit.shape], fit, job.pipeline().settings)


def _write_ious(settings, parts):
    """Each part's IoU with its cell over all frames, as the mean and least value on its entry."""
    known = entries(settings)
    for part in parts:
        if part.iou is not None and part.cell in known:
            known[part.cell].iou_mean, known[part.cell].iou_min = float(part.iou.mean()), float(part.iou.min())


def _sort_entries(items):
    """Order a collection of entries by their ``cell``."""
    for target in range(len(items)):
        smallest = min(range(target, len(items)), key=lambda i: items[i].cell)
        if smallest != target:
            items.move(smallest, target)


# ----------------------------------------------------------------------------- bake

def _animated(pipeline, cells):
    """The Parts of ``cells`` (``pipeline.animate``) and each one's bounding boxes (N, 2, 3) over the frames
    (``Part.bounds``), on every core."""
    parts = pipeline.animate(cells)
    with threadpool_limits(1, user_api="blas"):  # as the core animates: BLAS threads on top of the workers cost time
        return parts, animcollage.parallel.map_cells(lambda part: part.bounds(), parts)


def _animate(job, cells, lo, hi):
    """Job steps animating the cells' fitted shapes, one cell per core at a time, with shapes placed already
    (:func:`reuse.with_placed`) not placed again; gives the Parts and their bounds (see :func:`_animated`)."""
    p = job.pipeline()
    for cell in cells:
        choice = p.choices.get(cell.patch)
        if choice is not None and choice.fit is not None and choice.fit.shape in p.library:
            key = reuse.placement_key(cell, p.library[choice.fit.shape], choice.fit, p.settings)
            choice.fit = reuse.with_placed(choice.fit, key)
    batch = os.cpu_count() or 1
    parts, bounds = [], []
    for i in range(0, len(cells), batch):
        last = min(i + batch, len(cells))
        yield job.progress(lo + (hi - lo) * i / len(cells), f"animating parts {i + 1}-{last} of {len(cells)}")
        done = yield Work(_animated, p, cells[i:last])
        parts += done[0]
        bounds += done[1]
    for cell, part in zip(cells, parts):
        fit = p.choices[cell.patch].fit
        if fit.vertices is None:
            reuse.remember_placed(reuse.placement_key(cell, p.library[part.shape], fit, p.settings), part.vertices)
    return parts, bounds


def _bind(job, objects, lo, hi):
    """Job steps binding part ``objects`` at their reference frames (the frame is restored even on cancel)."""
    steps = baking.bind_parts(job.scene, objects)
    try:
        for done, fraction in enumerate(steps, 1):
            yield job.progress(lo + (hi - lo) * fraction, f"binding parts ({done}/{len(objects)})")
    finally:
        steps.close()


def _apply_offsets(job, objects):
    """Put those of part ``objects`` the artist moved back where they were and rebind them (job steps)."""
    known = entries(job.settings)
    moved = [obj for obj in objects if obj[names.CELL] in known and not np.allclose(known[obj[names.CELL]].offset, IDENTITY)]
    for obj in moved:
        obj.matrix_world = Matrix(matrix_of(known[obj[names.CELL]].offset).tolist())
    yield from _bind(job, moved, 0.95, 1.0)
    return len(moved)


def _part_keys(job, cells):
    """``{cell label: (placement key, cage key)}`` (:mod:`.reuse`) of the cells with a fit of a library shape."""
    p = job.pipeline()
    radius = p.settings.offset_radius(p.mesh.diagonal(0))
    keys = {}
    for cell in cells:
        fit = p.fits.get(cell.patch)
        if fit is not None and fit.shape in p.library:
            placement = reuse.placement_key(cell, p.library[fit.shape], fit, p.settings)
            keys[cell.patch] = placement, reuse.cage_key(placement, radius, p.settings, job.scene.frame_start)
    return keys


def _mark(job, cell, obj, keys=None):
    """Give part ``obj`` of ``cell`` its :mod:`.reuse` keys (``keys``: (placement, cage), computed when not given)."""
    obj[names.PLACEMENT], obj[names.CAGE_KEY] = keys or _part_keys(job, [cell])[cell.patch]


def _unchanged(obj, keys, settings) -> bool:
    """Whether part ``obj`` is as a Bake with its cell's ``keys`` and core ``settings`` would make it."""
    modifier = collages.deform_modifier(obj)
    return (keys is not None and obj.get(names.CAGE_KEY) == keys[1]
            and obj.get(names.VIEWPORT_BUDGET) == settings.viewport_vertices
            and (modifier is None or modifier.type != 'MESH_DEFORM' or modifier.precision == settings.precision))


def bake(job):
    """Animate every cell's shape and bake the source's collage, moves re-applied, framed, ready for F12.

    The parts of the source's collage that are as this bake would make them (:mod:`.reuse`: the same
    cell, fit, cage settings and precision) are kept, objects and bindings as they are; a part whose
    shape is placed as before (a new Stiffness) gets a new cage and binding, its meshes kept; the other
    parts are made anew, and those of cells no longer there removed. Without a collage, one is made.

    Of what the stages made or read, only the collage renders: the source (and the labels' source)
    are switched off in renders (the panel's Show Source switches the source back on), the
    previews and cages never render. The scene's first collage also gets the render settings of
    :func:`render.render_defaults`.
    """
    s = job.settings
    yield from job.read()
    yield job.progress(0.05, "building cells")
    cells = yield from job.cells()
    core = job.pipeline().settings
    keys = _part_keys(job, cells)
    first = not collages.collages(job.scene)
    root = collages.collage_of(job.scene, s.source)
    if root is not None and collages.cages_of(root) is None:
        job.backup.set_aside(root)  # not one this bake can add to
        root = None
    old = {obj[names.CELL]: obj for obj in part_objects(job.scene)} if root is not None else {}
    kept = {label for label, obj in old.items() if _unchanged(obj, keys.get(label), core)}
    todo = [cell for cell in cells if cell.patch not in kept]
    parts, bounds = yield from _animate(job, todo, 0.1, 0.75)
    library = job.library()
    if root is None:
        collage = animcollage.animate.collage.Collage(parts, job.face_labels())
        steps = baking.iter_bake(job.scene, collage, library, core.precision, viewport_vertices=core.viewport_vertices,
                                 source=s.source, bounds=bounds)
        try:
            for fraction in steps:
                yield job.progress(0.75 + 0.2 * fraction, f"binding parts ({round(fraction * len(parts))}/{len(parts)})")
        finally:
            steps.close()
            root = collages.collage_of(job.scene, s.source)
            if root is not None:
                job.backup.track(root)
        made = [obj for obj in root.objects if names.CELL in obj]
        for obj in made:
            obj[names.PLACEMENT], obj[names.CAGE_KEY] = keys[obj[names.CELL]]
    else:
        like = {}
        for label, obj in old.items():
            if label in kept:
                continue
            if obj.get(names.PLACEMENT) == keys.get(label, (None,))[0] \
                    and obj.get(names.VIEWPORT_BUDGET) == core.viewport_vertices:
                like[label] = obj  # its meshes serve the new part
            for done in (obj, *collages.helpers(obj)):
                job.backup.set_aside(done)
        cages = collages.cages_of(root)
        made = []
        for part, box in zip(parts, bounds):
            obj = baking.add_part(part, library[part.shape], root, cages, core.precision,
                                  frame_start=job.scene.frame_start, viewport_vertices=core.viewport_vertices,
                                  bounds=box, like=like.get(part.cell))
            obj[names.PLACEMENT], obj[names.CAGE_KEY] = keys[part.cell]
            for new in (obj, *collages.helpers(obj)):
                job.backup.track(new)
            made.append(obj)
        yield from _bind(job, made, 0.75, 0.95)
    moved = yield from _apply_offsets(job, made)
    framed = render.frame_subject(job.scene, collages.collage_points(job.scene, s.source), track=job.backup.track)
    _write_ious(s, parts)
    for obj in {s.source, s.segmentation_source} - {None}:
        job.backup.change(obj, "hide_render", True)
    for struct, attribute, value in render.render_defaults(job.scene) if first else ():
        job.backup.change(struct, attribute, value)
    shown = previews(job.scene)
    layer = job.view_layer.layer_collection.children.get(shown.name) if shown is not None else None
    if layer is not None:
        layer.hide_viewport = True  # the collage in sight
    s.bake_input = s.match_version
    return (f"{len(parts)} parts baked" + (f", {len(kept)} kept" if kept else "")
            + (f", {moved} moved by hand" if moved else "") + ("" if framed else ", your camera kept"))


# ----------------------------------------------------------------------------- per part

def part_objects(scene, cells=None):
    """The part objects of the collage of the scene's Source (:func:`collages.collage_root`): all, or those of the given
    cell labels."""
    root = collages.collage_root(scene, scene.animcollage.source)
    return [o for o in (root.objects if root is not None else ())
            if names.CELL in o and (cells is None or o[names.CELL] in cells)]


def swap(job, cell_label, shape_name, rebake_all=False):
    """Give cell ``cell_label`` the shape ``shape_name``, refit it, and rebake its part (or all parts)."""
    s = job.settings
    entry = entries(s).get(cell_label)
    if entry is None:
        raise animcollage.InputError(f"cell {cell_label} has no shape yet: run Match first")
    library = job.library()
    if shape_name not in library:
        raise animcollage.InputError(f"no shape named {shape_name!r} in the library")
    yield from job.read()
    yield job.progress(0.05, "building cells")
    cells = yield from job.cells()
    cell = next((c for c in cells if c.patch == cell_label), None)
    if cell is None:
        raise animcollage.InputError(f"cell {cell_label} is not in the current segmentation")
    yield job.progress(0.2, f"fitting {shape_name} into cell {cell_label}")
    fit = yield Work(job.pipeline().choose, cell, shape_name)
    was_current = s.bake_input == s.match_version
    _write_fit(entry, fit)
    _use_entry_fit(job, entry, fit)
    entry.chosen, entry.offset, entry.iou_mean, entry.iou_min = True, IDENTITY, 0.0, 0.0
    s.match_version += 1
    root = collages.collage_of(job.scene, s.source)
    if root is None:
        return f"cell {cell_label}: {shape_name} (not baked yet)"
    if rebake_all:
        job.span = (0.3, 1.0)
        return f"cell {cell_label}: {shape_name}; " + (yield from bake(job))
    cages = collages.cages_of(root)
    if cages is None:
        raise animcollage.InputError("the collage has no cages collection: bake it again")
    parts, bounds = yield from _animate(job, [cell], 0.3, 0.8)
    for old in part_objects(job.scene, {cell_label}):
        helpers = collages.helpers(old)
        job.backup.set_aside(old)
        for helper in helpers:
            job.backup.set_aside(helper)
    core = job.pipeline().settings
    obj = baking.add_part(parts[0], library[shape_name], root, cages, core.precision,
                          frame_start=job.scene.frame_start, viewport_vertices=core.viewport_vertices,
                          bounds=bounds[0])
    _mark(job, cell, obj)
    for made in (obj, *collages.helpers(obj)):
        job.backup.track(made)
    yield from _bind(job, [obj], 0.8, 1.0)
    _write_ious(s, parts)
    if was_current:
        s.bake_input = s.match_version
    if obj.name in job.view_layer.objects:
        for other in job.view_layer.objects.selected:
            other.select_set(False)
        obj.select_set(True)
        job.view_layer.objects.active = obj
    return f"cell {cell_label}: {shape_name}, part rebaked"


def picked_parts(context):
    """The selected part objects of the collage, and the active object if it is one."""
    objects = list(context.selected_objects or ())
    if context.active_object is not None and context.active_object not in objects:
        objects.append(context.active_object)
    return [o for o in objects if names.CELL in o]


def rebind(job, objects):
    """Keep where the artist moved, turned or scaled part ``objects``: store it and rebind them there."""
    if not objects:
        raise animcollage.InputError("no part of the collage picked: select parts of the source's collage")
    known = entries(job.settings)
    for obj in objects:
        if obj[names.CELL] not in known:
            raise animcollage.InputError(f"{obj.name}: its cell has no entry; run Match and Bake again")
    yield from _bind(job, objects, 0.0, 1.0)
    for obj in objects:
        known[obj[names.CELL]].offset = flat(obj.matrix_world)
    return f"{len(objects)} part{'s' * (len(objects) != 1)} rebound where they are"


def apply_collage(job, shape_keys=False):
    """Copy the parts of the collage of the scene's Source (:func:`collages.collage_root`) as plain meshes, whole as
    renders show them, with their looks, into a new collection "<collage> Applied"; then hide the live collage.

    A copy has no modifiers: it is the part as it is at the current frame, or with ``shape_keys``
    the part at the scene's first frame playing the scene's frames by one absolute shape key per
    frame (:func:`scene_io.play_frames`).
    """
    scene = job.scene
    root = collages.collage_root(scene, job.settings.source)
    parts = [o for o in root.objects if names.CELL in o]
    frames = list(range(scene.frame_start, scene.frame_end + 1)) if shape_keys else [scene.frame_current]
    target = bpy.data.collections.new(names.applied_name(root.name))
    scene.collection.children.link(target)
    job.backup.track(target)
    copies, positions = [], {}
    current = scene.frame_current
    with collages.whole_in_viewport(parts):
        try:
            for i, frame in enumerate(frames):
                yield job.progress(i / len(frames), f"applying frame {frame}")
                scene.frame_set(frame)
                depsgraph = job.view_layer.depsgraph
                for obj in parts:
                    evaluated = obj.evaluated_get(depsgraph)
                    if i == 0:
                        copy = bpy.data.objects.new(obj.name, bpy.data.meshes.new_from_object(
                            evaluated, preserve_all_data_layers=True, depsgraph=depsgraph))
                        copy.matrix_world = obj.matrix_world
                        target.objects.link(copy)
                        job.backup.track(copy)
                        copies.append(copy)
                    if shape_keys:
                        mesh = evaluated.to_mesh()
                        positions.setdefault(obj.name, []).append(scene_io.vertex_positions(mesh))
                        evaluated.to_mesh_clear()
        finally:
            scene.frame_set(current)
    if shape_keys:
        for obj, copy in zip(parts, copies):
            scene_io.play_frames(copy, positions[obj.name], scene.frame_start)
    job.backup.change(root, "hide_render", True)
    layer = job.view_layer.layer_collection.children.get(root.name)
    if layer is not None:
        job.backup.change(layer, "hide_viewport", True)
    how = f"playing frames {frames[0]}..{frames[-1]} by shape keys" if shape_keys else f"at frame {frames[0]}"
    return f"{len(copies)} parts applied {how} in {target.name}; the live collage hidden"


def run_all(job):
    """Segment, cells preview, match and bake in one go."""
    messages, lo = [], 0.0
    for stage, hi in ((segment, 0.15), (cells_preview, 0.2), (match, 0.45), (bake, 1.0)):
        job.span = (lo, hi)
        messages.append((yield from stage(job)))
        lo = hi
    return "; ".join(messages)


# ----------------------------------------------------------------------------- for the panel

DONE, STALE, TODO = 'CHECKMARK', 'ERROR', 'RADIOBUT_OFF'


def segmented(settings) -> bool:
    """Whether Segment has run: the segmentation preview holds the patch labels."""
    seg = settings.segmentation
    return seg is not None and seg.type == 'MESH' and names.LABELS in seg.data.attributes


def stage_states(settings):
    """(icon, text) of each stage button: done, outdated/partial, or not run yet.

    Keys ``segment``, ``cells``, ``match``, ``bake``; icons :data:`DONE`, :data:`STALE`, :data:`TODO`.
    """
    labelled = segmented(settings)
    states = {"segment": (DONE if settings.auto_k or settings.patches == settings.k else STALE,
                          f"Segment ({settings.patches} patches)") if labelled else (TODO, "Segment")}
    if settings.cells_preview is None:
        states["cells"] = (TODO, "Cells")
    else:
        current = labelled and settings.cells_input == settings.segment_version
        frame = settings.cells_preview.get(names.PREVIEW_FRAME, "?")
        states["cells"] = (DONE if current else STALE, f"Cells (frame {frame})")
    cells = {e.cell for e in settings.cells}
    if not cells:
        states["match"] = (TODO, "Match")
    else:
        complete = labelled and cells == set(range(settings.patches))
        states["match"] = (DONE if complete else STALE, f"Match ({len(cells)}/{settings.patches})")
    scene = settings.id_data
    parts = part_objects(scene)
    if collages.collage_root(scene, settings.source) is None:
        states["bake"] = (TODO, "Bake")
    else:
        current = settings.bake_input == settings.match_version
        states["bake"] = (DONE if current else STALE, f"Bake ({len(parts)} parts)")
    return states
