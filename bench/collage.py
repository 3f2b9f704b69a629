"""Benchmark of the whole pipeline and the Blender bake (issues 6, 15 and 30 goals).

    .venv/bin/python bench/collage.py [--cases horse,pdance,horse-sub,pdance-sub,horse-sub2,pdance-long]
                                      [--repeat 1] [--large-repeat N] [--dem-bones horse] [--no-blender]
    .venv/bin/python bench/collage.py --input ../shared/data/horse-gallop -k 35   # one sequence of your own

Each sequence runs in a fresh process (so that its peak memory is its own), ``--repeat`` times
(the medians are printed; the large rows ``--large-repeat`` times): the seconds of each stage (the paper's Table 1 columns: segment,
cells, fit, animate), their sum (``sum``, the goal's "four stages"), the whole run (``total``:
the stages and the pipeline's own work, loading excluded) and the peak memory of the whole run
(``peak GB``, loading included; a subdivided or lengthened proxy is made beforehand and read
from an .npz, like any input): the proportional set size of the process and its forked
workers together, sampled every 0.1 s.

Dem Bones (``py-dem-bones`` 0.13.1: rigid bones, one influence per vertex, 20 iterations, its
default threads; bench/segment.py's run, in its scratch venv, made on first use) segments the
``--dem-bones`` cases at the same k in the same run, after each of their pipeline runs, so that
both see the same load: the second table gives the medians, the stages' sum over Dem Bones'
seconds and the issue 30 goal (<= 0.6 x on the horse).

Then, unless --no-blender, the horse and pdance collages are baked in another fresh process with bpy and
the playback rate is measured as the timeline plays it: frame change plus evaluation of every
part, every frame (median and best of 3 playbacks); with the coverage (share of the input's volume
inside the union of parts) and precision (share of the parts' volume inside the input), mean over
12 frames, in the core output and in Blender's evaluated meshes, both as the viewport shows them
(light viewport meshes) and as renders see them (whole shapes), and the .blend's size.

Last, the cost-growth table (issue 30): the stages' seconds and the peak memory of a larger
input over those of the smaller one (``x time``, ``x memory``), for triangles x1, x4, x16 (the
horse, subdivided once and twice) and frames x1, x5 (pdance, and pdance played forward and back
to 1,005 frames). Goals: no faster than the input grows: at most x5 for x4 triangles (so x25 for
x16) and x6 for x5 frames, time and memory alike.

The cases: the galloping horse (k=35); pdance, 201 frames (k=20), the long proxy; the horse
Loop-subdivided once (67k triangles, k=35), the dense proxy; pdance subdivided once (201
frames, 56k triangles, k=20), long and dense at once (harsher than the goal's 222 frames and 30k
triangles); the two large rows of issue 30: the horse subdivided twice (269k triangles, 48 frames,
k=35) and pdance played forward and back 2.5 times (1,005 frames, 14k triangles, k=20).
Goals (issues 15 and 30, on 2 cores): horse stages <= 6 s and <= 0.6 x Dem Bones; long and
dense runs <= 15 s and <= 1.5 GB; the large rows <= 30 s and <= 2 GB; playback >= 48 fps on the
horse, >= 30 fps on 200 frames. Segmentation quality against Dem Bones is in bench/segment.py.
'!' marks a missed goal. The machine may be shared with other work: say so with the numbers.
"""

import argparse
import json
import math
import pickle
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

from animcollage.animation import MeshAnimation  # noqa: E402
from animcollage.fit.descriptor import user_cache_dir
from animcollage.io import load_animation, write_npz  # noqa: E402
from animcollage.library.catalogue import builtin_shapes
from animcollage.metrics import coverage_precision  # noqa: E402
from animcollage.pipeline import make_collage  # noqa: E402
from animcollage.settings import Settings  # noqa: E402
from bench.extension import blender_module  # noqa: E402
from bench.segment import dem_bones  # noqa: E402

