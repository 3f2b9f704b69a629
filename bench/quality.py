"""Collage quality on every sequence of ../shared/data, the demo creature and the robustness corpus (issue 29).

    .venv/bin/python bench/quality.py [--frames 16] [--resolution 96] [--only NAME,...] [--no-stiffness]
                                      [--set SETTING=VALUE ...] [--k K,...] [--jobs 2] [--no-corpus]

Runs the pipeline (:class:`animcollage.pipeline.Pipeline`: whole library, default settings but k) on each
sequence, on the horse once more per style, and on every case of bench/corpus.py (a Blender rig at k = its
bones; the cases are made once, by Blender, in the corpus cache), then prints one table, a row per run:

coverage, precision
    Mean over the sampled frames of the body's volume inside the union of parts, and of the
    parts' volume inside the body.
prec min
    The least precision of a sampled frame.
protrude
    Share of parts with less than 70 % of their own volume inside the body at some sampled frame.
dominant
    Largest share of parts using one shape (its goal is at least 1 / parts: one part, one shape).
IoU mean, IoU min
    Volumetric IoU of each part with its cell, over the sampled frames (mean over parts and
    frames; the worst part-frame).
R mean, R max
    Non-affine deviation of a part, whether its shape is still itself: with p its vertices at its
    reference frame and s the library shape's (bending keeps their correspondence), q = A s + b the
    best affine map by least squares, R = RMS |p - q| / RMS |q - mean q|; 0 for the paper's fit.
    The mean over all parts, and the largest over the parts bound by a cage (not sheets).
sheets
    Share of parts that are sheets (riding their cell's surface).
kappa
    Largest anisotropy sigma_max(A) / sigma_min(A) of the cage parts' affine maps: above 3 a shape
    is stretched past recognition, whatever its R.
shapes
    Distinct shapes used.
seconds
    The pipeline's four stages, summed.

Occupancy is measured on ``--frames`` frames spread over each sequence (all of them when it has
fewer), on a voxel grid whose pitch is the frame-0 bounding-box diagonal / ``--resolution``, on the
body as the stages see it (welded, :mod:`animcollage.intake`); the body's inside-ness is ray
parity, with the generalised winding number where the three axes disagree (open, many-piece
meshes such as the chicken: :func:`animcollage.metrics.solid_occupancy`). A part's own share
inside the body is taken on a grid of the part's own size (16 voxels across, finer for a part
too thin to fill 512 of them), so thin and small parts are measured as finely as large ones.
A value that misses its goal is marked ``!``; with ``--set conform=0`` (the paper's affine
shapes) the coverage and precision goals are 0.80.

Last, the stiffness line: on the horse, the mean non-rigidity of the parts (RMS residual of the
best rigid fit of each part's vertices from frame 0 to every frame, over the part's size;
:func:`animcollage.metrics.non_rigidity`) with cage offsets of 0.5 %, 1.5 % and 5 % of the
diagonal (same segmentation, cells and fits; only the cages change).

k per sequence: horse 35 (the paper's Table 1), lion and cat 25 (the same body plan, fewer
triangles), pdance 20 (a human: head, torso, two segments per limb plus hands and feet), cylinder
4 (its four bones), the chicken 45 (more than its 41 separate pieces), pcow 12, face 12, the demo
creature 'auto', a corpus rig its bones. Two more rows are the horse sampled otherwise, k=35:
horse-half with every second frame (24), horse-sub Loop-subdivided once (67k triangles); a
constant tied to the frame count or the mesh density shows there. horse-melt is the gallop
melting as it plays (:func:`melted`), cut by the gallop's own segmentation (the paper's Sect. 8):
its thickness changes over time. ``--k 10,45`` runs every
selected sequence at each of those patch counts instead of its own. Rows run ``--jobs`` at a time,
each in a process of its own.
"""

