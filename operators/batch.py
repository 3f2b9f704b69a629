"""Headless batch bakes: one object of a .blend, or a JSON job list of inputs × styles.

Run as ``blender -c animcollage batch JOBS.json`` with the extension installed, or through
``animcollage_batch.py`` (see its docstring for the command lines). A job is an
input (an object in a .blend, or an animation file or folder the core reads) and a style (the
pipeline's options); each job writes ``<output>/<input>-<style>.blend`` (and a PNG when the style
asks to render). A failing job is reported with one ``error:`` line and the others still run.
"""

import json
import sys
import time
from pathlib import Path

import bpy

from .. import animcollage
from . import bake, bake_file, collages, render, scene_io


def bake_job(source, style, output, render_png=None):
    """Run the pipeline for one input and one style and write the .blend ``output``.

    Parameters
    ----------
    source : dict
        ``{"blend": FILE, "object": NAME}`` for a mesh object of a .blend (shape keys, caches,
        armatures: whatever it plays), ``{"path": SCENE_FILE, "object": NAME}`` for a mesh of a
        scene file baked into a new .blend (.blend, .fbx, .glb/.gltf, .abc, .usd…, through Blender's
        importers; ``object`` optional when only one mesh moves), or ``{"path": INPUT, "base": MESH.obj}``
        for an animation the core reads (OBJ folder, .npz, .pc2/.mdd with base; Y-up).
        Any of them may add ``"segmentation": SEG.npz``: its labels are used instead of segmenting
        (``k`` is then unused).
    style : dict
        Settings by name (``k``, ``shapes``, ``shapes_dir``, ``offset``, ``samples``, ``seed``,
        ``precision``, ``viewport_vertices``, …; see :class:`animcollage.Settings`), ``render_frame``,
        and the ``name`` that error messages give it.
    output : Path
        The .blend to write; with ``render_png`` also a still of ``render_frame`` (default 1).

    Returns
    -------
    dict
        Seconds per stage (``segment``, ``cells``, ``fit``, ``animate``, ``bake``) and ``parts``.

    A .blend input is opened, the object's collage is added beside it (the object, and every other
    collage of the file, are not changed) and the result is saved as ``output``; the input file is
    never written. Any other input is baked into a new .blend as ``bake`` does
    (:func:`bake_file.bake_input`).
    """
    style = dict(style)
    frame = style.pop("render_frame", 1)
    where = f"style {style.pop('name')!r}" if "name" in style else "style"
    settings = animcollage.Settings.from_mapping(style, where)
    if isinstance(frame, bool) or not isinstance(frame, int):
        raise animcollage.InputError(f"{where}: render_frame must be a whole number, got {frame!r}")
    if "blend" in source:
        return _bake_beside(source, settings, output, render_png, frame)
    collage = bake_file.bake_input(source["path"], output, settings, object_name=source.get("object"),
                                   base=source.get("base"), segmentation=source.get("segmentation"),
                                   render_png=render_png, render_frame=frame)
    return dict(collage.timings, parts=len(collage.parts))


def _bake_beside(source, settings, output, render_png, frame):
    """:func:`bake_job` of an object of a .blend: its collage baked beside it, the file saved as ``output``."""
    blend = Path(source["blend"])
    if not blend.is_file():
        raise animcollage.InputError(f"{blend}: no such .blend file")
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    obj = bpy.data.objects.get(source.get("object", ""))
    if obj is None:
        raise animcollage.InputError(f"{blend}: no object named {source.get('object')!r}")
    scene = bpy.context.scene
    anim = scene_io.read_object_animation(scene, obj)
    collage, shapes = animcollage.cli.run_pipeline(anim, settings, source.get("segmentation"))
    start = time.perf_counter()
    bake.bake_collage(scene, collage, shapes, precision=settings.precision,
                      viewport_vertices=settings.viewport_vertices, source=obj)
    render.frame_subject(scene, collages.collage_points(scene, obj))
    scene.frame_set(frame)
    bake_file.save_blend(output, copy=True)
    if render_png is not None:
        with animcollage.io.atomic_output(render_png) as tmp:
            render.render_still(scene, tmp, frame)
    return dict(collage.timings, bake=time.perf_counter() - start, parts=len(collage.parts))


def _name(source):
    return source.get("object") or Path(source["path"]).stem


