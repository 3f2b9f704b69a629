"""Long operator work as steps: progress, Esc to cancel, and the scene put back on failure or cancel.

A job is a generator. It yields ``(fraction, text)`` to report progress, or a :class:`Work` (a
Blender-free computation) whose result comes back from the ``yield``. :class:`JobOperator`
runs it: ``execute`` (scripts, background mode) steps through it synchronously, ``invoke`` (the
UI) as a modal operator on a timer, with Work in a worker thread so the UI stays live: the view
can be turned, panned and zoomed meanwhile (:data:`NAVIGATION`), other input waits, and Esc
stops the job at once, even during a Work (whose thread then ends on its own, its result
dropped). Whatever the job changed is recorded in a :class:`Backup`, which is discarded on
success and restored on an error or a cancel. An :class:`animcollage.errors.InputWarning` raised
meanwhile (in the worker thread too) is reported as a warning of the operator when it ends; an
internal error is one line in the report and its traceback on stderr.
"""

import contextlib
import sys
import threading
import time
import traceback
from concurrent.futures import Future

import bpy

from . import collages
from .. import animcollage

SUFFIX = " (previous)"


class Work:
    """``fn(*args, **kwargs)``, to run away from Blender's main thread (it must not touch bpy)."""

    def __init__(self, fn, *args, **kwargs):
        self.fn, self.args, self.kwargs = fn, args, kwargs

    def __call__(self):
        return self.fn(*self.args, **self.kwargs)

    def start(self) -> Future:
        """Run in a thread of its own (so that one abandoned by Esc holds up no later job); its Future."""
        future = Future()

        def run():
            try:
                future.set_result(self())
            except BaseException as e:
                future.set_exception(e)

        threading.Thread(target=run, name="animcollage", daemon=True).start()
        return future


NAVIGATION = {'MOUSEMOVE', 'INBETWEEN_MOUSEMOVE', 'MIDDLEMOUSE', 'WHEELUPMOUSE', 'WHEELDOWNMOUSE', 'WHEELINMOUSE',
              'WHEELOUTMOUSE', 'TRACKPADPAN', 'TRACKPADZOOM', 'MOUSEROTATE', 'MOUSESMARTZOOM', 'NDOF_MOTION',
              'LEFT_SHIFT', 'RIGHT_SHIFT', 'LEFT_CTRL', 'RIGHT_CTRL', 'LEFT_ALT', 'RIGHT_ALT',
              *(f"NUMPAD_{key}" for key in ("0", "1", "2", "3", "4", "5", "6", "7", "8", "9", "PERIOD", "PLUSKEY",
                                             "MINUS", "SLASH"))}
"""Event types a running job lets through to Blender: turning, panning and zooming the view."""
_cancel = threading.Event()
_running = []
"""The operators whose job runs now (from its start to its end, a restore of the scene included)."""
listeners = []
"""Callables ``(operator idname, fraction, text)`` told of every progress step (a test can cancel from one)."""


def busy() -> bool:
    """Whether a job is running (so a property update must not start another)."""
    return bool(_running)


def request_cancel():
    """Ask the running job to stop at its next step and put the scene back (what Esc does)."""
    _cancel.set()


class _Cancelled(Exception):
    pass


def _save(group):
    """A PropertyGroup's values as a dict (collections as lists of dicts, ID pointers as references)."""
    values = {}
    for prop in group.bl_rna.properties:
        key = prop.identifier
        if key == "rna_type" or (prop.type == 'ENUM' and not prop.enum_items):
            continue  # a dynamic enum (a UI choice; its items callback may be costly)
        if prop.type == 'COLLECTION':
            values[key] = [_save(item) for item in getattr(group, key)]
        elif not prop.is_readonly:
            value = getattr(group, key)
            values[key] = tuple(value) if getattr(prop, "is_array", False) else value
    return values


def _load(group, values):
    for key, value in values.items():
        if isinstance(value, list):
            items = getattr(group, key)
            items.clear()
            for item in value:
                _load(items.add(), item)
        else:
            try:
                setattr(group, key, value)
            except (TypeError, ValueError):  # e.g. a dynamic enum whose item is gone
                pass


