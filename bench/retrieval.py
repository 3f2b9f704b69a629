"""Self-retrieval of the shape library by descriptor matching (goal: top-1 in >= 95 % of trials).

Every built-in shape is randomly rotated, uniformly scaled by 0.3..3 and moved, then matched
against the whole library; a trial succeeds when the shape itself ranks first.

    .venv/bin/python bench/retrieval.py [--trials 5] [--seed 0]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.fit.descriptor import cached_descriptor, descriptor_distances, shape_descriptor
from animcollage.library.catalogue import builtin_shapes


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5, help="random placements per shape (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    rng = np.random.default_rng(args.seed)
    shapes = builtin_shapes()
    t0 = time.perf_counter()
    library = np.stack([cached_descriptor(s.vertices, s.faces) for s in shapes])
    t_library = time.perf_counter() - t0
    hits, misses, times, margins, selves = 0, [], [], [], []
    for i, shape in enumerate(shapes):
        for _ in range(args.trials):
            rotation = Rotation.random(random_state=rng).as_matrix()
            moved = shape.vertices @ rotation.T * rng.uniform(0.3, 3.0) + rng.uniform(-10, 10, 3)
            t0 = time.perf_counter()
            d = descriptor_distances(shape_descriptor(moved, shape.faces), library)
            times.append(time.perf_counter() - t0)
            best = int(np.argmin(d))
            margins.append(np.delete(d, i).min() - d[i])
            selves.append(d[i])
            if best == i:
                hits += 1
            else:
                misses.append(f"{shape.name} -> {shapes[best].name} ({d[best]:.4f} vs {d[i]:.4f})")
    n = len(shapes) * args.trials
    print(f"shapes: {len(shapes)}, trials: {n}")
    print(f"top-1 self-retrieval: {hits}/{n} = {hits / n:.1%}  (goal >= 95 %)")
    print(f"distance to itself after the transform: median {np.median(selves):.4f}, max {max(selves):.4f} rad; "
          f"margin to the nearest other shape: median {np.median(margins):.4f}, min {min(margins):.4f} rad")
    print(f"library descriptors: {t_library:.2f} s (cached on disk after the first run); "
          f"query descriptor: {1000 * np.median(times):.1f} ms median")
    for m in misses:
        print("  miss:", m)


if __name__ == "__main__":
    main()
