"""Collage quality on every sequence of ../shared/data and the demo creature (issue 12).

    .venv/bin/python bench/quality.py [--frames 8] [--resolution 96] [--only NAME,...] [--no-stiffness]
                                      [--set SETTING=VALUE ...] [--k K,...]

Runs :func:`animcollage.pipeline.make_collage` (whole library, default settings but k) on each sequence,
and on the horse once more per style, then prints one table, a row per run:

coverage, precision
    Mean over the sampled frames of the body's volume inside the union of parts, and of the
    parts' volume inside the body.
protrude
    Share of parts with less than 70 % of their own volume inside the body at some sampled frame.
dominant
    Largest share of parts using one shape.
IoU mean, IoU min
    Volumetric IoU of each part with its cell, over the sampled frames (mean over parts and
    frames; the worst part-frame).
shapes
    Distinct shapes used.
seconds
    The pipeline's four stages, summed.

Occupancy is measured on ``--frames`` frames spread over each sequence, on a voxel grid whose
pitch is the frame-0 bounding-box diagonal / ``--resolution``; the body's inside-ness is ray
parity, with the generalised winding number where the three axes disagree (open, many-piece
meshes such as the chicken: :func:`animcollage.metrics.solid_occupancy`). A part's own share
inside the body is taken on a grid of the part's own size (16 voxels across, finer for a part
too thin to fill 512 of them), so thin and small parts are measured as finely as large ones.
A value that misses its goal is marked ``!``.

Last, the stiffness line: on the horse, the mean non-rigidity of the parts (RMS residual of the
best rigid fit of each part's vertices from frame 0 to every frame, over the part's size;
:func:`animcollage.metrics.non_rigidity`) with cage offsets of 0.5 %, 1.5 % and 5 % of the
diagonal (same segmentation, cells and fits; only the cages change).

k per sequence: horse 35 (the paper's Table 1), lion 25 (the same body plan, fewer triangles),
pdance 20 (a human: head, torso, two segments per limb plus hands and feet), cylinder 4 (its
four bones), the chicken 45 (more than its 41 separate pieces: with fewer, patches must gather
pieces), the demo creature 'auto'. Two more rows are the horse sampled otherwise, k=35:
horse-half with every second frame (24), horse-sub Loop-subdivided once (67k triangles); a
constant tied to the frame count or the mesh density shows there (with the paper's fan
closure of the cells, their coverage fell to 0.799 and 0.838). ``--k 10,45`` runs every selected
sequence at each of those patch counts instead of its own (an artist may choose any): on the lion
and the creature the part IoU falls below its goal at k=45 (0.661, 0.658: small cells that no
library shape fits well).
"""

import argparse
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.animation import MeshAnimation  # noqa: E402
from animcollage.cells import build_cells  # noqa: E402
from animcollage.collage import animate_part  # noqa: E402
from animcollage.creature import make_creature  # noqa: E402
from animcollage.fit import volume_iou  # noqa: E402
from animcollage.io import load_animation, read_obj  # noqa: E402
from animcollage.library import library_shapes, select_shapes  # noqa: E402
from animcollage.metrics import non_rigidity, solid_occupancy  # noqa: E402
from animcollage.pipeline import make_collage  # noqa: E402
from animcollage.settings import Settings  # noqa: E402
from animcollage.voxel import Grid, voxelize, voxelize_fine  # noqa: E402
from bench.collage import subdivided  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
GOALS = {"coverage": (">=", 0.85), "precision": (">=", 0.80), "protrude": ("<=", 0.10),
         "dominant": ("<=", 0.30), "iou_mean": (">=", 0.70)}
INSIDE = 0.70  # a part protrudes when less than this share of it is inside the body at some frame
STYLES = ("fruit", "vegetable", "industrial", "fruit,vegetable")
OFFSETS = (0.005, 0.015, 0.05)  # cage offsets for the stiffness line, fractions of the diagonal