def _remove(idblock):
    try:
        if isinstance(idblock, bpy.types.Collection):
            collages.remove_tree(idblock)
        elif isinstance(idblock, bpy.types.Object):
            collages.remove_objects([idblock])
        else:  # a material, world, camera, node group…
            idblock.user_clear()
            kind = "node_group" if isinstance(idblock, bpy.types.NodeTree) else idblock.bl_rna.identifier.lower()
            getattr(bpy.data, kind + "s").remove(idblock)
    except ReferenceError:  # already removed with its collection
        pass


class Backup:
    """What a job changed in ``scene``, to undo it: the settings, the frame range, replaced and new data-blocks."""

    def __init__(self, scene):
        self.scene = scene
        self.settings = _save(scene.animcollage)
        self.frames = (scene.frame_start, scene.frame_end, scene.frame_current)
        self._aside = []  # (data-block, [(member, name)], parent collections)
        self._new = []
        self._changed = []  # (struct, attribute, value before)

    def set_aside(self, idblock):
        """Take an object, or a collection with all it holds, out of the scene (renamed with :data:`SUFFIX`)."""
        if isinstance(idblock, bpy.types.Collection):
            parents = [c for c in (self.scene.collection, *bpy.data.collections) if idblock.name in c.children]
            for parent in parents:
                parent.children.unlink(idblock)
            objects = list(idblock.all_objects)
            members = [idblock, *idblock.children_recursive, *objects]
        else:
            parents = list(idblock.users_collection)
            for parent in parents:
                parent.objects.unlink(idblock)
            objects = [idblock]
            members = [idblock]
        members += {o.data.as_pointer(): o.data for o in objects if o.data is not None}.values()  # meshes too
        names = [(m, m.name) for m in members]
        for member, name in names:
            member.name = name + SUFFIX
        self._aside.append((idblock, names, parents))

    def track(self, idblock):
        """Note a data-block the job made (removed again by :meth:`restore`)."""
        self._new.append(idblock)

    def change(self, struct, attribute, value):
        """Set ``struct.attribute`` (e.g. an object's ``hide_render``) to ``value``; :meth:`restore` sets it back."""
        self._changed.append((struct, attribute, getattr(struct, attribute)))
        setattr(struct, attribute, value)

    def restore(self):
        """Remove what the job made, put back what it set aside and what it changed, reset the settings and frames."""
        for struct, attribute, value in reversed(self._changed):
            setattr(struct, attribute, value)
        for idblock in reversed(self._new):
            _remove(idblock)
        for idblock, names, parents in reversed(self._aside):
            for member, name in names:
                member.name = name
            for parent in parents:
                (parent.children if isinstance(idblock, bpy.types.Collection) else parent.objects).link(idblock)
        _load(self.scene.animcollage, self.settings)
        start, end, frame = self.frames
        self.scene.frame_start, self.scene.frame_end = start, end
        self.scene.frame_set(frame)
        self._new, self._aside, self._changed = [], [], []

    def discard(self):
        """Keep the job's changes: delete what it set aside."""
        for idblock, _, _ in self._aside:
            _remove(idblock)
        self._new, self._aside, self._changed = [], [], []


