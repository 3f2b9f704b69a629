"""Command line: ``python -m animcollage COMMAND …``.

Each command is a function ``cmd_<name>(args)`` registered in :func:`build_parser`; the
options of the pipeline come from :mod:`.settings`. Error contract (:func:`run`): bad input
raises :class:`InputError`, which is one line ``error: <message>`` on stderr and exit code 2.
Outputs are written atomically (``io.atomic_output``), so nothing is left half-written.
An :class:`InputWarning` (e.g. a mesh with more separate pieces than k) is one ``warning: …``
line on stderr.

``bake`` needs Blender, and lives on the Blender side (the extension's ``operators.commands``,
which builds its parser from :func:`add_pipeline_arguments` and runs it through :func:`run`):
here it is an entry that hands its whole argument list to the Blender-side entry script
``animcollage_cli.py`` beside this package (:func:`run_in_blender`).
"""

import argparse
import json
import sys
from pathlib import Path

from . import settings as options
from .errors import InputError, input_warnings

ENTRY_SCRIPT = Path(__file__).resolve().parents[1] / "animcollage_cli.py"
"""The Blender-side command line (source tree only): runs every command, ``bake`` included."""
INPUTS = "OBJ frame folder, .npz, .pc2 or .mdd (with --base)"
"""What an INPUT of the command line may be (:func:`read_input`), besides 'demo'."""


class Parser(argparse.ArgumentParser):
    """argparse that reports usage mistakes through the same one-line error contract."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message}")


def add_input_arguments(p, inputs=INPUTS):
    """Add a command's INPUT (``inputs``: what it may be, besides 'demo') and its ``--base`` and ``--fps``."""
    p.add_argument("input", help=f"{inputs}, or 'demo' for the demo creature")
    p.add_argument("--base", help="base OBJ giving the faces of a .pc2/.mdd point cache")
    p.add_argument("--fps", type=float, default=24.0, help="frames per second for formats without it (default 24)")


def read_input(name, base=None, fps=None):
    """The animation an INPUT names: 'demo' (the demo creature), or a file or folder the core reads
    (:func:`.io.load_animation`, with ``base`` for a point cache and ``fps`` for formats without it; None: its
    default)."""
    from .io import load_animation

    if name == "demo":
        from .data.creature import make_creature

        return make_creature().animation
    return load_animation(name, base=base) if fps is None else load_animation(name, base=base, fps=fps)


def write_json(path, data):
    """Write ``data`` as indented JSON to ``path`` atomically."""
    from .io import atomic_output

    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def cmd_info(args):
    from .intake import clean

    anim = read_input(args.input, args.base, args.fps)
    lo, hi = anim.bounds()
    report = anim.manifold_report()
    intake = clean(anim)
    print(f"name:       {anim.name}")
    print(f"frames:     {anim.n_frames} at {anim.fps:g} fps")
    print(f"vertices:   {anim.n_vertices}")
    print(f"triangles:  {anim.n_faces}")
    print(f"bounds:     min {' '.join(f'{x:.4g}' for x in lo)}  max {' '.join(f'{x:.4g}' for x in hi)}")
    print(f"manifold:   {'closed' if report['closed'] else 'not closed'}; "
          f"{report['boundary_edges']} boundary edges, {report['nonmanifold_edges']} non-manifold edges, "
          f"{report['degenerate_faces']} degenerate triangles, {report['components']} component(s), "
          f"{report['unused_vertices']} unused vertices")
    print(f"intake:     {intake.summary()}")


def cmd_segment(args):
    import time

    import numpy as np

    from .intake import clean
    from .io import atomic_output
    from .segment.stage import segment

    s = options.from_arguments(args)
    anim = read_input(args.input, args.base, args.fps)
    start = time.perf_counter()
    intake = clean(anim, s)
    seg = segment(intake.mesh, s)
    seconds = time.perf_counter() - start
    with atomic_output(args.output) as tmp, open(tmp, "wb") as f:
        np.savez(f, face_labels=intake.input_labels(seg.face_labels), k=np.int64(seg.k))
    if args.timings:
        write_json(args.timings, {"segment": seconds})
    asked = f"eigengap chose k={seg.eigengap_k}" if seg.requested_k is None else f"asked k={seg.requested_k}"
    print(f"{seg.k} patches ({asked}) in {seconds:.2f} s -> {args.output}")