import argparse
import json
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from animcollage.animation import MeshAnimation  # noqa: E402
from animcollage.animate.collage import animate_part
from animcollage.data.creature import make_creature
from animcollage.fit.conform import deviation
from animcollage.fit.register import volume_iou
from animcollage.io import load_animation, read_obj  # noqa: E402
from animcollage.library.load import library_shapes
from animcollage.library.model import select_shapes
from animcollage.metrics import non_rigidity, solid_occupancy  # noqa: E402
from animcollage.pipeline import Pipeline  # noqa: E402
from animcollage.settings import Settings  # noqa: E402
from animcollage.voxel import Grid, voxelize, voxelize_fine  # noqa: E402
from bench.collage import subdivided  # noqa: E402
from bench.corpus import corpus_rows, scene_animation  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
GOALS = {"coverage": (">=", 0.85), "precision": (">=", 0.85), "protrude": ("<=", 0.05),
         "dominant": ("<=", 0.30), "iou_mean": (">=", 0.70), "r_mean": ("<=", 0.10), "r_max": ("<=", 0.25),
         "kappa": ("<=", 3.0)}
AFFINE_GOALS = {"coverage": (">=", 0.80), "precision": (">=", 0.80)}
"""At conform 0 (the paper's affine shapes, R = 0 on every cage part): coverage and precision."""
INSIDE = 0.70  # a part protrudes when less than this share of it is inside the body at some frame
STYLES = ("fruit", "vegetable", "industrial", "fruit,vegetable")
OFFSETS = (0.005, 0.015, 0.05)  # cage offsets for the stiffness line, fractions of the diagonal


def _cylinder():
    d = DATA / "cylinder"
    frames = [read_obj(d / "rest.obj")] + [read_obj(d / f"pose-{i}.obj") for i in range(1, 5)]
    return MeshAnimation(frames[0][1], np.stack([v for v, _ in frames]), name="cylinder")


def _every_second_frame(anim):
    return MeshAnimation(anim.faces, anim.positions[::2], name=f"{anim.name}-half", fps=anim.fps / 2)


def melted(anim: MeshAnimation, height: float = 0.35, up: int = 1) -> MeshAnimation:
    """``anim`` melting as it plays (the paper's Sect. 8): at frame f of N its height above its lowest point is
    scaled by s = 1 - (1 - ``height``) f / (N - 1) (1 at the first frame, ``height`` at the last), and it spreads
    across the ground, its lowest parts most: horizontal offsets from the frame's centre scaled by
    1 + 2 (s^-1/2 - 1) (1 - h), h the height share (0 at the ground, 1 at the top). ``up`` is the vertical axis."""
    out = np.array(anim.positions, float)
    flat = [a for a in range(3) if a != up]
    for f, x in enumerate(out):
        s = 1 - (1 - height) * f / max(anim.n_frames - 1, 1)
        ground, top = x[:, up].min(), x[:, up].max()
        h = (x[:, up] - ground) / max(top - ground, 1e-300)
        centre = x[:, flat].mean(axis=0)
        x[:, flat] = centre + (x[:, flat] - centre) * (1 + 2 * (s ** -0.5 - 1) * (1 - h))[:, None]
        x[:, up] = ground + (x[:, up] - ground) * s
    return MeshAnimation(anim.faces, out, name=f"{anim.name}-melting", fps=anim.fps)


SEQUENCES = {  # name: (loader, k)
    "horse": (lambda: load_animation(DATA / "horse-gallop"), 35),
    "lion": (lambda: load_animation(DATA / "lion-poses"), 25),
    "chicken": (lambda: load_animation(DATA / "chicken-crossing" / "chicken.pc2",
                                       base=DATA / "chicken-crossing" / "base.obj"), 45),
    "pdance": (lambda: load_animation(DATA / "pdance" / "pdance.mdd", base=DATA / "pdance" / "base.obj"), 20),
    "cat": (lambda: load_animation(DATA / "cat-poses"), 25),
    "pcow": (lambda: scene_animation(DATA / "pcow" / "pcow.abc"), 12),
    "face": (lambda: scene_animation(DATA / "face-poses" / "face.glb"), 12),
    "cylinder": (_cylinder, 4),
    "creature": (lambda: make_creature().animation, "auto"),
    # the horse sampled otherwise: a constant tied to the frame count or the mesh density shows here
    "horse-half": (lambda: _every_second_frame(load_animation(DATA / "horse-gallop")), 35),
    "horse-sub": (lambda: subdivided(load_animation(DATA / "horse-gallop")), 35),
    # the paper's Sect. 8: a melting horse cut as the gallop is (TRANSFERRED)
    "horse-melt": (lambda: melted(load_animation(DATA / "horse-gallop")), 35),
}
TRANSFERRED = {"horse-melt": lambda: load_animation(DATA / "horse-gallop")}
"""Runs segmented by another animation of the same mesh (``--segmentation`` of its cut): its loader."""


