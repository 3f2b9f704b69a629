"""Fit stage on the galloping horse: time (goal <= 3 s at k=35 with the whole library) and fit quality.

Segments the horse (k=35), builds its cells, then times :func:`animcollage.fit.stage.fit_cells`
against every built-in shape and with the body, as the pipeline runs it, once per scaling mode.
Prints, per cell, the matched shape, its reference frame t_m, d_glob and the volumetric IoU of
the fitted shape (its affine placement, before it is bent toward the cell) and the cell at t_m
(64 voxels across), then summaries. "coverage/precision (rigid)" estimates the collage
without cages: every placed part (bent toward its cell, as the collage has it) is carried from
t_m to each sampled frame by the best rigid motion of its cell, and the union is compared with
the horse there (:func:`animcollage.metrics.coverage_precision`, 128 voxels). Last, every library shape is
fitted into a randomly rotated, scaled and moved copy of itself (fill=1).

    .venv/bin/python bench/fit.py [--k 35] [--r 4] [--frame-step 8] [--fill F]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.cells.closure import build_cells
from animcollage.fit.descriptor import cached_descriptor
from animcollage.fit.stage import fit_cells
from animcollage.fit.register import fit_shape, volume_iou
from animcollage.settings import DEFAULTS
from animcollage.geometry import kabsch  # noqa: E402
from animcollage.io import load_animation  # noqa: E402
from animcollage.library.catalogue import builtin_shapes
from animcollage.metrics import coverage_precision  # noqa: E402
from animcollage.segment.stage import segment
from animcollage.settings import Settings  # noqa: E402

HORSE = Path(__file__).resolve().parents[2] / "shared" / "data" / "horse-gallop"


def carried_parts(cells, fits, shapes, frame):
    """Every placed shape moved rigidly with its cell from t_m to ``frame``: list of (vertices, faces)."""
    by_name = {s.name: s for s in shapes}
    parts = []
    for cell, fit in zip(cells, fits):
        rotation, translation = kabsch(cell.positions[fit.reference_frame], cell.positions[frame])
        parts.append((fit.vertices @ rotation.T + translation, by_name[fit.shape].faces))
    return parts


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--k", type=int, default=35)
    parser.add_argument("--r", type=int, default=4, help="representative frames per cell")
    parser.add_argument("--frame-step", type=int, default=8, help="coverage/precision every this many frames")
    parser.add_argument("--fill", type=float, default=DEFAULTS.fill,
                        help=f"coverage weight of the scale search (default {DEFAULTS.fill})")
    args = parser.parse_args()

    anim = load_animation(HORSE)
    t0 = time.perf_counter()
    labels = segment(anim, Settings(k=args.k)).face_labels
    t_segment = time.perf_counter() - t0
    t0 = time.perf_counter()
    cells = build_cells(anim, labels)
    t_cells = time.perf_counter() - t0
    shapes = builtin_shapes()
    t0 = time.perf_counter()
    for s in shapes:  # warm the descriptor cache, as after the first run
        cached_descriptor(s.vertices, s.faces)
    t_library = time.perf_counter() - t0
    print(f"horse: {anim.n_frames} frames, {anim.n_faces} triangles; k={args.k} -> {len(cells)} cells "
          f"(segment {t_segment:.1f} s, cells {t_cells:.1f} s); library {len(shapes)} shapes "
          f"(descriptors {t_library:.2f} s, from the disk cache when warm)")

    frames = range(0, anim.n_frames, args.frame_step)
    for scaling in ("axes", "uniform"):
        t0, c0 = time.perf_counter(), time.process_time()
        fits = fit_cells(cells, shapes, Settings(representatives=args.r, fill=args.fill), scaling=scaling, body=(anim.faces, anim.positions))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        by_name = {s.name: s for s in shapes}
        iou = []
        if scaling == "axes":
            print(f"\n{'cell':>4} {'tris':>5} {'shape':<13} {'t_m':>3} {'d_glob':>7} {'IoU':>6}")
        for cell, fit in zip(cells, fits):
            shape = by_name[fit.shape]
            placed = shape.vertices @ fit.matrix[:3, :3].T + fit.matrix[:3, 3]
            iou.append(volume_iou(placed, shape.faces, cell.positions[fit.reference_frame], cell.faces, 64))
            if scaling == "axes":
                print(f"{fit.cell:>4} {len(cell.faces):>5} {fit.shape:<13} {fit.reference_frame:>3} "
                      f"{fit.distance:>7.3f} {iou[-1]:>6.3f}")
        cp = np.array([coverage_precision(anim.positions[f], anim.faces, carried_parts(cells, fits, shapes, f))
                       for f in frames])
        iou = np.array(iou)
        print(f"\nscaling={scaling}: fit stage {wall:.2f} s wall, {cpu:.2f} s CPU (goal <= 3 s); "
              f"IoU at t_m mean {iou.mean():.3f}, median {np.median(iou):.3f}, min {iou.min():.3f}; "
              f"coverage/precision (rigid) {cp[:, 0].mean():.3f}/{cp[:, 1].mean():.3f} "
              f"over frames {list(frames)} (collage goals 0.85/0.80)")

    rng = np.random.default_rng(0)
    for scaling in ("axes", "uniform"):
        iou = []
        for s in shapes:  # each shape into a randomly rotated, scaled and moved copy of itself
            target = s.vertices @ Rotation.random(random_state=rng).as_matrix().T * rng.uniform(0.3, 3) + rng.normal(size=3)
            m = fit_shape(s.vertices, s.faces, target, s.faces, Settings(fill=1.0), scaling=scaling)
            iou.append(volume_iou(s.vertices @ m[:3, :3].T + m[:3, 3], s.faces, target, s.faces))
        worst = np.argsort(iou)[:3]
        print(f"self-fit, scaling={scaling}, fill=1: IoU mean {np.mean(iou):.3f}, min {np.min(iou):.3f}; worst "
              + ", ".join(f"{shapes[i].name} {iou[i]:.3f}" for i in worst))


if __name__ == "__main__":
    main()