class JobOperator:
    """Mixin for operators whose ``run(self, job)`` is a job generator (see the module docstring).

    ``job`` is what :meth:`make_job` returns (by default the :class:`Backup` of the scene). The
    generator's return value, a short sentence, is reported when it ends, after one warning line
    per distinct warning the job raised.
    """

    bl_options = {'REGISTER', 'UNDO'}

    def make_job(self, context, backup):
        return backup

    # ----------------------------------------------------------------- entry points
    def execute(self, context):
        self._start(context, threaded=False)
        while True:
            result = self._step(context)
            if result is not None:
                return result

    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        self._start(context, threaded=True)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.02, window=context.window)
        wm.modal_handler_add(self)
        return {'RUNNING_MODAL'}

    def modal(self, context, event):
        if event.type == 'ESC' and event.value == 'PRESS':
            request_cancel()
            self._status(context, f"{self.bl_label}: cancelling…")
            return {'RUNNING_MODAL'}  # stopped at the next timer step, once the status shows
        if event.type in NAVIGATION:
            return {'PASS_THROUGH'}
        if event.type != 'TIMER':
            return {'RUNNING_MODAL'}  # the scene stays as the job expects it until it ends
        deadline = time.perf_counter() + 0.05
        while True:
            result = self._step(context)
            if result is not None:
                return result
            if self._future is not None or time.perf_counter() > deadline:
                return {'RUNNING_MODAL'}

    # ----------------------------------------------------------------- machinery
    def _start(self, context, threaded):
        _cancel.clear()
        _running.append(self)
        self._threaded, self._timer, self._future, self._printed = threaded, None, None, None
        self._backup = Backup(context.scene)
        self._gen = self.run(self.make_job(context, self._backup))
        self._warnings = []
        self._listening = contextlib.ExitStack()
        self._listening.enter_context(animcollage.errors.input_warnings(self._warnings.append))
        if not bpy.app.background:
            context.window_manager.progress_begin(0.0, 1.0)

    def _step(self, context):
        """Advance the job by one yield; the operator's result once it has ended, else None."""
        try:
            if _cancel.is_set():
                raise _Cancelled
            if self._future is not None:
                if not self._future.done():
                    return None
                future, self._future = self._future, None
                error = future.exception()
                item = self._gen.throw(error) if error is not None else self._gen.send(future.result())
            else:
                item = self._gen.send(None)
            if isinstance(item, Work):
                if self._threaded:
                    self._future = item.start()
                else:
                    self._future = Future()
                    try:
                        self._future.set_result(item())
                    except Exception as e:
                        self._future.set_exception(e)
            else:
                self._progress(context, *item)
            return None
        except StopIteration as stop:
            return self._end(context, {'INFO'}, stop.value or "done", restore=False)
        except _Cancelled:
            self._gen.close()
            return self._end(context, {'WARNING'}, "cancelled; the scene is as it was", restore=True)
        except animcollage.InputError as e:
            return self._end(context, {'ERROR'}, str(e), restore=True)
        except Exception as e:  # a bug: one line for the artist, the traceback for a bug report, the scene put back
            traceback.print_exception(type(e), e, e.__traceback__, file=sys.stderr)
            trace = e.__traceback__
            while trace.tb_next is not None:
                trace = trace.tb_next
            where = f"{trace.tb_frame.f_code.co_filename.rsplit('/', 1)[-1]}:{trace.tb_lineno}"
            return self._end(context, {'ERROR'}, f"internal error ({type(e).__name__}: {e} at {where})",
                             restore=True)

    def _progress(self, context, fraction, text):
        for listener in list(listeners):
            listener(self.bl_idname, fraction, text)
        if bpy.app.background:
            if text != self._printed:  # a line when the text changes, not one per frame read
                print(f"{self.bl_label}: {100 * fraction:3.0f}% {text}", flush=True)
                self._printed = text
            return
        context.window_manager.progress_update(fraction)
        self._status(context, f"{self.bl_label}: {text} ({100 * fraction:.0f}%)"
                     + (" - Esc to cancel" if self._threaded else ""))

    @staticmethod
    def _status(context, text):
        """Show ``text`` in the status bar (None: Blender's own again)."""
        if not bpy.app.background and context.workspace is not None:
            context.workspace.status_text_set(text)

    def _end(self, context, level, message, restore):
        try:
            self._backup.restore() if restore else self._backup.discard()
            context.view_layer.update()  # the job's own changes evaluated while it still runs (see reuse.read_cache)
        except Exception as e:
            level, message = {'ERROR'}, f"{message}; the scene could not be fully put back ({e})"
        finally:
            _running.remove(self)
            self._listening.close()
        if self._timer is not None:
            context.window_manager.event_timer_remove(self._timer)
        if not bpy.app.background:
            context.window_manager.progress_end()
        self._status(context, None)
        warned = list(dict.fromkeys(self._warnings))
        for warning in warned:
            self.report({'WARNING'}, f"{self.bl_label}: {warning}")
        if warned and level == {'INFO'}:
            level, message = {'WARNING'}, f"{message} ({len(warned)} warning{'s' * (len(warned) > 1)})"
        self.report(level, f"{self.bl_label}: {message}")
        return {'CANCELLED'} if restore else {'FINISHED'}
