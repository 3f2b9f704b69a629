"""Framing of baked collages (issue 16): the collage's fill of the picture and its margin from the edge.

    .venv/bin/python bench/framing.py [--only chicken,horse,pdance,walker] [--out out/bench-framing]

For each sequence the whole pipeline runs (default settings, k as in bench/quality.py) and
``bake_to_blend`` writes ``OUT/NAME.blend`` (framed at its 1920×1080). Then:

every frame
    every vertex of every part (the core's exact positions) projected through the saved camera
    as Blender evaluates it at that frame: the least fill (share of the picture's width or height
    the collage spans) and the least margin (distance from the nearest edge, share of the
    half-size; negative: cut).
first, middle, last frame
    the same from the bounding box of the silhouette rendered with Cycles (64×36, film
    transparent, 1 sample), and from the projected vertices at that frame.

Sequences: the chicken-crossing PC2 (400 frames, walks about 9 body lengths), the horse
(48 frames, gallops in place), the dancing human (201 frames) and the demo creature walking
20 body lengths (48 frames).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.output import framing
from extension import blender_module  # noqa: E402 (bench/extension.py)
from animcollage.animation import MeshAnimation  # noqa: E402
from animcollage.data.creature import make_creature
from animcollage.io import load_animation  # noqa: E402
from animcollage.library.catalogue import builtin_shapes
from animcollage.pipeline import make_collage  # noqa: E402
from animcollage.settings import Settings  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
SIZE = (64, 36)


def walker(lengths=20.0):
    """The demo creature (48 frames, Y up) walking ``lengths`` body lengths along its longest horizontal axis."""
    anim = make_creature(n_frames=48).animation
    extent = np.ptp(anim.positions[0], axis=0)
    axis = 0 if extent[0] >= extent[2] else 2
    step = np.zeros((anim.n_frames, 3))
    step[:, axis] = lengths * extent[axis] * np.arange(anim.n_frames) / (anim.n_frames - 1)
    return MeshAnimation(anim.faces, anim.positions + step[:, None], name="walker", fps=anim.fps)


SEQUENCES = {
    "chicken": (lambda: load_animation(DATA / "chicken-crossing" / "chicken.pc2",
                                       base=DATA / "chicken-crossing" / "base.obj"), "auto"),
    "horse": (lambda: load_animation(DATA / "horse-gallop"), 35),
    "pdance": (lambda: load_animation(DATA / "pdance" / "pdance.mdd", base=DATA / "pdance" / "base.obj"), 20),
    "walker": (walker, "auto"),
}


def measure(name, out):
    """Bake sequence ``name`` and print its fill and margin rows."""
    import bpy
    from PIL import Image

    bake_file, collages, render = (blender_module(f"operators.{module}") for module in ("bake_file", "collages", "render"))
    load, k = SEQUENCES[name]
    anim = load()
    shapes = builtin_shapes()
    start = time.perf_counter()
    collage = make_collage(anim, shapes, Settings(k=k))
    blend = out / f"{name}.blend"
    bake_file.bake_to_blend(anim, collage, {s.name: s for s in shapes}, blend)
    seconds = time.perf_counter() - start
    scene = bpy.context.scene
    camera = scene.camera
    points = np.concatenate([p.positions for p in collage.parts], axis=1) @ bake_file.Y_UP[:3, :3].T
    parts = [o for o in collages.collage_root(bpy.context.scene).objects]
    for obj in parts:  # the camera alone is evaluated per frame: the parts' exact positions are the core's
        obj.modifiers["MeshDeform"].show_viewport = False
    fill, margin = framing.fill_and_margin(render.picture_coordinates(scene, points))
    for obj in parts:
        obj.modifiers["MeshDeform"].show_viewport = True
    follows = camera.animation_data is not None
    print(f"{name}: {anim.n_frames} frames, {len(collage.parts)} parts, camera {'follows' if follows else 'still'} "
          f"({camera.data.lens:.0f} mm), pipeline + bake {seconds:.0f} s -> {blend}")
    print(f"  every frame (projected vertices, {scene.render.resolution_x}x{scene.render.resolution_y}): "
          f"fill min {fill.min():.2f} (frame {scene.frame_start + fill.argmin()}), max {fill.max():.2f}; "
          f"margin min {margin.min():.2f} (frame {scene.frame_start + margin.argmin()})")
    scene.render.film_transparent = True
    for frame in (scene.frame_start, (scene.frame_start + scene.frame_end) // 2, scene.frame_end):
        png = out / f"{name}_{frame:04d}.png"
        render.render_still(scene, png, frame, samples=1, resolution=SIZE)
        rendered = framing.silhouette_fill(np.asarray(Image.open(png))[..., 3] > 0)
        i = frame - scene.frame_start
        print(f"  frame {frame:4d}: rendered {SIZE[0]}x{SIZE[1]} fill {rendered[0]:.2f} margin {rendered[1]:.2f}; "
              f"projected fill {fill[i]:.2f} margin {margin[i]:.2f}")
    sys.stdout.flush()


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", help="comma-separated sequence names (default: all)")
    parser.add_argument("--out", default=str(ROOT / "out" / "bench-framing"))
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name in args.only.split(",") if args.only else SEQUENCES:
        measure(name, out)


if __name__ == "__main__":
    main()