# name: (input, base, k, Loop subdivisions, frames x (played forward and back), seconds goal of the four stages,
#        peak GB goal, playback goal in fps)
CASES = {
    "horse": (DATA / "horse-gallop", None, 35, 0, 1, 6.0, None, 48.0),
    "pdance": (DATA / "pdance" / "pdance.mdd", DATA / "pdance" / "base.obj", 20, 0, 1, 15.0, 1.5, 30.0),
    "horse-sub": (DATA / "horse-gallop", None, 35, 1, 1, 15.0, 1.5, None),
    "pdance-sub": (DATA / "pdance" / "pdance.mdd", DATA / "pdance" / "base.obj", 20, 1, 1, None, None, None),
    "horse-sub2": (DATA / "horse-gallop", None, 35, 2, 1, 30.0, 2.0, None),
    "pdance-long": (DATA / "pdance" / "pdance.mdd", DATA / "pdance" / "base.obj", 20, 0, 5, 30.0, 2.0, None),
}
LARGE = ("horse-sub2", "pdance-long")
"""The two large rows of issue 30 (minutes each: ``--large-repeat``)."""
DEM_BONES_GOAL = 0.6  # the horse's four stages over Dem Bones' segmentation alone, at most
GROWTH = {"triangles": ("horse", "horse-sub", "horse-sub2"), "frames": ("pdance", "pdance-long")}
"""The cost-growth series: cases of the same input, the first the x1 row."""
GROWTH_GOAL = {"triangles": (4, 5), "frames": (5, 6)}
"""Per series (input x, cost x): the most growth of time and memory for that growth of the input, compounded for a
larger one: x4 triangles at most x5, so x16 at most x25 (5 ** 2); x5 frames at most x6."""
MEASURED_FRAMES = 12  # frames (evenly spread) where coverage and precision are measured
PLAYS = 3  # playbacks of the whole timeline; their median and best rate are printed


def subdivided(anim):
    """``anim`` with its mesh Loop-subdivided once (4x the triangles), every frame alike."""
    import trimesh.remesh

    frames = [trimesh.remesh.subdivide_loop(p, anim.faces) for p in anim.positions]
    return MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name=f"{anim.name}-sub", fps=anim.fps)


def played_back(anim, times: int):
    """``anim`` played forward and back (frames 0 … N-1, N-2 … 1, 0, 1 …) to ``times`` x its frames."""
    cycle = list(range(anim.n_frames)) + list(range(anim.n_frames - 2, 0, -1))
    order = [cycle[i % len(cycle)] for i in range(times * anim.n_frames)]
    return MeshAnimation(anim.faces, anim.positions[order], name=f"{anim.name}-x{times}", fps=anim.fps)


def proxy(name):
    """The animation of case ``name``: its input, subdivided and played back as the case says."""
    path, base, _, subdivisions, times = CASES[name][:5]
    anim = load_animation(path, base=base)
    for _ in range(subdivisions):
        anim = subdivided(anim)
    return played_back(anim, times) if times > 1 else anim


def _memory_kb(pid: int) -> int:
    """Proportional set size of process ``pid`` and all its descendants, kB (Linux; 0 once they are gone).

    Proportional: a page shared by the processes (forked workers share their parent's) counts once.
    """
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            total += int(next(line for line in Path(f"/proc/{p}/smaps_rollup").read_text().splitlines()
                              if line.startswith("Pss:")).split()[1])
            todo += [int(c) for t in Path(f"/proc/{p}/task").iterdir() for c in (t / "children").read_text().split()]
        except (OSError, StopIteration, ValueError):
            pass
    return total


def run_pipeline(path, base, k, out):
    """One run: load, the four stages; prints a JSON line, pickles (anim, collage) to ``out``."""
    anim = load_animation(path, base=base)
    start = time.perf_counter()
    # the library's descriptors from the user's cache, as the collage command reads them
    collage = make_collage(anim, builtin_shapes(), Settings(k=k), cache_dir=user_cache_dir())
    total = time.perf_counter() - start
    result = dict(name=anim.name, frames=anim.n_frames, triangles=anim.n_faces, k=k, parts=len(collage.parts),
                  timings=collage.timings, total=total)
    print(json.dumps(result), flush=True)  # the parent stops measuring memory here: the pickling is the bench's own
    with open(out, "wb") as f:
        pickle.dump((anim, collage), f)


