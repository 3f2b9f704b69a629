"""Benchmark of the whole pipeline and the Blender bake (issues 6 and 15 goals).

    .venv/bin/python bench/collage.py [--cases horse,pdance,horse-sub,pdance-sub] [--no-blender]
    .venv/bin/python bench/collage.py --input ../shared/data/horse-gallop -k 35   # one sequence of your own

Each sequence runs in a fresh process (so that its peak memory is its own): the seconds of each
stage (the paper's Table 1 columns), their sum and the peak memory of the whole run (loading
included; a subdivided proxy is made beforehand and read from an .npz, like any input): the
proportional set size of the process and its forked workers together, sampled every 0.1 s.
Then, unless --no-blender, the collage is baked in another fresh process with bpy and
the playback rate is measured as the timeline plays it: frame change plus evaluation of every
part, every frame (median and best of 3 playbacks); with the coverage (share of the input's volume
inside the union of parts) and precision (share of the parts' volume inside the input), mean over
12 frames, in the core output and in Blender's evaluated meshes, both as the viewport shows them
(light viewport meshes) and as renders see them (whole shapes), and the .blend's size.

The cases: the galloping horse (k=35); pdance, 201 frames (k=20), the long proxy; the horse
Loop-subdivided once (67k triangles, k=35), the dense proxy; pdance subdivided once (201
frames, 56k triangles, k=20), long and dense at once (harsher than the goal's 222 frames and 30k
triangles). Goals (issue 15, on 2 cores): horse stages <= 6 s; long and dense runs <= 15 s and
<= 1.5 GB; playback >= 48 fps on the horse, >= 30 fps on 200 frames. Segmentation against Dem
Bones is in bench/segment.py.
"""

import argparse
import importlib
import importlib.util
import json
import pickle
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

# name: (input, base, k, subdivided once, seconds goal of the four stages, playback goal in fps)
CASES = {
    "horse": (DATA / "horse-gallop", None, 35, False, 6.0, 48.0),
    "pdance": (DATA / "pdance" / "pdance.mdd", DATA / "pdance" / "base.obj", 20, False, 15.0, 30.0),
    "horse-sub": (DATA / "horse-gallop", None, 35, True, 15.0, None),
    "pdance-sub": (DATA / "pdance" / "pdance.mdd", DATA / "pdance" / "base.obj", 20, True, None, None),
}
MEMORY_GOAL = 1.5  # GB, the long and dense runs
MEASURED_FRAMES = 12  # frames (evenly spread) where coverage and precision are measured
PLAYS = 3  # playbacks of the whole timeline; their median and best rate are printed


def subdivided(anim):
    """``anim`` with its mesh Loop-subdivided once (4x the triangles), every frame alike."""
    import trimesh.remesh

    frames = [trimesh.remesh.subdivide_loop(p, anim.faces) for p in anim.positions]
    return MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name=f"{anim.name}-sub", fps=anim.fps)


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


def blender_module(name):
    """A module of the extension's Blender layer (e.g. "operators.bake_file"), the repo root loaded as the package."""
    if "animcollage_extension" not in sys.modules:
        spec = importlib.util.spec_from_file_location("animcollage_extension", ROOT / "__init__.py",
                                                      submodule_search_locations=[str(ROOT)])
        sys.modules[spec.name] = package = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(package)
    return importlib.import_module(f"animcollage_extension.{name}")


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
    source = bpy.data.collections["Source Animation"].objects[0]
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


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {', '.join(CASES)}")
    ap.add_argument("--input", help="a sequence of your own instead of the cases (folder, .npz, .pc2/.mdd)")
    ap.add_argument("--base", help="base OBJ of a .pc2/.mdd --input")
    ap.add_argument("-k", type=int, default=35, help="patches for --input (default 35)")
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
        cases = {Path(args.input).stem: (args.input, args.base, args.k, False, None, None)}
    else:
        unknown = set(args.cases.split(",")) - set(CASES)
        if unknown:
            sys.exit(f"error: unknown cases {', '.join(sorted(unknown))} (cases: {', '.join(CASES)})")
        cases = {name: CASES[name] for name in args.cases.split(",")}
    print(f"{'sequence':<16} {'frames':>6} {'triangles':>9} {'k':>3} | {'segment':>7} {'cells':>6} {'fit':>6} "
          f"{'animate':>7} {'sum':>7} | {'total':>6} {'peak GB':>7}")
    baked = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (path, base, k, sub, goal, fps_goal) in cases.items():
            out = Path(tmp) / f"{name}.pickle"
            if sub:  # made here and read back as a file, like any input: the child's memory is the pipeline's
                path, base = Path(tmp) / f"{name}.npz", None
                write_npz(path, subdivided(load_animation(CASES[name][0], base=CASES[name][1])))
            r = child("--pipeline", path, base or "-", k, out)
            t = r["timings"]
            stages = sum(t.values())
            memory_goal = MEMORY_GOAL if goal is not None and goal > 6 else None
            print(f"{name:<16} {r['frames']:>6} {r['triangles']:>9} {k:>3} | {t['segment']:>7.2f} {t['cells']:>6.2f} "
                  f"{t['fit']:>6.2f} {t['animate']:>7.2f} {mark(stages, goal):>7} | {r['total']:>6.2f} "
                  f"{mark(r['peak_gb'], memory_goal):>7}", flush=True)
            if not args.no_blender and (fps_goal is not None or args.input):
                baked[name] = (out, fps_goal)
        if baked:
            print(f"\n{'bake':<16} {'seconds':>7} {'fps':>7} {'best':>6} {'verts: parts':>12} {'viewport':>8} "
                  f"{'.blend MB':>9} | {'cov/prec: core':>14} {'viewport':>11} {'render':>11}")
        for name, (out, fps_goal) in baked.items():
            b = child("--bake", out)
            print(f"{name:<16} {b['bake_seconds']:>7.2f} {mark(b['fps'], fps_goal, at_most=False):>7} "
                  f"{b['best_fps']:>6.1f} {b['part_vertices']:>12} {b['viewport_vertices']:>8} {b['blend_mb']:>9.1f} | "
                  + "".join(f"{'%.3f/%.3f' % tuple(b[key]):>{w}}" for key, w in (("core", 14), ("viewport", 12),
                                                                                 ("render", 12))), flush=True)
    print(f"\n'!' marks a missed goal: stages <= 6 s (horse), <= 15 s and <= {MEMORY_GOAL} GB (long, dense); "
          "playback >= 48 fps (horse), >= 30 fps (200 frames).")


if __name__ == "__main__":
    main()