def _cylinder():
    d = DATA / "cylinder"
    frames = [read_obj(d / "rest.obj")] + [read_obj(d / f"pose-{i}.obj") for i in range(1, 5)]
    return MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name="cylinder")


def _every_second_frame(anim):
    return MeshAnimation(anim.faces, anim.positions[::2], name=f"{anim.name}-half", fps=anim.fps / 2)


SEQUENCES = {  # name: (loader, k)
    "horse": (lambda: load_animation(DATA / "horse-gallop"), 35),
    "lion": (lambda: load_animation(DATA / "lion-poses"), 25),
    "chicken": (lambda: load_animation(DATA / "chicken-crossing" / "chicken.pc2",
                                       base=DATA / "chicken-crossing" / "base.obj"), 45),
    "pdance": (lambda: load_animation(DATA / "pdance" / "pdance.mdd", base=DATA / "pdance" / "base.obj"), 20),
    "cylinder": (_cylinder, 4),
    "creature": (lambda: make_creature().animation, "auto"),
    # the horse sampled otherwise: a constant tied to the frame count or the mesh density shows here
    "horse-half": (lambda: _every_second_frame(load_animation(DATA / "horse-gallop")), 35),
    "horse-sub": (lambda: subdivided(load_animation(DATA / "horse-gallop")), 35),
}


def _inside_share(body_v, body_f, part_v, part_f):
    """Share of a part's volume inside the body, on a grid of the part's own size: 16 voxels along its longest
    side, finer while fewer than 512 fall inside (:func:`animcollage.voxel.voxelize_fine`: a leaf pressed on a
    feather is a voxel thick at 16, and one voxel's aliasing would read it all outside)."""
    grid, part = voxelize_fine(part_v, part_f, 512)
    if not part.any():
        return 1.0
    return np.count_nonzero(part & solid_occupancy(body_v, body_f, grid)) / np.count_nonzero(part)


def measure(anim, collage, cells, n_frames, resolution):
    """Per-run figures on ``n_frames`` frames spread over the sequence (see the module doc)."""
    frames = np.unique(np.linspace(0, anim.n_frames - 1, n_frames).round().astype(int))
    pitch = anim.diagonal(0) / resolution
    by_patch = {c.patch: c for c in cells}
    cov, prec = [], []
    inside = np.ones(len(collage.parts))  # least share inside the body per part
    ious = np.zeros((len(collage.parts), len(frames)))
    for j, f in enumerate(frames):
        body_v = anim.positions[f]
        pts = np.concatenate([body_v] + [p.positions[f] for p in collage.parts])
        grid = Grid.around(np.stack([pts.min(0), pts.max(0)]), pitch)
        body = solid_occupancy(body_v, anim.faces, grid)
        union = np.zeros_like(body)
        for i, p in enumerate(collage.parts):
            union |= voxelize(p.positions[f], p.faces, grid)
            inside[i] = min(inside[i], _inside_share(body_v, anim.faces, p.positions[f], p.faces))
            cell = by_patch[p.cell]
            ious[i, j] = volume_iou(p.positions[f], p.faces, cell.positions[f], cell.faces, 32)
        both = np.count_nonzero(body & union)
        cov.append(both / max(np.count_nonzero(body), 1))
        prec.append(both / max(np.count_nonzero(union), 1))
    names = [p.shape for p in collage.parts]
    _, counts = np.unique(names, return_counts=True)
    return {"parts": len(names), "coverage": float(np.mean(cov)), "precision": float(np.mean(prec)),
            "protrude": float(np.mean(inside < INSIDE)), "dominant": counts.max() / len(names),
            "iou_mean": float(ious.mean()), "iou_min": float(ious.min()), "shapes": len(counts),
            "seconds": sum(collage.timings.values())}


def _mark(key, value):
    goal = GOALS.get(key)
    if goal is None:
        return " "
    op, limit = goal
    return " " if (value >= limit if op == ">=" else value <= limit) else "!"


