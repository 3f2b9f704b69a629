"""A new k on the panel's slider re-segments at once, from the motion analysis of the last Segment.

Segment (:func:`.stages.segment`) keeps the animations it read and its motion analysis in
:data:`cache`; while nothing it depends on changed (:func:`ready`), a new k (or Auto) is segmented
from it once the slider has rested (:func:`resegment_soon`), in the background as the Segment
button runs it.
"""

import bpy

from . import jobs

cache = {}
"""The last Segment's motion analysis: ``key`` (:func:`analysis_key`), ``source`` and ``motion`` (the
animations read) and ``analysis``. One entry, replaced when what it depends on changes."""


def analysis_key(scene, settings) -> tuple:
    """What the cached motion analysis depends on: the source, the labels' source, frame range, samples, seed."""
    sources = tuple("" if obj is None else obj.name_full for obj in (settings.source, settings.segmentation_source))
    return sources + (scene.frame_start, scene.frame_end, settings.samples, settings.seed)


def ready(scene) -> bool:
    """Whether a new k can be segmented from the cache: Segment ran, and nothing the cache depends on changed since."""
    settings = scene.animcollage
    return settings.segmentation is not None and cache.get("key") == analysis_key(scene, settings)


SETTLE = 0.3
"""Seconds the k slider rests before a new k re-segments (a drag re-segments once, at its end)."""
_waiting = []
"""The name of the scene whose new k waits to be segmented (:func:`resegment_soon`)."""


def resegment_soon(scene):
    """Re-segment ``scene`` for its new k :data:`SETTLE` seconds from now (from now again if one waits already)."""
    _waiting[:] = [scene.name]
    if bpy.app.timers.is_registered(resegment_now):
        bpy.app.timers.unregister(resegment_now)
    bpy.app.timers.register(resegment_now, first_interval=SETTLE)


def resegment_now():
    """The waiting re-segmentation (a timer): Segment from the cached analysis as its button does, in the background
    (modal, the viewport live) in a window showing the scene. Returns None, or :data:`SETTLE` to try again while
    another job runs."""
    if jobs.busy():
        return SETTLE
    scene = bpy.data.scenes.get(_waiting.pop()) if _waiting else None
    window = next((w for w in bpy.context.window_manager.windows if w.scene == scene), None)
    if scene is None or not ready(scene) or (window is None and bpy.context.scene != scene):
        return None
    with bpy.context.temp_override(**({"window": window} if window is not None else {})):
        try:
            bpy.ops.animcollage.segment('INVOKE_DEFAULT', live=True)
        except RuntimeError:  # the operator has reported why; the slider keeps its value
            pass
    return None
