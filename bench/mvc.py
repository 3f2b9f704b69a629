"""Benchmark of offset cages and mean value coordinates (issue 6) on the horse's cells.

Prints, per horse cell at frame 0 (k patches from segment.segment):
the time of ``offset_cage``, the cage's vertex count and how far it stands from the cell
(exact distance from each cage vertex to the nearest cell triangle, relative to the radius);
then the time of mean value coordinates for the two uses in the pipeline: the cage's
vertices w.r.t. the cell, and 2000 shape points inside a cage of about 500 vertices w.r.t.
the cage, with their linear-precision error. Times are CPU seconds (the machine is shared)
and wall seconds.

    .venv/bin/python bench/mvc.py [--k 35] [--offset 0.1] [--resolution 64]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.segment.stage import segment
from animcollage import geometry, mesh  # noqa: E402
from animcollage.animate.cage import offset_cage
from animcollage.cells.closure import build_cells
from animcollage.io import load_animation  # noqa: E402
from animcollage.animate.mvc import mean_value_coordinates, winding_numbers
from animcollage.settings import Settings  # noqa: E402


def timed(fn, *args, **kwargs):
    cpu, wall = time.process_time(), time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.process_time() - cpu, time.perf_counter() - wall


def point_triangle_distance(p, tri):
    """(P,) distance from each point to the nearest of the triangles (T, 3, 3); brute force, exact."""
    a, b, c = (tri[None, :, i] for i in range(3))
    x = p[:, None]
    ab, ac, ax = b - a, c - a, x - a
    n = np.cross(ab, ac)
    nn = np.einsum("ptk,ptk->pt", n, n)
    # inside the prism over the triangle: distance to the plane
    u = np.einsum("ptk,ptk->pt", np.cross(ax, ac), n) / nn
    w = np.einsum("ptk,ptk->pt", np.cross(ab, ax), n) / nn
    plane = np.abs(np.einsum("ptk,ptk->pt", ax, n)) / np.sqrt(nn)
    best = np.where((u >= 0) & (w >= 0) & (u + w <= 1), plane, np.inf)
    for s, e in ((a, b), (b, c), (c, a)):  # otherwise the nearest edge
        d = e - s
        t = np.clip(np.einsum("ptk,ptk->pt", x - s, d) / np.einsum("ptk,ptk->pt", d, d), 0, 1)
        best = np.minimum(best, np.linalg.norm(x - s - t[..., None] * d, axis=2))
    return best.min(axis=1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=35)
    ap.add_argument("--offset", type=float, default=0.1, help="offset radius as a fraction of each cell's size")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--max-vertices", type=int, default=500)
    args = ap.parse_args()

    anim = load_animation(ROOT.parent / "shared" / "data" / "horse-gallop")
    labels = segment(anim, Settings(k=args.k)).face_labels
    cells = build_cells(anim, labels)
    print(f"horse-gallop: segment.segment, k={args.k} -> {len(cells)} cells; offset {args.offset} x cell size, "
          f"resolution {args.resolution}, max_vertices {args.max_vertices}")
    print(f"{'cell':>4} {'tris':>5} {'cage V':>6} {'cage s':>7} {'d/r min':>7} {'med':>5} {'max':>5} "
          f"{'mvc s':>6} {'err/size':>8}")
    cage_cpu = cage_wall = mvc_cpu = 0.0
    ratios, biggest = [], None
    for c in cells:
        v = c.positions[0].astype(float)
        size = float(np.ptp(v, axis=0).max())
        radius = args.offset * size
        (cv, cf), cpu, wall = timed(offset_cage, v, c.faces, radius, resolution=args.resolution,
                                    max_vertices=args.max_vertices)
        cage_cpu, cage_wall = cage_cpu + cpu, cage_wall + wall
        assert np.all(mesh.edge_face_counts(cf) == 2) and geometry.signed_volume(cf, cv) > 0
        assert winding_numbers(cv, cf, v).min() > 0.5
        d = point_triangle_distance(cv, v[c.faces]) / radius
        ratios.append(d)
        w, mcpu, _ = timed(mean_value_coordinates, v, c.faces, cv)
        mvc_cpu += mcpu
        err = np.abs(w @ v - cv).max() / size
        print(f"{c.patch:>4} {len(c.faces):>5} {len(cv):>6} {cpu:>7.3f} {d.min():>7.2f} {np.median(d):>5.2f} "
              f"{d.max():>5.2f} {mcpu:>6.3f} {err:>8.1e}")
        if biggest is None or len(cv) > len(biggest[0]):
            biggest = (cv, cf)
    d = np.concatenate(ratios)
    n = len(cells)
    print(f"offset_cage: {n} cells in {cage_cpu:.2f} s CPU ({cage_wall:.2f} s wall), {cage_cpu / n * 1000:.0f} ms per cell; "
          f"cage-to-cell distance / radius over all cage vertices: min {d.min():.2f}, median {np.median(d):.2f}, "
          f"95% {np.percentile(d, 95):.2f}")
    print(f"weights of the cage vertices w.r.t. their cell, all cells: {mvc_cpu:.2f} s CPU")

    # 2000 shape points inside the largest cage
    cv, cf = biggest
    rng = np.random.default_rng(0)
    lo, hi = cv.min(axis=0), cv.max(axis=0)
    pts = rng.uniform(lo, hi, size=(8000, 3))
    pts = pts[winding_numbers(cv, cf, pts) > 0.5][:2000]
    w, cpu, wall = timed(mean_value_coordinates, cv, cf, pts)
    print(f"weights of {len(pts)} shape points w.r.t. a {len(cv)}-vertex ({len(cf)}-triangle) cage: "
          f"{cpu:.2f} s CPU ({wall:.2f} s wall), {cpu / (len(pts) * len(cf)) * 1e9:.0f} ns per point-triangle pair; "
          f"max |W @ cage - points| / size {np.abs(w @ cv - pts).max() / np.ptp(cv, axis=0).max():.1e}")

    # 500 cage vertices w.r.t. a cell of about 1000 triangles
    c = min(cells, key=lambda c: abs(len(c.faces) - 1000))
    v = c.positions[0].astype(float)
    outside = v.min(axis=0) + rng.uniform(-0.2, 1.2, size=(4000, 3)) * np.ptp(v, axis=0)
    outside = outside[winding_numbers(v, c.faces, outside) < 0.5][:500]
    w, cpu, wall = timed(mean_value_coordinates, v, c.faces, outside)
    print(f"weights of {len(outside)} outside points w.r.t. a {len(c.faces)}-triangle cell: "
          f"{cpu:.2f} s CPU ({wall:.2f} s wall); max |W @ cell - points| / size "
          f"{np.abs(w @ v - outside).max() / np.ptp(v, axis=0).max():.1e}")


if __name__ == "__main__":
    main()