def run_bake(pickled):
    """Bake the pickled collage with bpy, play it, measure it; prints a JSON line."""
    import bpy

    bake_file, collages = blender_module("operators.bake_file"), blender_module("operators.collages")
    evaluated_mesh = blender_module("operators.scene_io").evaluated_mesh
    with open(pickled, "rb") as f:
        anim, collage = pickle.load(f)
    frames = np.linspace(0, anim.n_frames - 1, MEASURED_FRAMES).round().astype(int)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.blend"
        start = time.perf_counter()
        bake_file.bake_to_blend(anim, collage, {s.name: s for s in builtin_shapes()}, path)
        bake_seconds = time.perf_counter() - start
        blend_mb = path.stat().st_size / 1e6
    scene = bpy.context.scene
    parts = list(collages.collage_root(bpy.context.scene).objects)
    source = bpy.data.collections[blender_module("operators.names").SOURCE_ANIMATION].objects[0]
    rates = []
    for _ in range(PLAYS):
        start = time.perf_counter()
        for f in range(scene.frame_start, scene.frame_end + 1):
            scene.frame_set(f)
            dg = bpy.context.evaluated_depsgraph_get()
            for o in parts:
                o.evaluated_get(dg).to_mesh()
                o.evaluated_get(dg).to_mesh_clear()
        rates.append(anim.n_frames / (time.perf_counter() - start))
    dg = bpy.context.evaluated_depsgraph_get()
    viewport_vertices = sum(len(o.evaluated_get(dg).data.vertices) for o in parts)

    def measured():
        """Mean coverage and precision of the parts' evaluated meshes over the measured frames."""
        out = []
        for f in frames:
            scene.frame_set(scene.frame_start + int(f))
            dg = bpy.context.evaluated_depsgraph_get()
            v, t = evaluated_mesh(source, dg)
            out.append(coverage_precision(v, t, [evaluated_mesh(o, dg) for o in parts]))
        return np.mean(out, axis=0).tolist()

    viewport = measured()
    with collages.whole_in_viewport(parts):  # as renders see them
        render = measured()
    core = [coverage_precision(anim.positions[f], anim.faces, [(p.positions[f], p.faces) for p in collage.parts])
            for f in frames]
    print(json.dumps(dict(bake_seconds=bake_seconds, fps=float(np.median(rates)), best_fps=max(rates),
                          part_vertices=sum(len(o.data.vertices) for o in parts), viewport_vertices=viewport_vertices,
                          blend_mb=blend_mb, core=np.mean(core, axis=0).tolist(), viewport=viewport, render=render)))


def child(*args):
    """Run this script with ``args`` in a fresh process: its first JSON line, with ``peak_gb``, the most
    memory it and its worker processes held together until it printed that line (sampled every 0.1 s)."""
    with tempfile.TemporaryFile("w+") as err:
        run = subprocess.Popen([sys.executable, __file__, *map(str, args)], stdout=subprocess.PIPE, stderr=err,
                               text=True)
        peak, lines = 0, []
        def read():
            for line in run.stdout:
                lines.append(line)

        reader = threading.Thread(target=read)
        reader.start()
        while run.poll() is None and not any(line.startswith("{") for line in lines):
            peak = max(peak, _memory_kb(run.pid))
            time.sleep(0.1)  # reading the page tables costs: more often would slow the run measured
        reader.join()
        if run.wait():
            err.seek(0)
            sys.exit(f"{' '.join(map(str, args))} failed:\n{err.read()[-3000:]}")
    result = json.loads(next(line for line in lines if line.startswith("{")))
    return dict(result, peak_gb=peak / 1e6)


