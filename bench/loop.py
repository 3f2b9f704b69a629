"""Benchmark of the panel's edit loop (issue 30), through the installed extension in bpy.

    .venv/bin/python bench/loop.py [--dist /tmp/wt-bench30-dist] [--repeat 3] [--input ../shared/data/horse-gallop] [-k 35]
                                   [--precisions 3,5]

The extension's zip for this machine (built by ``make extension DIST=…`` when ``--dist`` holds
none) is installed as Get Extensions > Install from Disk does (``bpy.ops.extensions.package_install_files``),
with Blender's user folders in a temporary folder, as tests/blender/test_extension.py does. Its
cache folder (add-on preferences) is a temporary copy of the command line's descriptor cache
(``ANIMCOLLAGE_CACHE`` or ~/.cache/animcollage), so the library's descriptors are warm as on an
artist's second day. Then, as an artist clicks the Collage panel (every step is the panel's
operator, ``bpy.ops.animcollage.*``, run to its end: the collage then is at full quality):

- import: File > Import > OBJ Sequence of ``--input`` (it becomes the Source), Patches ``-k`` (Auto off);
- Run All: Segment, Cells, Match, Bake;
- stiffness -> Bake: a new Stiffness (``offset`` with Auto off: 2.0 %, 2.5 %, 3.0 %, … of the source's
  bounding-box diagonal, one value per repeat; the default is 1.5 %), then Bake;
- tag out -> Match + Bake: one shape tag left out in the Shapes panel (``toggle_tag``; per repeat
  another tag, of those the collage uses the one on the fewest library shapes first; the last tag
  left out is put back, untimed, first), then Match, then Bake.

The first table: per step its seconds (the median of ``--repeat`` runs; Run All and the import
run once), the seconds of its Match and Bake, the cells whose fit changed (shape or placement;
after a new Stiffness every cage is new) and those of them that got another shape (medians), and the goal of the issue (``!`` on a miss):
stiffness -> Bake <= 3 s, tag out -> Match + Bake <= 5 s (the issue measured 15.0 s and 17.1 s, and
Run All 19.3 s).

The second table: where the time of the operators goes (the median over the repeats of each
row), from timers wrapped around the functions of the installed extension (its core and its
Blender layer) that do the work; each timer counts its own time, not that of the timers it
calls (so the rows add up). ``main s`` is time on Blender's main thread; ``workers s`` is time in
the animate stage's worker threads (one per core: ``animcollage.parallel.map_cells`` runs threads
inside Blender), summed over the threads, so it can exceed the wall time of the animate step
(the ``animate (wall, main thread waits)`` row); ``share`` is a row's part of the operator's wall
time, worker rows scaled by the animate step's wall over the workers' sum. The rows:

- read the source: frame changes and evaluated meshes of the Source, every frame (``scene_io.read_steps``;
  a frame change also evaluates the baked collage);
- pipeline (intake), digests: the core pipeline made from the scene (weld, clean), the keys of the cells'
  in-memory cache and of the parts (``operators.reuse``) (the cells themselves are built only by the first stage that needs them);
- segment, build cells: the core's stages;
- match: ``fit.fit_cells``, its main thread's wait for its workers, and in the workers: the library's descriptors
  (cached), each cell's descriptors at its representative frames and the ranking (``match_cell``), the quality
  grids, ``fit_shape`` with the shape and cell models, ``fit_quality`` per candidate, the chosen shape placed
  and conformed (``fit.place``), its ``volume_iou``;
- place (fit -> vertices): the panel keeps only a fit's matrix, so Bake places each shape in its cell again
  (``fit.place`` from ``collage.animate_parts``, conform included);
- bounds: the parts' bounding boxes over the frames (``Part.bounds``, the shape's hull carried by MVC) in
  worker threads after the animate stage (``stages._animated``; their MVC is under "shape MVC");
- cage building (offset_cage), cage MVC (surface_following: the cage following its cell), shape MVC
  (mean_value_coordinates: the shape's probes and hull in its cage), IoU (part_iou and its probes),
  rest of animate_part (rigid fit, kept share, volumes): the animate stage per cell (``collage.animate_part``);
- objects: the cage objects with a shape key per frame (``scene_io.animation_to_object``), the viewport meshes
  (decimate, ``bake._viewport_copy``), looks (``materials.assign``), the rest of ``bake.add_part``;
- binding: ``bpy.ops.object.meshdeform_bind`` (Surface Deform on sheets) per part, with the bind fallbacks
  (``bake.bind``'s own time) and the frame changes to each reference frame (``bake.bind_parts``);
- old collage aside and deleted (``jobs.Backup``), framing (``render.frame_subject``, ``bake.collage_points``);
- untimed rest: the operator's wall time less all the above.

With ``--precisions``, the Bake once more at each MeshDeform precision given (the panel's Precision): its
seconds and those of ``meshdeform_bind``.

The machine is shared while benchmarks run: read the medians.
"""

