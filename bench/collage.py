"""Benchmark of the whole pipeline and the Blender bake (issue 6 goals).

    .venv/bin/python bench/collage.py [--input ../shared/data/horse-gallop] [-k 35] [--every 4] [--no-blender]

Prints the seconds of each stage (the paper's Table 1 columns), then per frame the coverage
(share of the input's volume inside the union of parts) and precision (share of the parts'
volume inside the input), in the core output and, unless --no-blender, in Blender's evaluated
meshes of the baked .blend; then the bake's seconds and playback frames per second (frame
change plus evaluation of every part, headless).
"""

import argparse
import importlib
import importlib.util
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.io import load_animation  # noqa: E402
from animcollage.library import builtin_shapes  # noqa: E402
from animcollage.metrics import coverage_precision  # noqa: E402
from animcollage.pipeline import make_collage  # noqa: E402
from animcollage.settings import Settings  # noqa: E402


def blender_module(name):
    """A module of the extension's Blender layer (e.g. "operators.bake"), the repo root loaded as the package."""
    if "animcollage_extension" not in sys.modules:
        spec = importlib.util.spec_from_file_location("animcollage_extension", ROOT / "__init__.py",
                                                      submodule_search_locations=[str(ROOT)])
        sys.modules[spec.name] = package = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(package)
    return importlib.import_module(f"animcollage_extension.{name}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--input", default=str(ROOT.parent / "shared" / "data" / "horse-gallop"))
    ap.add_argument("-k", type=int, default=35)
    ap.add_argument("--every", type=int, default=4, help="measure coverage every this many frames")
    ap.add_argument("--no-blender", action="store_true")
    args = ap.parse_args()

    anim = load_animation(args.input)
    shapes = builtin_shapes()
    start = time.perf_counter()
    collage = make_collage(anim, shapes, Settings(k=args.k))
    total = time.perf_counter() - start
    print(f"{anim.name}: k={args.k}, {len(collage.parts)} parts, whole library ({len(shapes)} shapes)")
    print("seconds: " + ", ".join(f"{k} {v:.2f}" for k, v in collage.timings.items()) + f", total {total:.2f}")

    frames = list(range(0, anim.n_frames, args.every))
    core = [coverage_precision(anim.positions[f], anim.faces, [(p.positions[f], p.faces) for p in collage.parts])
            for f in frames]
    if args.no_blender:
        blender = None
    else:
        import bpy

        bake = blender_module("operators.bake")
        evaluated_mesh = blender_module("operators.scene_io").evaluated_mesh

        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            bake.bake_to_blend(anim, collage, {s.name: s for s in shapes}, Path(tmp) / "bench.blend")
            bake_seconds = time.perf_counter() - start
        scene = bpy.context.scene
        parts = list(bpy.data.collections[bake.COLLECTION].objects)
        source = bpy.data.collections["Source Animation"].objects[0]
        blender = []
        for f in frames:
            scene.frame_set(f + 1)
            dg = bpy.context.evaluated_depsgraph_get()
            v, t = evaluated_mesh(source, dg)
            blender.append(coverage_precision(v, t, [evaluated_mesh(o, dg) for o in parts]))
        start = time.perf_counter()
        for f in range(1, anim.n_frames + 1):
            scene.frame_set(f)
            dg = bpy.context.evaluated_depsgraph_get()
            for o in parts:
                o.evaluated_get(dg).to_mesh()
                o.evaluated_get(dg).to_mesh_clear()
        fps = anim.n_frames / (time.perf_counter() - start)

    print("frame  core coverage  core precision" + ("  blender coverage  blender precision" if blender else ""))
    for i, f in enumerate(frames):
        line = f"{f + 1:5d}  {core[i][0]:13.3f}  {core[i][1]:14.3f}"
        if blender:
            line += f"  {blender[i][0]:16.3f}  {blender[i][1]:17.3f}"
        print(line)
    c = np.mean(core, axis=0)
    print(f"mean core: coverage {c[0]:.3f}, precision {c[1]:.3f}")
    if blender:
        b = np.mean(blender, axis=0)
        print(f"mean blender: coverage {b[0]:.3f}, precision {b[1]:.3f}")
        print(f"bake (binding included): {bake_seconds:.2f} s; playback: {fps:.1f} frames/s "
              f"(frame change + evaluation of {len(parts)} parts)")


if __name__ == "__main__":
    main()