def cmd_library(args):
    from .io import write_obj
    from .library.load import library_shapes
    from .library.model import select_shapes

    shapes = select_shapes(library_shapes(args.shapes_dir), args.shapes)
    if args.action == "list":
        for s in shapes:
            print(f"{s.name:<14} {','.join(s.tags):<38} {len(s.faces):>5} triangles")
        return
    out = Path(args.dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    for s in shapes:
        write_obj(out / f"{s.name}.obj", s.vertices, s.faces)
    print(f"wrote {len(shapes)} OBJ files to {out}")


def cmd_match(args):
    import numpy as np

    from .fit.descriptor import cached_descriptor, descriptor_distances, shape_descriptor, user_cache_dir
    from .io import read_obj
    from .library.load import library_shapes
    from .library.model import select_shapes

    shapes = select_shapes(library_shapes(args.shapes_dir), args.shapes)
    vertices, faces = read_obj(args.mesh)
    query = shape_descriptor(vertices, faces)
    d = descriptor_distances(query, np.stack([cached_descriptor(s.vertices, s.faces, user_cache_dir()) for s in shapes]))
    print(json.dumps([{"shape": shapes[i].name, "distance": round(float(d[i]), 6)} for i in np.argsort(d, kind="stable")],
                     indent=2))


def cmd_cells(args):
    import time

    from .cells.cell import save_cells
    from .cells.closure import build_cells
    from .intake import clean
    from .io import read_segmentation

    s = options.from_arguments(args)
    anim = read_input(args.input, args.base, args.fps)
    labels = read_segmentation(args.segmentation, anim)
    start = time.perf_counter()
    intake = clean(anim, s)
    cells = build_cells(intake.mesh, intake.mesh_labels(labels), s)
    seconds = time.perf_counter() - start
    save_cells(args.output, cells)
    if args.timings:
        write_json(args.timings, {"cells": seconds})
    print(f"{len(cells)} cells over {anim.n_frames} frames in {seconds:.2f} s -> {args.output}")


def add_pipeline_arguments(p, inputs=INPUTS):
    """Add the input and options of a command that runs the whole pipeline (collage; bake, on the Blender side):
    :func:`add_input_arguments`, ``-k`` or ``--segmentation``, the pipeline's settings, ``--assign``, ``--timings``
    and ``--quiet``."""
    add_input_arguments(p, inputs)
    given = p.add_mutually_exclusive_group(required=True)
    options.add_arguments(given, ("k",), required=("k",))
    given.add_argument("--segmentation", metavar="SEG.npz",
                       help="segment no more: use these patch labels (face_labels, k), e.g. of another sequence "
                            "of the same mesh")
    options.add_arguments(p, ("shapes", "shapes_dir", "offset", "conform", "samples", "seed", "representatives"))
    options.add_expert_argument(p)
    p.add_argument("--assign", action="append", default=[], metavar="CELL=SHAPE",
                   help="choose the shape of a cell by hand, e.g. --assign 3=pear (repeatable)")
    p.add_argument("--timings", help="write the seconds of each stage as JSON here")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


class Progress:
    """A ``progress(stage, fraction)`` callback showing the stages on a stream (stderr) while they run.

    On a terminal each stage is a bar redrawn in place (``fraction`` 0..1 of that stage, as far as
    the stage tells it; the elapsed seconds) and left finished when the next one starts; on
    anything else one line per stage as it starts. ``quiet`` shows nothing. The pipeline's
    ``"done"`` is not a stage. As a context manager it ends the last bar on leaving (:meth:`close`),
    or on an error only its line, so that the error's line stands on its own.
    """

    def __init__(self, quiet: bool = False, stream=None):
        import time

        self.stream = sys.stderr if stream is None else stream
        self.quiet, self.tty = quiet, self.stream.isatty()
        self.stage, self.started, self.clock = None, 0.0, time.perf_counter

    def _bar(self, fraction):
        filled = round(24 * min(max(fraction, 0.0), 1.0))
        self.stream.write(f"\r{self.stage:<8} [{'#' * filled:<24}] {100 * fraction:3.0f}% "
                          f"{self.clock() - self.started:6.1f} s")

    def __call__(self, stage, fraction):
        if self.quiet or stage == "done":
            return
        if stage != self.stage:
            self.close()
            self.stage, self.started, fraction = stage, self.clock(), 0.0  # a new stage starts at 0
            if not self.tty:
                self.stream.write(f"{stage} ...\n")
        if self.tty:
            self._bar(fraction)
        self.stream.flush()

    def note(self, text: str):
        """Show ``text`` as a line of its own (unless quiet), between the stages."""
        if not self.quiet:
            self.close()
            self.stream.write(text + "\n")
            self.stream.flush()

    def close(self, done: bool = True):
        """End the current stage's line on a terminal: its bar finished (``done``), or as it stands."""
        if self.tty and self.stage is not None and not self.quiet:
            if done:
                self._bar(1.0)
            self.stream.write("\n")
            self.stream.flush()
        self.stage = None

    def __enter__(self):
        return self

    def __exit__(self, kind, error, traceback):
        self.close(done=kind is None)


def parse_assignments(items):
    """``--assign`` items ``["3=pear", …]`` as {3: "pear", …}."""
    out = {}
    for item in items:
        cell, _, shape = item.partition("=")
        if not cell.strip().isdigit() or not shape.strip():
            raise InputError(f"--assign {item!r}: expected CELL=SHAPE, e.g. 3=pear")
        out[int(cell)] = shape.strip()
    return out


def run_pipeline(anim, settings, segmentation=None, assignments=None, progress=None):
    """The whole pipeline on ``anim`` as the command lines run it; returns (collage, the shapes used by name).

    The shapes are the library's that ``settings`` choose (``shapes`` of the built-in ones and
    ``shapes_dir``'s); the patch labels of the file ``segmentation`` (a ``segment`` output) are
    used instead of segmenting; ``assignments`` ({cell: shape name}) chooses cells' shapes by
    hand. ``progress(stage, fraction)`` is told the stages as they run, and its ``note(text)``
    (a :class:`Progress`'s) the intake's line. Shape descriptors are cached in
    :func:`.fit.descriptor.user_cache_dir`.
    """
    from .fit.descriptor import user_cache_dir
    from .io import read_segmentation
    from .library.load import library_shapes
    from .library.model import select_shapes
    from .pipeline import make_collage

    shapes = select_shapes(library_shapes(settings.shapes_dir), settings.shapes)
    labels = None if segmentation is None else read_segmentation(segmentation, anim)
    collage = make_collage(anim, shapes, settings, assignments=assignments or {}, cache_dir=user_cache_dir(),
                           face_labels=labels, progress=progress, note=getattr(progress, "note", None))
    return collage, {shape.name: shape for shape in shapes}


def print_summary(collage, output):
    """Print the one-line summary of a pipeline command: parts, seconds per stage, output."""
    t = collage.timings
    print(f"{len(collage.parts)} parts; " + ", ".join(f"{k} {v:.2f} s" for k, v in t.items()) + f" -> {output}")


def cmd_collage(args):
    from .animate.collage import save_collage

    settings = options.from_arguments(args)
    with Progress(args.quiet) as progress:
        anim = read_input(args.input, args.base, args.fps)
        collage, _ = run_pipeline(anim, settings, args.segmentation, parse_assignments(args.assign), progress)
    save_collage(args.output, collage)
    if args.timings:
        write_json(args.timings, collage.timings)
    print_summary(collage, args.output)


def run_in_blender(args):
    """``bake``: its whole argument list goes to the Blender side's command line, the entry script
    :data:`ENTRY_SCRIPT` run with this Python (which needs the bpy module); its exit code."""
    import importlib.util
    import subprocess

    if importlib.util.find_spec("bpy") is None:  # the core itself never imports Blender
        raise InputError("this command needs Blender: run it with the bpy module installed, "
                         "or as blender -b --python animcollage_cli.py -- ...")
    if not ENTRY_SCRIPT.is_file():
        raise InputError(f"{ENTRY_SCRIPT}: missing; run bake from the source tree or with Blender")
    return subprocess.run([sys.executable, str(ENTRY_SCRIPT), "--", "bake", *args.arguments]).returncode


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="animcollage", description="Animation collage: mesh animation to moving shape assembly.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    p = sub.add_parser("info", help="frames, vertices, triangles, bounds and manifold report of an animation")
    add_input_arguments(p)
    p.set_defaults(run=cmd_info)

    p = sub.add_parser("segment", help="split the animation into edge-connected, near-rigid patches (.npz)")
    add_input_arguments(p)
    options.add_arguments(p, ("k", "samples", "seed"), required=("k",))
    options.add_expert_argument(p)
    p.add_argument("-o", "--output", required=True, help="segmentation .npz to write: face_labels (T,) int32 and k")
    p.add_argument("--timings", help="write {\"segment\": seconds} as JSON here")
    p.set_defaults(run=cmd_segment)

    p = sub.add_parser("library", help="list or export the shape library")
    actions = p.add_subparsers(dest="action", required=True, parser_class=Parser)
    ls = actions.add_parser("list", help="one line per shape: name, tags, triangle count")
    ex = actions.add_parser("export", help="write one OBJ per shape, named <shape name>.obj")
    ex.add_argument("dir", help="output folder (created if missing)")
    for q in (ls, ex):
        options.add_arguments(q, ("shapes", "shapes_dir"))
    p.set_defaults(run=cmd_library)

    p = sub.add_parser("match", help="rank library shapes by descriptor distance to a mesh (JSON, best first)")
    p.add_argument("mesh", help="closed mesh, OBJ")
    options.add_arguments(p, ("shapes", "shapes_dir"))
    p.set_defaults(run=cmd_match)

    p = sub.add_parser("cells", help="close every patch of a segmentation into a volume cell per frame (.npz)")
    add_input_arguments(p)
    p.add_argument("--segmentation", required=True, help="segmentation .npz with face_labels (T,) and k")
    options.add_expert_argument(p)
    p.add_argument("-o", "--output", required=True, help="cells .npz to write")
    p.add_argument("--timings", help="write {\"cells\": seconds} as JSON here")
    p.set_defaults(run=cmd_cells)

    p = sub.add_parser("collage", help="the whole pipeline: segment, cells, fit and animate shapes (.npz)")
    add_pipeline_arguments(p)
    p.add_argument("-o", "--output", required=True, help="collage .npz to write")
    p.set_defaults(run=cmd_collage)

    # every argument of bake, its options too, is passed on as it is: the Blender side parses them (bake --help)
    p = sub.add_parser("bake", add_help=False, prefix_chars="\0",
                       help="the whole pipeline baked into a .blend (MeshDeform on offset cages, Surface Deform on "
                            "sheets); needs bpy; its options: bake --help")
    p.add_argument("arguments", nargs=argparse.REMAINDER)
    p.set_defaults(run=run_in_blender)

    return parser


def run(parser, argv) -> int:
    """Parse ``argv`` with ``parser`` and run the command it names (``args.run(args)``); returns the exit code:
    0 ok, 2 bad input, 1 an internal failure, 130 interrupted.

    Every failure is one ``error: …`` line on stderr, every :class:`InputWarning` one ``warning: …``
    line; set ANIMCOLLAGE_DEBUG=1 to get the traceback of an internal failure instead.
    """
    import os

    try:
        with input_warnings(lambda message: print(f"warning: {message}", file=sys.stderr)):
            args = parser.parse_args(argv)
            code = args.run(args)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except Exception as e:
        if os.environ.get("ANIMCOLLAGE_DEBUG"):
            raise
        print(f"error: internal failure ({type(e).__name__}: {e}); rerun with ANIMCOLLAGE_DEBUG=1 for details",
              file=sys.stderr)
        return 1
    return code or 0


def main(argv=None) -> int:
    """``python -m animcollage COMMAND …`` on ``argv`` (default: the process's arguments); returns the exit code
    (see :func:`run`)."""
    return run(build_parser(), sys.argv[1:] if argv is None else list(argv))
