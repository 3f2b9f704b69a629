"""What the panel's stages keep from one run to the next, so that a re-run redoes only what changed.

- The source's animation as read (:func:`read_cache`): read again only after the source (or what
  moves it) was edited (a depsgraph update names it), for another frame range or frame rate, or when
  its mesh at the current frame is not the one read.
- The fits of the last matches, by their candidate shapes (:func:`base_fits`): once shapes are left
  out, Match refits only the cells whose shape left; the others keep their fits.
- Placed shapes (a fit's vertices after conforming), by their :func:`placement_key`.
- Each baked part object holds its :func:`placement_key` and :func:`cage_key` (:data:`names.PLACEMENT`,
  :data:`names.CAGE_KEY`): Bake keeps the part whose keys are unchanged as it is (objects and binding),
  and makes a part whose placement is unchanged (a new Stiffness) from the old part's meshes, with
  only a new cage to bind.

All of it lives in memory only (a reloaded file starts afresh), as the cells do (``stages._cells``).
"""

import dataclasses
import hashlib

import bpy
import numpy as np

from .. import animcollage
from . import jobs, scene_io

CAGE_ONLY = ("offset", "offset_share", "cage_resolution", "cage_vertices", "stray")
"""Settings that change a part's cage (and its motion), not where its shape is placed."""
BAKE_ONLY = ("precision", "viewport_vertices")
"""Settings of the Blender objects only: the parts' binding and viewport meshes."""
PLACED = 256
"""Placed shapes kept in memory (the oldest go first)."""
MATCHES = 4
"""Matches (candidate sets) remembered per animation, segmentation and settings."""

_reads = {}
"""(source key) -> MeshAnimation: the source as last read (:func:`read_cache`)."""
_placed = {}
"""placement key -> (V, 3) float placed vertices."""
_matches = {}
"""match key -> {frozenset of candidate names: {cell: Fit}} of the cells matched freely (no lock, no pick)."""


def digest(*items) -> str:
    """A digest of ``items``: arrays (their dtype, shape and bytes) or anything with a stable ``repr``."""
    h = hashlib.sha1()
    for item in items:
        if isinstance(item, np.ndarray):
            h.update(f"{item.dtype}{item.shape}".encode())
            h.update(np.ascontiguousarray(item).tobytes())
        else:
            h.update(repr(item).encode())
        h.update(b"|")
    return h.hexdigest()


# ----------------------------------------------------------------------------- reading the source

def _source_key(scene, obj):
    """The object and its mesh (their session ids, first), its name, the frame range and rate."""
    render = scene.render
    return (obj.session_uid, obj.data.session_uid, obj.name_full, scene.frame_start, scene.frame_end, render.fps,
            render.fps_base)


def read_cache(scene, view_layer, obj):
    """The animation of ``obj`` as last read (:func:`remember_read`), or None when it must be read again: it was edited
    since, the frame range or rate changed, or its evaluated mesh at the current frame (in ``view_layer``) is not the
    one read."""
    anim = _reads.get(_source_key(scene, obj))
    frame = scene.frame_current - scene.frame_start
    if anim is None or obj.name not in view_layer.objects:
        return None
    if 0 <= frame < anim.n_frames:
        view_layer.update()
        now = scene_io.evaluated_mesh(obj, view_layer.depsgraph)[0]  # the current frame: no frame change
        if now.shape != anim.positions[frame].shape or not np.array_equal(now, anim.positions[frame]):
            _reads.clear()
            return None
    return anim


def remember_read(scene, obj, anim):
    """Keep ``anim``, just read from ``obj``, for :func:`read_cache` (one object at a time, and its labels' source)."""
    if len(_reads) > 1:
        _reads.clear()
    _reads[_source_key(scene, obj)] = anim