def print_table(rows):
    head = f"{'run':<26}{'k':>5}{'parts':>6}{'coverage':>10}{'precision':>10}{'protrude':>10}{'dominant':>10}" \
           f"{'IoU mean':>10}{'IoU min':>9}{'shapes':>7}{'seconds':>8}"
    print(head)
    print("-" * len(head))
    for name, k, m in rows:
        cells = "".join(f"{m[key]:>9.3f}{_mark(key, m[key])}" for key in
                        ("coverage", "precision", "protrude", "dominant", "iou_mean"))
        print(f"{name:<26}{str(k):>5}{m['parts']:>6}{cells}{m['iou_min']:>9.3f}{m['shapes']:>7d}{m['seconds']:>8.1f}")
    print("goals: " + ", ".join(f"{k} {op} {v:g}" for k, (op, v) in GOALS.items()) + "  (! = missed)")


def stiffness(anim, collage, cells):
    """Mean part non-rigidity of the horse's collage re-animated with each offset of :data:`OFFSETS`."""
    by_patch = {c.patch: c for c in cells}
    out = []
    for fraction in OFFSETS:
        radius = fraction * anim.diagonal(0)
        values = []
        for p in collage.parts:
            part = animate_part(by_patch[p.cell], p.vertices, p.faces, p.reference_frame, radius, shape=p.shape)
            values.append(non_rigidity(part.positions))
        out.append(float(np.mean(values)))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8, help="frames measured per sequence")
    ap.add_argument("--resolution", type=int, default=96, help="voxels along the frame-0 diagonal")
    ap.add_argument("--only", help="comma-separated run names (horse, lion, ..., horse/fruit)")
    ap.add_argument("--no-stiffness", action="store_true")
    ap.add_argument("--set", action="append", default=[], metavar="SETTING=VALUE",
                    help="a pipeline setting other than its default, e.g. --set fill=1.5 (repeatable)")
    ap.add_argument("--k", help="comma-separated patch counts (or auto) to run each sequence at, instead of its own")
    args = ap.parse_args()
    changes = {}
    for item in args.set:
        name, _, value = item.partition("=")
        changes[name] = float(value) if "." in value else int(value)
    base = Settings().replace(**changes)
    warnings.simplefilter("ignore", UserWarning)  # InputWarnings: e.g. flat open patches closed as shells
    only = None if args.only is None else set(args.only.split(","))
    library = library_shapes()
    runs = [(name, None) for name in SEQUENCES] + [("horse", s) for s in STYLES]
    rows, horse = [], None
    for name, style in runs:
        label = name if style is None else f"{name}/{style}"
        if only is not None and label not in only and not (style is None and name == "horse" and not
                                                          args.no_stiffness and "horse" in only):
            continue
        loader, own_k = SEQUENCES[name]
        anim = loader()
        shapes = library if style is None else select_shapes(library, style)
        for k in [own_k] if args.k is None else [v if v == "auto" else int(v) for v in args.k.split(",")]:
            start = time.perf_counter()
            collage = make_collage(anim, shapes, base.replace(k=k))
            wall = time.perf_counter() - start
            cells = build_cells(anim, collage.face_labels)
            m = measure(anim, collage, cells, args.frames, args.resolution)
            rows.append((label, k, m))
            print(f"  {label} k={k}: {m['parts']} parts, pipeline {wall:.1f} s "
                  f"({', '.join(f'{s} {t:.1f}' for s, t in collage.timings.items())})", file=sys.stderr, flush=True)
            if label == "horse" and k == own_k:
                horse = (anim, collage, cells)
    print_table(rows)
    if horse is not None and not args.no_stiffness:
        values = stiffness(*horse)
        steps = ", ".join(f"{100 * f:g} % {v:.4f}" for f, v in zip(OFFSETS, values))
        falls = all(b < a for a, b in zip(values, values[1:]))
        print(f"stiffness (horse, mean part non-rigidity by cage offset): {steps}; "
              f"falls at each step: {'yes' if falls else 'no'}, overall {values[0] / values[-1]:.2f}x "
              f"(goal: falls at each step, >= 2x)")


if __name__ == "__main__":
    main()