def _inside_share(body_v, body_f, part_v, part_f):
    """Share of a part's volume inside the body, on a grid of the part's own size: 16 voxels along its longest
    side, finer while fewer than 512 fall inside (:func:`animcollage.voxel.voxelize_fine`: a leaf pressed on a
    feather is a voxel thick at 16, and one voxel's aliasing would read it all outside)."""
    grid, part = voxelize_fine(part_v, part_f, 512)
    if not part.any():
        return 1.0
    return np.count_nonzero(part & solid_occupancy(body_v, body_f, grid)) / np.count_nonzero(part)


def measure(anim, collage, cells, shapes, n_frames, resolution):
    """Per-run figures on ``n_frames`` frames spread over the sequence (see the module doc); ``anim`` is the body
    the stages ran on, ``shapes`` the library by name."""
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
    shape_of = np.array([deviation(shapes[p.shape].vertices, p.vertices.astype(float)) for p in collage.parts])
    caged = np.array([p.binding == "cage" for p in collage.parts])
    return {"parts": len(names), "coverage": float(np.mean(cov)), "precision": float(np.mean(prec)),
            "precision_min": float(np.min(prec)),
            "protrude": float(np.mean(inside < INSIDE)), "dominant": float(counts.max() / len(names)),
            "iou_mean": float(ious.mean()), "iou_min": float(ious.min()),
            "r_mean": float(shape_of[:, 0].mean()), "r_max": float(shape_of[caged, 0].max(initial=0.0)),
            "sheets": float(1 - caged.mean()), "kappa": float(shape_of[caged, 1].max(initial=1.0)),
            "shapes": len(counts), "seconds": sum(collage.timings.values())}


def _mark(goals, key, value, parts):
    goal = goals.get(key)
    if goal is None:
        return " "
    op, limit = goal
    if key == "dominant":  # with fewer parts than 1 / limit, one shape holds 1 / parts of them at least
        limit = max(limit, 1 / parts)
    return " " if (value >= limit if op == ">=" else value <= limit) else "!"


COLUMNS = (("coverage", "coverage"), ("precision", "precision"), ("precision_min", "prec min"),
           ("protrude", "protrude"), ("dominant", "dominant"), ("iou_mean", "IoU mean"), ("iou_min", "IoU min"), ("r_mean", "R mean"), ("r_max", "R max"),
           ("sheets", "sheets"), ("kappa", "kappa"))


def print_table(rows, goals):
    """The table, in Markdown: a row per run, ``!`` on a value that misses its goal in ``goals``."""
    print("| run | k | parts | " + " | ".join(title for _, title in COLUMNS) + " | shapes | seconds |")
    print("|---|---:|---:|" + "---:|" * len(COLUMNS) + "---:|---:|")
    for name, k, m in rows:
        cells = " | ".join(f"{m[key]:.3f}{_mark(goals, key, m[key], m['parts']).strip()}" for key, _ in COLUMNS)
        print(f"| {name} | {k} | {m['parts']} | {cells} | {m['shapes']} | {m['seconds']:.1f} |")
    print("goals: " + ", ".join(f"{k} {op} {v:g}" for k, (op, v) in goals.items()) + "  (! = missed)")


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


def sequences(corpus: bool = True) -> dict:
    """Every run's sequence by name: :data:`SEQUENCES`, and the robustness corpus's cases (``corpus/NAME``)."""
    return {**SEQUENCES, **(corpus_rows() if corpus else {})}


def run(label, k, settings, n_frames, resolution, with_stiffness=False):
    """The figures of one run (``label``: a sequence name, or ``horse/STYLE``), and the stiffness line's values."""
    name, _, style = label.partition("/") if not label.startswith("corpus/") else (label, "", "")
    loader, _ = sequences(label.startswith("corpus/"))[name]
    library = {s.name: s for s in library_shapes()}
    chosen = list(library.values()) if not style else select_shapes(list(library.values()), style)
    pipeline = Pipeline(loader(), chosen, settings.replace(k=k))
    if name in TRANSFERRED:
        pipeline.segment(TRANSFERRED[name]())
    collage = pipeline.run("cells" if name in TRANSFERRED else "segment")
    figures = measure(pipeline.mesh, collage, pipeline.cells, library, n_frames, resolution)
    return figures, stiffness(pipeline.mesh, collage, pipeline.cells) if with_stiffness else None