import argparse
import collections
import contextlib
import functools
import importlib
import io
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"
CORE = ("animcollage.pipeline", "animcollage.fit.stage", "animcollage.fit.descriptor", "animcollage.fit.match",
        "animcollage.fit.choose", "animcollage.fit.register", "animcollage.fit.conform", "animcollage.animate.collage",
        "animcollage.animate.cage", "animcollage.animate.mvc")
"""The installed core's modules this bench times or reads (in the extension's package: bl_ext.<repo>.animcollage.…);
a timed function is wrapped in every one of them that holds it, as each module calls its own name."""
GOALS = {"stiffness -> Bake": 3.0, "tag out -> Match + Bake": 5.0}
"""Seconds (issue 30) of the loop's steps, at full quality."""
ISSUE = {"Run All": 19.3, "stiffness -> Bake": 15.0, "tag out -> Match + Bake": 17.1}
"""What the issue measured."""
STIFFNESS = (0.020, 0.025, 0.030, 0.035, 0.040)
"""Stiffness (cage offset) of each repeat, a share of the source's bounding-box diagonal (the default is 0.015)."""

HOME = tempfile.mkdtemp(prefix="animcollage-bench-loop-")
for _kind in ("RESOURCES", "CONFIG", "SCRIPTS", "EXTENSIONS", "DATAFILES"):  # before bpy is first imported
    os.environ[f"BLENDER_USER_{_kind}"] = os.path.join(HOME, _kind.lower())


# ----------------------------------------------------------------------------- timers

class Timers:
    """Self time of wrapped functions by category: per thread, a call's time less that of the wrapped calls it makes."""

    def __init__(self):
        self.main = threading.main_thread()
        self.seconds = collections.defaultdict(float)  # (category, "main" or "workers") -> seconds
        self._local = threading.local()
        self._lock = threading.Lock()

    def _stack(self):
        if not hasattr(self._local, "stack"):
            self._local.stack = []
        return self._local.stack

    def _enter(self):
        self._stack().append(0.0)  # time of the wrapped calls made from this one
        return time.perf_counter()

    def _leave(self, category, start):
        elapsed = time.perf_counter() - start
        inner = self._stack().pop()
        if self._stack():
            self._stack()[-1] += elapsed
        where = "main" if threading.current_thread() is self.main else "workers"
        with self._lock:
            self.seconds[category, where] += elapsed - inner

    def wrap(self, owner, name, category):
        """Time ``owner.name`` (a module's function, a class's method) under ``category``."""
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            start = self._enter()
            try:
                return original(*args, **kwargs)
            finally:
                self._leave(category, start)

        setattr(owner, name, timed)

    def wrap_generator(self, owner, name, category):
        """Time the steps of generator function ``owner.name`` (its time between its yields) under ``category``."""
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            start = self._enter()
            try:
                steps = original(*args, **kwargs)
            finally:
                self._leave(category, start)
            sent = None
            try:
                while True:
                    start = self._enter()
                    try:
                        item = steps.send(sent)
                    except StopIteration as stop:
                        return stop.value
                    finally:
                        self._leave(category, start)
                    sent = yield item
            finally:
                start = self._enter()
                try:
                    steps.close()
                finally:
                    self._leave(category, start)

        setattr(owner, name, timed)

    def take(self):
        """The seconds counted since the last take, and start again."""
        seconds, self.seconds = dict(self.seconds), collections.defaultdict(float)
        return seconds