@bpy.app.handlers.persistent
def _forget_edited(scene, depsgraph):
    """A depsgraph update (an edit, not a frame change) of a read object, its mesh or what moves it drops its reading;
    not one while a job runs (the jobs never change a source, but their changes to the scene re-evaluate it)."""
    if not _reads or jobs.busy():
        return
    updated = set()
    for update in depsgraph.updates:
        if isinstance(update.id, (bpy.types.Object, bpy.types.Mesh)) and (update.is_updated_geometry
                                                                          or update.is_updated_transform):
            updated.add(update.id.original.session_uid)
    for key in [k for k in _reads if k[0] in updated or k[1] in updated]:
        del _reads[key]


@bpy.app.handlers.persistent
def _forget_all(*_):
    _reads.clear()
    _placed.clear()
    _matches.clear()


# ----------------------------------------------------------------------------- matching

def match_key(cells_key, settings, library) -> str:
    """What a match depends on besides its candidates: the cells (``cells_key``), the core ``settings`` but the cage's
    and the bake's, and the ``library`` (name -> Shape)."""
    fit_settings = settings.replace(**{f: getattr(animcollage.settings.DEFAULTS, f) for f in CAGE_ONLY + BAKE_ONLY})
    return digest(cells_key, repr(fit_settings), *(shape_key(s) for s in library.values()))


def shape_key(shape) -> str:
    """A digest of a library shape's name and mesh."""
    return digest(shape.name, np.asarray(shape.vertices), np.asarray(shape.faces))


def base_fits(key, candidates):
    """``{cell: Fit}`` of the remembered match of ``key`` whose candidates are the fewest that hold all of
    ``candidates``, or {} when none does."""
    wanted = frozenset(candidates)
    supersets = [c for c in _matches.get(key, {}) if wanted <= c]
    return dict(_matches[key][min(supersets, key=len)]) if supersets else {}


def remember_match(key, candidates, fits):
    """Keep ``fits`` ({cell: Fit}) as the match of ``key`` with ``candidates`` (and forget other keys' matches)."""
    for other in [k for k in _matches if k != key]:
        del _matches[other]
    known = _matches.setdefault(key, {})
    known.pop(frozenset(candidates), None)
    known[frozenset(candidates)] = dict(fits)
    while len(known) > MATCHES:
        del known[next(iter(known))]


# ----------------------------------------------------------------------------- parts

def placement_key(cell, shape, fit, settings) -> str:
    """What a part's placed shape depends on: its cell, its library ``shape``, the ``fit`` (shape, reference frame and
    matrix) and the core ``settings`` but the cage's and the bake's."""
    place_settings = settings.replace(**{f: getattr(animcollage.settings.DEFAULTS, f) for f in CAGE_ONLY + BAKE_ONLY})
    return digest(cell.patch, cell.binding, np.asarray(cell.faces), np.asarray(cell.positions), shape_key(shape),
                  fit.reference_frame, np.asarray(fit.matrix, float), repr(place_settings))


def cage_key(placement, radius: float, settings, frame_start: int) -> str:
    """What a part's cage and its animation depend on: its ``placement`` key, the cage offset ``radius`` (scene
    units), the cage's settings and the scene frame the animation starts on."""
    return digest(placement, float(radius), *(getattr(settings, f) for f in CAGE_ONLY), int(frame_start))


def with_placed(fit, key):
    """``fit`` with its placed vertices when they are known (from the match, or an earlier bake), else as it is."""
    if fit.vertices is None and key in _placed:
        return dataclasses.replace(fit, vertices=_placed[key])
    return fit


def remember_placed(key, vertices):
    """Keep placed ``vertices`` (V, 3) under their placement ``key``."""
    if vertices is None:
        return
    _placed.pop(key, None)
    _placed[key] = np.asarray(vertices)
    while len(_placed) > PLACED:
        del _placed[next(iter(_placed))]


def register():
    bpy.app.handlers.depsgraph_update_post.append(_forget_edited)
    bpy.app.handlers.load_post.append(_forget_all)


def unregister():
    for handlers, handler in ((bpy.app.handlers.depsgraph_update_post, _forget_edited),
                              (bpy.app.handlers.load_post, _forget_all)):
        if handler in handlers:
            handlers.remove(handler)
    _forget_all()