def mark(value, goal, at_most=True):
    if goal is None:
        return f"{value:.2f}  "
    return f"{value:.2f}" + ("  " if (value <= goal if at_most else value >= goal) else " !")


def median_run(runs):
    """The medians of pipeline runs ``runs`` (dicts of :func:`run_pipeline` with ``peak_gb``)."""
    first = runs[0]
    return dict(first, timings={k: statistics.median(r["timings"][k] for r in runs) for k in first["timings"]},
                total=statistics.median(r["total"] for r in runs),
                stages=statistics.median(sum(r["timings"].values()) for r in runs),
                peak_gb=statistics.median(r["peak_gb"] for r in runs))


def growth_table(results):
    """Markdown lines of the cost-growth table over the cases of :data:`GROWTH` that ran (their x1 row too)."""
    lines = ["| series | case | frames | triangles | x input | stages s | x time | peak GB | x memory | goal |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for series, names in GROWTH.items():
        ran = [n for n in names if n in results]
        if names[0] not in ran or len(ran) < 2:
            continue
        one = results[names[0]]
        size = lambda r: r[series]  # noqa: E731
        for name in ran:
            r = results[name]
            grow = size(r) / size(one)
            step, most = GROWTH_GOAL[series]
            goal = most ** (math.log(grow) / math.log(step)) if name != names[0] else None
            limit = "-" if goal is None else f"<= x{goal:.0f}"
            time_x, memory_x = r["stages"] / one["stages"], r["peak_gb"] / one["peak_gb"]
            lines.append(f"| {series} | {name} | {r['frames']} | {r['triangles']} | x{grow:.0f} | {r['stages']:.2f} | "
                         f"x{mark(time_x, goal).rstrip()} | {r['peak_gb']:.2f} | x{mark(memory_x, goal).rstrip()} | "
                         f"{limit} |")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--input", help="a sequence of your own instead of the cases (folder, .npz, .pc2/.mdd)")
    ap.add_argument("--base", help="base OBJ of a .pc2/.mdd --input")
    ap.add_argument("-k", type=int, default=35, help="patches for --input (default 35)")
    ap.add_argument("--repeat", type=int, default=1, help="fresh runs of each case; medians printed (default 1)")
    ap.add_argument("--large-repeat", type=int, help=f"runs of the large rows ({', '.join(LARGE)}; default --repeat)")
    ap.add_argument("--dem-bones", default="horse",
                    help="comma-separated cases Dem Bones segments too, in the same run (default horse; '' for none)")
    ap.add_argument("--dem-bones-venv", type=Path, default=Path("/tmp/dembones-venv"),
                    help="scratch venv with py-dem-bones (made on first use; default /tmp/dembones-venv)")
    ap.add_argument("--no-blender", action="store_true", help="no bake and playback")
    ap.add_argument("--pipeline", nargs=4, metavar=("INPUT", "BASE", "K", "OUT"), help=argparse.SUPPRESS)
    ap.add_argument("--bake", metavar="PICKLE", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.pipeline:
        path, base, k, out = args.pipeline
        return run_pipeline(path, None if base == "-" else base, int(k), out)
    if args.bake:
        return run_bake(args.bake)

    if args.input:
        cases = {Path(args.input).stem: (args.input, args.base, args.k, 0, 1, None, None, None)}
    else:
        unknown = set(args.cases.split(",")) - set(CASES)
        if unknown:
            sys.exit(f"error: unknown cases {', '.join(sorted(unknown))} (cases: {', '.join(CASES)})")
        cases = {name: CASES[name] for name in args.cases.split(",")}
    with_dem_bones = set(filter(None, args.dem_bones.split(",")))
    print(f"| {'sequence':<16} | {'frames':>6} | {'triangles':>9} | {'k':>3} | {'segment':>7} | {'cells':>6} | "
          f"{'fit':>6} | {'animate':>7} | {'sum':>7} | {'total':>6} | {'peak GB':>7} |\n"
          f"|{'-' * 18}|{'-' * 7}:|{'-' * 10}:|{'-' * 4}:|{'-' * 8}:|{'-' * 7}:|{'-' * 7}:|{'-' * 8}:|{'-' * 8}:|"
          f"{'-' * 7}:|{'-' * 8}:|", flush=True)
    baked, results, compared = {}, {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (path, base, k, subdivisions, times, goal, memory_goal, fps_goal) in cases.items():
            out = Path(tmp) / f"{name}.pickle"
            anim = None
            if subdivisions or times > 1:  # made here and read back as a file, like any input: the child's memory
                anim = proxy(name)         # is the pipeline's
                path, base = Path(tmp) / f"{name}.npz", None
                write_npz(path, anim)
            runs, dem = [], []
            for _ in range(max(1, args.large_repeat if name in LARGE and args.large_repeat else args.repeat)):
                runs.append(child("--pipeline", path, base or "-", k, out))
                if name in with_dem_bones:  # at once after, on the same machine load
                    anim = anim or load_animation(path, base=base)
                    dem.append(dem_bones(args.dem_bones_venv, anim, k)[1])
            r = results[name] = median_run(runs)
            if dem:
                compared[name] = (r["stages"], statistics.median(dem), len(dem))
            t = r["timings"]
            print(f"| {name:<16} | {r['frames']:>6} | {r['triangles']:>9} | {k:>3} | {t['segment']:>7.2f} | "
                  f"{t['cells']:>6.2f} | {t['fit']:>6.2f} | {t['animate']:>7.2f} | {mark(r['stages'], goal):>7} | "
                  f"{r['total']:>6.2f} | {mark(r['peak_gb'], memory_goal):>7} |", flush=True)
            if not args.no_blender and (fps_goal is not None or args.input):
                baked[name] = (out, fps_goal)
            elif not args.no_blender:
                out.unlink()
        if compared:
            print("\n| sequence | runs | four stages s | Dem Bones s | stages / Dem Bones | goal |\n"
                  "|---|---:|---:|---:|---:|---:|")
            for name, (stages, seconds, n) in compared.items():
                goal = DEM_BONES_GOAL if name == "horse" else None
                print(f"| {name} | {n} | {stages:.2f} | {seconds:.2f} | {mark(stages / seconds, goal).rstrip()} | "
                      f"{'<= %.1f' % goal if goal else '-'} |", flush=True)
        if baked:
            print(f"\n| {'bake':<16} | {'seconds':>7} | {'fps':>7} | {'best':>6} | {'verts: parts':>12} | "
                  f"{'viewport':>8} | {'.blend MB':>9} | {'cov/prec: core':>14} | {'viewport':>11} | {'render':>11} |\n"
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for name, (out, fps_goal) in baked.items():
            b = child("--bake", out)
            print(f"| {name:<16} | {b['bake_seconds']:>7.2f} | {mark(b['fps'], fps_goal, at_most=False):>7} | "
                  f"{b['best_fps']:>6.1f} | {b['part_vertices']:>12} | {b['viewport_vertices']:>8} | "
                  f"{b['blend_mb']:>9.1f} | "
                  + " | ".join(f"{'%.3f/%.3f' % tuple(b[key]):>{w}}" for key, w in (("core", 14), ("viewport", 11),
                                                                                    ("render", 11))) + " |",
                  flush=True)
    growth = growth_table(results)
    if len(growth) > 2:
        print("\n" + "\n".join(growth))
    print(f"\n'!' marks a missed goal: stages <= 6 s (horse), <= 15 s and <= 1.5 GB (long, dense), <= 30 s and "
          f"<= 2 GB (large rows); stages <= {DEM_BONES_GOAL} x Dem Bones (horse); playback >= 48 fps (horse), "
          ">= 30 fps (200 frames); growth <= x5 for x4 triangles (x25 for x16), <= x6 for x5 frames. "
          f"Medians of {max(1, args.repeat)} run(s) a case"
          + (f", {args.large_repeat} of the large rows." if args.large_repeat else "."))


if __name__ == "__main__":
    main()