ANIMATE_WALL = "animate (wall, main thread waits)"
MATCH_WALL = "match (wall of fit_cells, main waits)"
WAITS = {"match": MATCH_WALL, "animate": ANIMATE_WALL}
"""Per stage that runs its cells in worker threads, the row of the main thread's wait for them."""
ROWS = (("read the source", None), ("pipeline (intake)", None), ("digests (cells, part keys)", None), ("segment", None),
        ("build cells", None), (MATCH_WALL, None), ("match: library descriptors", None),
        ("match: cell descriptors, ranking (match_cell)", "match"), ("match: quality grids", "match"),
        ("match: fit_shape, models", "match"), ("match: fit_quality", "match"), ("match: volume_iou", "match"),
        ("match: rest of fit_cells", "match"), ("match: place (conform)", "match"),
        (ANIMATE_WALL, None), ("bounds (wall, main thread waits)", None), ("place (fit -> vertices)", "animate"), ("cage building (offset_cage)", "animate"),
        ("cage MVC (surface_following)", "animate"), ("shape MVC (mean_value_coordinates)", "animate"),
        ("IoU (part_iou, probes)", "animate"), ("rest of animate_part", "animate"),
        ("objects: cages' shape keys", None), ("objects: viewport meshes", None), ("objects: looks", None),
        ("objects: rest of add_part", None), ("binding: meshdeform_bind", None), ("binding: fallbacks, bind()", None),
        ("binding: frame changes", None), ("old collage aside, deleted", None), ("framing", None))
"""The rows of the split: (row, the stage whose worker threads it runs in, if it does)."""


def instrument(installed, timers):
    """Wrap the installed extension's functions that do the operators' work (see the module docstring)."""
    load = installed.load
    bake = load("operators.bake")
    scene_io, materials, render, jobs, collages = (load(f"operators.{m}") for m in
                                                   ("scene_io", "materials", "render", "jobs", "collages"))
    core = [load(name) for name in CORE]

    def wrap_core(name, category):
        function = next(getattr(m, name) for m in core if hasattr(m, name))
        for module in core:
            if getattr(module, name, None) is function:
                timers.wrap(module, name, category)

    timers.wrap_generator(scene_io, "read_steps", "read the source")
    timers.wrap(load("animcollage.pipeline").Pipeline, "__init__", "pipeline (intake)")
    timers.wrap(load("operators.reuse"), "digest", "digests (cells, part keys)")
    for name, category in (("segment", "segment"), ("build_cells", "build cells"), ("fit_cells", MATCH_WALL),
                           ("cached_descriptor", "match: library descriptors"),
                           ("match_cell", "match: cell descriptors, ranking (match_cell)"),
                           ("representative_frames", "match: cell descriptors, ranking (match_cell)"),
                           ("_quality_grids", "match: quality grids"), ("fit_shape", "match: fit_shape, models"),
                           ("_shape_model", "match: fit_shape, models"), ("_cell_model", "match: fit_shape, models"),
                           ("fit_quality", "match: fit_quality"), ("volume_iou", "match: volume_iou"),
                           ("assign_with_variety", "match: rest of fit_cells"), ("animate_parts", ANIMATE_WALL),
                           ("animate_part", "rest of animate_part"), ("offset_cage", "cage building (offset_cage)"),
                           ("surface_following", "cage MVC (surface_following)"),
                           ("mean_value_coordinates", "shape MVC (mean_value_coordinates)"),
                           ("part_iou", "IoU (part_iou, probes)"), ("_interior_points", "IoU (part_iou, probes)")):
        wrap_core(name, category)
    fit_stage, collage = load("animcollage.fit.stage"), load("animcollage.animate.collage")
    timers.wrap(fit_stage, "place", "match: place (conform)")  # place in the match stage and in animate apart
    timers.wrap(collage, "place", "place (fit -> vertices)")
    timers.wrap(scene_io, "animation_to_object", "objects: cages' shape keys")
    timers.wrap(bake, "_viewport_copy", "objects: viewport meshes")
    timers.wrap(materials, "assign", "objects: looks")
    timers.wrap(bake, "add_part", "objects: rest of add_part")
    timers.wrap(bake, "_bind_modifier", "binding: meshdeform_bind")
    timers.wrap(bake, "bind", "binding: fallbacks, bind()")
    timers.wrap(load("operators.stages"), "_animated", "bounds (wall, main thread waits)")  # less animate_parts
    timers.wrap_generator(bake, "bind_parts", "binding: frame changes")
    for name in ("set_aside", "discard", "restore"):
        timers.wrap(jobs.Backup, name, "old collage aside, deleted")
    timers.wrap(collages, "remove_collage", "old collage aside, deleted")
    timers.wrap(render, "frame_subject", "framing")
    timers.wrap(collages, "collage_points", "framing")