def _worker(arguments):
    """``--worker``: one run, its figures as JSON on stdout."""
    label, k, changes, n_frames, resolution, with_stiffness = json.loads(arguments)
    figures, line = run(label, k, Settings().replace(**changes), n_frames, resolution, with_stiffness)
    print(json.dumps({"figures": figures, "stiffness": line}))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=16, help="frames measured per sequence")
    ap.add_argument("--resolution", type=int, default=96, help="voxels along the frame-0 diagonal")
    ap.add_argument("--only", help="comma-separated run names (horse, lion, ..., horse/fruit, corpus/NAME)")
    ap.add_argument("--no-stiffness", action="store_true")
    ap.add_argument("--no-corpus", action="store_true", help="leave out the corpus rows")
    ap.add_argument("--set", action="append", default=[], metavar="SETTING=VALUE",
                    help="a pipeline setting other than its default, e.g. --set fill=1.5 (repeatable)")
    ap.add_argument("--k", help="comma-separated patch counts (or auto) to run each sequence at, instead of its own")
    ap.add_argument("--jobs", type=int, default=2, help="runs at a time, each in a process of its own")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        return _worker(args.worker)
    changes = {}
    for item in args.set:
        name, _, value = item.partition("=")
        changes[name] = float(value) if "." in value else int(value)
    Settings().replace(**changes).check()  # a bad --set is one error, before any run
    warnings.simplefilter("ignore", UserWarning)  # InputWarnings: e.g. flat open patches closed as shells
    only = None if args.only is None else set(args.only.split(","))
    table = sequences(not args.no_corpus and (only is None or any(n.startswith("corpus/") for n in only)))
    labels = [name for name in table] + [f"horse/{s}" for s in STYLES]
    runs = []
    for label in labels:
        if only is not None and label not in only:
            continue
        own_k = table[label.partition("/")[0] if not label.startswith("corpus/") else label][1]
        for k in [own_k] if args.k is None else [v if v == "auto" else int(v) for v in args.k.split(",")]:
            runs.append((label, k, label == "horse" and k == own_k and not args.no_stiffness))
    rows, line = [None] * len(runs), None
    pending, started = list(enumerate(runs)), {}
    while pending or started:
        while pending and len(started) < max(args.jobs, 1):
            i, (label, k, with_stiffness) = pending.pop(0)
            job = json.dumps([label, k, changes, args.frames, args.resolution, with_stiffness])
            started[i] = (subprocess.Popen([sys.executable, __file__, "--worker", job], stdout=subprocess.PIPE,
                                           text=True), time.perf_counter())
        time.sleep(0.2)
        for i, (process, start) in list(started.items()):
            if process.poll() is None:
                continue
            del started[i]
            label, k, _ = runs[i]
            out = process.stdout.read()
            if process.returncode:
                print(f"  {label} k={k}: failed (exit {process.returncode})", file=sys.stderr, flush=True)
                continue
            result = json.loads(out.splitlines()[-1])
            rows[i] = (label, k, result["figures"])
            line = result["stiffness"] or line
            print(f"  {label} k={k}: {result['figures']['parts']} parts, {time.perf_counter() - start:.0f} s",
                  file=sys.stderr, flush=True)
    print(f"command: {' '.join(['.venv/bin/python', 'bench/quality.py'] + sys.argv[1:])}\n")
    print_table([r for r in rows if r is not None], AFFINE_GOALS if changes.get("conform") == 0 else GOALS)
    if line is not None:
        steps = ", ".join(f"{100 * f:g} % {v:.4f}" for f, v in zip(OFFSETS, line))
        falls = all(b < a for a, b in zip(line, line[1:]))
        print(f"stiffness (horse, mean part non-rigidity by cage offset): {steps}; "
              f"falls at each step: {'yes' if falls else 'no'}, overall {line[0] / line[-1]:.2f}x "
              f"(goal: falls at each step, >= 2x)")


if __name__ == "__main__":
    main()