def run_jobs(jobs_path, log=print):
    """Run every input × style of a JSON job list; returns the number of failed jobs.

    The file holds ``{"output": FOLDER, "inputs": [source, …], "styles": [style, …]}`` (see
    :func:`bake_job`; each style has a ``name``, and ``"render": true`` to also write a PNG; a
    style may also be just the name of a named style, ``"fruit+vegetable"``: its choice of
    shapes, :data:`animcollage.library.model.STYLES`). Relative paths are taken from the job file's
    folder. Prints one progress line per job and a summary.
    """
    jobs_path = Path(jobs_path)
    try:
        spec = json.loads(jobs_path.read_text())
        inputs, styles = spec["inputs"], spec["styles"]
        output = jobs_path.parent / spec.get("output", "out")
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise animcollage.InputError(f"{jobs_path}: not a job list ({e})") from None
    if not inputs or not styles:
        raise animcollage.InputError(f"{jobs_path}: needs at least one input and one style")
    named = animcollage.library.model.STYLES
    for i, style in enumerate(styles):
        if isinstance(style, str):
            if style not in named:
                raise animcollage.InputError(f"{jobs_path}: no style named {style!r} (named styles: {', '.join(named)})")
            styles[i] = {"name": style, "shapes": named[style]}
    for source in inputs:
        for key in ("blend", "path", "base", "segmentation"):
            if key in source:
                source[key] = str(jobs_path.parent / source[key])
    jobs = [(source, style) for source in inputs for style in styles]
    failed = 0
    for i, (source, style) in enumerate(jobs, 1):
        style = dict(style)
        style.setdefault("name", f"style{i}")
        name = f"{_name(source)}-{style['name']}"
        png = output / f"{name}.png" if style.pop("render", False) else None
        start = time.perf_counter()
        try:
            result = bake_job(source, style, output / f"{name}.blend", png)
            log(f"[{i}/{len(jobs)}] {name}: ok, {result['parts']} parts in {time.perf_counter() - start:.1f} s "
                f"-> {output / (name + '.blend')}")
        except animcollage.InputError as e:
            failed += 1
            log(f"[{i}/{len(jobs)}] {name}: error: {e}")
        except Exception as e:  # a bug in one job must not stop the others; the summary counts it
            failed += 1
            log(f"[{i}/{len(jobs)}] {name}: error: internal failure ({type(e).__name__}: {e})")
    log(f"batch: {len(jobs) - failed} of {len(jobs)} jobs done, {failed} failed")
    return failed


def main(argv, prog="animcollage_batch.py"):
    """Command line of ``animcollage_batch.py`` (and ``blender -c animcollage batch``, as ``prog``); returns the exit
    code (0, or 2 on bad input / a failed job)."""
    parser = animcollage.cli.Parser(prog=prog, description=__doc__.splitlines()[0])
    parser.add_argument("jobs_file", nargs="?", metavar="JOBS.json", help="JSON job list (inputs × styles)")
    parser.add_argument("--jobs", help="the same as JOBS.json")
    parser.add_argument("--blend", help="the .blend holding the object (default: the file Blender opened)")
    parser.add_argument("--object", help="name of the animated mesh object to bake")
    animcollage.settings.add_arguments(parser, ("k", "shapes", "shapes_dir", "offset", "conform", "samples", "seed",
                                                "representatives", "precision", "viewport_vertices"))
    parser.add_argument("--segmentation", metavar="SEG.npz",
                        help="use these patch labels (face_labels, k) instead of segmenting")
    parser.add_argument("-o", "--output", help="the .blend to write (never the input file)")
    parser.add_argument("--render", help="also render a still to this PNG")
    parser.add_argument("--frame", type=int, default=1, help="frame to render (default 1)")
    try:
        args = parser.parse_args(argv)
        jobs = args.jobs_file or args.jobs
        if jobs:
            return 2 if run_jobs(jobs) else 0
        blend = args.blend or bpy.data.filepath
        if not (args.object and args.output and blend):
            raise animcollage.InputError("give JOBS.json, or --object NAME and -o OUT.blend with a .blend "
                                         "(opened by Blender or --blend FILE)")
        if Path(args.output).resolve() == Path(blend).resolve():
            raise animcollage.InputError(f"{args.output}: would overwrite the input .blend; choose another output")
        names = animcollage.settings.NAMES & set(vars(args))
        style = {name: getattr(args, name) for name in names if getattr(args, name) is not None}
        style["render_frame"] = args.frame
        source = {"blend": blend, "object": args.object}
        if args.segmentation is not None:
            source["segmentation"] = args.segmentation
        result = bake_job(source, style, Path(args.output), args.render)
        print(f"{result['parts']} parts; " + ", ".join(f"{k} {v:.2f} s" for k, v in result.items() if k != "parts")
              + f" -> {args.output}")
        return 0
    except animcollage.InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