def split(seconds, wall):
    """{(row, stage): (main s, workers s, share of ``wall``)} of one operator run's timers, with "untimed rest".

    The worker threads' time of a stage is what they did while the main thread waited (its row of :data:`WAITS`):
    their rows share that wait's time by their seconds, and the wait row itself gets no share.
    """
    get = lambda row, where: seconds.get((row, where), 0.0)  # noqa: E731
    worker_sum = {stage: sum(get(r, "workers") for r, st in ROWS if st == stage) for stage in WAITS}
    rows = {}
    for row, stage in ROWS:
        main, work = get(row, "main"), get(row, "workers")
        scale = get(WAITS[stage], "main") / worker_sum[stage] if stage is not None and worker_sum[stage] else 0.0
        share = 0.0 if row in WAITS.values() else (main + work * scale) / wall
        rows[row, stage] = (main, work, share)
    timed = sum(v for (_, where), v in seconds.items() if where == "main")
    rows["untimed rest", None] = (wall - timed, 0.0, (wall - timed) / wall)
    return rows


# ----------------------------------------------------------------------------- the extension

def this_zip(dist: Path):
    """The extension zip for this machine in ``dist``, built there by ``make extension`` when missing."""
    from bl_pkg.cli.blender_ext import platform_from_this_system
    import tomllib

    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    path = dist / f"{manifest['id']}-{manifest['version']}-{platform_from_this_system().replace('-', '_')}.zip"
    if not path.exists():
        subprocess.run(["make", "--no-print-directory", "extension", f"DIST={dist}"], cwd=ROOT, check=True,
                       stdout=subprocess.DEVNULL)
    return path, manifest["id"]


def install(zip_path, ext_id, cache):
    """Install and enable ``zip_path`` in a new user repository; its cache folder ``cache``. A namespace with
    ``module`` and ``load(name)``."""
    import bpy
    from types import SimpleNamespace

    prefs = bpy.context.preferences
    repo = prefs.extensions.repos.new(name="animcollage bench", module="animcollage_bench",
                                      custom_directory=str(Path(HOME, "repo")))
    module = f"bl_ext.{repo.module}.{ext_id}"
    result = bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo=repo.module, enable_on_install=True)
    if result != {'FINISHED'} or module not in prefs.addons:
        sys.exit(f"error: {zip_path} did not install and enable ({sorted(prefs.addons.keys())})")
    prefs.addons[module].preferences.cache_folder = str(cache)
    return SimpleNamespace(module=module, load=lambda name: importlib.import_module(f"{module}.{name}"))


def run(timers, operator, **kwargs):
    """Run ``bpy.ops.animcollage.<operator>`` to its end: (wall seconds, the timers' seconds)."""
    import bpy

    timers.take()
    with contextlib.redirect_stdout(io.StringIO()):  # the operators' progress lines (background mode)
        start = time.perf_counter()
        result = getattr(bpy.ops.animcollage, operator)(**kwargs)
        wall = time.perf_counter() - start
    if result != {'FINISHED'}:
        sys.exit(f"error: animcollage.{operator} returned {result}")
    return wall, timers.take()


def used_tags(scene, installed):
    """Tags of the shapes the collage uses, those on the fewest library shapes first."""
    shapes = installed.load("operators.shapes")
    library = shapes.library(scene.animcollage)[0]
    used = {e.shape for e in scene.animcollage.cells}
    tags = {t for s in library if s.name in used for t in s.tags}
    return sorted(tags, key=lambda t: (sum(t in s.tags for s in library), t))


def fmt(value, goal=None):
    return f"{value:.2f}" + ("" if goal is None else (" " if value <= goal else "!"))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dist", type=Path, default=Path("/tmp/wt-bench30-dist"),
                        help="folder of the extension zips (built there when missing; default /tmp/wt-bench30-dist)")
    parser.add_argument("--input", type=Path, default=DATA / "horse-gallop", help="OBJ frame folder (default the horse)")
    parser.add_argument("-k", type=int, default=35, help="patches (default 35)")
    parser.add_argument("--repeat", type=int, default=3, help="runs of each loop step (default 3; at most 5)")
    parser.add_argument("--precisions", default="",
                        help="also Bake once at each of these MeshDeform precisions (comma-separated, e.g. 3,5)")
    parser.add_argument("--json", type=Path, help="also write every run's seconds and split here")
    args = parser.parse_args()
    repeat = max(1, min(args.repeat, len(STIFFNESS)))

    import bpy
    import numpy as np

    cache = Path(HOME, "cache")
    zip_path, ext_id = this_zip(args.dist.resolve())
    start = time.perf_counter()
    installed = install(zip_path, ext_id, cache)
    install_seconds = time.perf_counter() - start
    known = installed.load("animcollage.fit.descriptor").user_cache_dir() / "descriptors"  # copied, never written
    if known.is_dir():
        shutil.copytree(known, cache / "descriptors")
    timers = Timers()
    instrument(installed, timers)

    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    scene = bpy.context.scene
    start = time.perf_counter()
    assert bpy.ops.animcollage.import_obj_sequence(directory=str(args.input)) == {'FINISHED'}
    import_seconds = time.perf_counter() - start
    s = scene.animcollage
    s.auto_k, s.k = False, args.k
    source = installed.load("operators.scene_io").vertex_positions(s.source.data, s.source.matrix_world)
    diagonal = float(np.linalg.norm(np.ptp(source, axis=0)))
    print(f"{args.input.name}: {len(s.source.data.vertices)} vertices, {scene.frame_end - scene.frame_start + 1} "
          f"frames, k={args.k}; extension installed in {install_seconds:.1f} s, imported in {import_seconds:.1f} s; "
          f"{len(list((cache / 'descriptors').glob('*.npy')))} cached descriptors", flush=True)

    runs = collections.defaultdict(list)  # step -> [(wall, {operator: (wall, seconds)})]
    changed = collections.defaultdict(list)  # step -> [cells whose fit (shape or placement) changed, per run]
    reshaped = collections.defaultdict(list)  # step -> [cells that got another shape, per run]
    wall, seconds = run(timers, "run_all")
    runs["Run All"].append((wall, {"run_all": (wall, seconds)}))
    print(f"Run All: {wall:.2f} s, {len(s.cells)} cells", flush=True)
    tags = used_tags(scene, installed)
    left_out = None
    for i in range(repeat):
        s.auto_offset, s.offset = False, STIFFNESS[i] * diagonal
        wall, seconds = run(timers, "bake")
        runs["stiffness -> Bake"].append((wall, {"bake": (wall, seconds)}))
        print(f"stiffness {100 * STIFFNESS[i]:.1f} % of the diagonal -> Bake: {wall:.2f} s", flush=True)
    for i in range(repeat):
        if left_out is not None:
            assert bpy.ops.animcollage.toggle_tag(tag=left_out) == {'FINISHED'}  # back in, untimed
        left_out = tags[i % len(tags)]
        before = {e.cell: (e.shape, tuple(e.matrix)) for e in s.cells}
        start = time.perf_counter()
        assert bpy.ops.animcollage.toggle_tag(tag=left_out) == {'FINISHED'}
        match = run(timers, "match")
        changed["tag out -> Match + Bake"].append(sum(before.get(e.cell) != (e.shape, tuple(e.matrix))
                                                      for e in s.cells))
        reshaped["tag out -> Match + Bake"].append(sum(before.get(e.cell, ("",))[0] != e.shape for e in s.cells))
        baked = run(timers, "bake")
        wall = time.perf_counter() - start
        runs["tag out -> Match + Bake"].append((wall, {"match": match, "bake": baked}))
        print(f"tag {left_out!r} out -> Match {match[0]:.2f} s + Bake {baked[0]:.2f} s = {wall:.2f} s", flush=True)

    changed["stiffness -> Bake"] = [len(s.cells)] * repeat  # every cage is made anew at the new offset
    reshaped["stiffness -> Bake"] = [0] * repeat
    print("\n| step | runs | seconds | Match s | Bake s | cells refitted / reshaped | goal | issue measured |\n"
          "|---|---:|---:|---:|---:|---:|---:|---:|")
    for step, done in runs.items():
        median = statistics.median(w for w, _ in done)
        ops = {op: statistics.median(r[op][0] for _, r in done) for op in done[0][1]}
        print(f"| {step} | {len(done)} | {fmt(median, GOALS.get(step))} | "
              f"{fmt(ops['match']) if 'match' in ops else '-'} | {fmt(ops['bake']) if 'bake' in ops else '-'} | "
              f"{'/'.join(str(statistics.median(x[step])) for x in (changed, reshaped)) if step in changed else '-'}"
              f" of {len(s.cells)} | {GOALS.get(step, '-')} | {ISSUE.get(step, '-')} |")

    columns = [("Run All", "run_all"), ("stiffness -> Bake", "bake"), ("tag out -> Match + Bake", "match"),
               ("tag out -> Match + Bake", "bake")]
    splits = {}
    for step, op in columns:
        per_run = [split(r[op][1], r[op][0]) for _, r in runs[step]]
        walls = [r[op][0] for _, r in runs[step]]
        splits[step, op] = ({row: tuple(statistics.median(p[row][j] for p in per_run) for j in range(3))
                             for row in per_run[0]}, statistics.median(walls))
    head = " | ".join(f"{step.split(' ->')[0]}: {op} main s / workers s / share" for step, op in columns)
    print(f"\nWhere the time goes (medians over the runs; seconds on the main thread / in the worker threads, "
          f"summed / share of the operator's wall time):\n\n| row | {head} |\n|---|" + "---:|" * len(columns))
    for row, stage in (*ROWS, ("untimed rest", None)):
        cells = []
        for key in columns:
            main_s, work_s, share = splits[key][0][row, stage]
            cells.append("-" if max(main_s, work_s) < 0.005 else
                         f"{main_s:.2f} / {work_s:.2f} / {100 * share:.0f} %")
        print(f"| {row} | " + " | ".join(cells) + " |")
    print("| operator wall time | " + " | ".join(f"{splits[key][1]:.2f}" for key in columns) + " |")
    print(f"\n'!' marks a missed goal: stiffness -> Bake <= {GOALS['stiffness -> Bake']} s, "
          f"tag out -> Match + Bake <= {GOALS['tag out -> Match + Bake']} s. Machine shared with other work.")
    sweep = [int(p) for p in args.precisions.split(",") if p]
    if sweep:
        print("\nBake at other MeshDeform precisions (the panel's Precision; the default is "
              f"{installed.load('operators.preferences').get().precision}), once each:\n\n"
              "| precision | Bake s | meshdeform_bind s | parts bound |\n|---:|---:|---:|---:|")
        for precision in sweep:
            s.precision = precision
            wall, seconds = run(timers, "bake")
            print(f"| {precision} | {wall:.2f} | {seconds.get(('binding: meshdeform_bind', 'main'), 0.0):.2f} | "
                  f"{len(s.cells)} |", flush=True)
        s.precision = 0
    if args.json:
        args.json.write_text(json.dumps({step: [(w, {op: (ow, {f"{c}|{where}": v for (c, where), v in sec.items()})
                                                     for op, (ow, sec) in r.items()}) for w, r in done]
                                         for step, done in runs.items()}, indent=1))
    bpy.ops.preferences.addon_disable(module=installed.module)
    shutil.rmtree(HOME, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
