"""The command line with Blender: every core command (:mod:`animcollage.cli`) plus ``bake``.

Blender's own command ``blender -c animcollage bake …`` (and ``blender -c animcollage batch
JOBS.json``, :mod:`.batch`) where the extension is installed and enabled (:func:`command`); from
the source tree ``animcollage_cli.py`` runs it (``blender -b --python animcollage_cli.py -- bake …``,
or ``python -m animcollage bake …`` with the bpy module, which hands ``bake`` to that script).
"""

import time
from pathlib import Path

from .. import animcollage
from . import bake, batch, scene_io


def _read(args):
    """The animation of ``bake``'s input: a scene file through Blender's importers, anything else as the core reads it."""
    if Path(args.input).suffix.lower() in animcollage.io.SCENE_FILES:
        return scene_io.read_scene_file(args.input, args.object)
    return animcollage.cli.load(args)


def cmd_bake(args):
    """``bake``: the pipeline, baked into a .blend (optionally rendered and exported)."""
    cli = animcollage.cli
    cli.check_bake_arguments(args)
    with cli.Progress(args.quiet) as progress:
        anim, collage, shapes, settings = cli.collage_from_arguments(args, progress, _read)
        frame = 1 if args.frame is None else args.frame
        if not 1 <= frame <= anim.n_frames:
            raise animcollage.InputError(f"--frame {frame} is outside the animation's frames 1..{anim.n_frames}")
        scene_file = Path(args.input).suffix.lower() in animcollage.io.SCENE_FILES  # read in world space, Z-up
        start = time.perf_counter()
        bake.bake_to_blend(anim, collage, shapes, args.output, precision=settings.precision,
                           viewport_vertices=settings.viewport_vertices, y_up=not (args.z_up or scene_file),
                           render_png=args.render, render_frame=frame, render_folder=args.render_animation,
                           pov_folder=args.pov, alembic=args.alembic, usd=args.usd, progress=progress)
    collage.timings["bake"] = time.perf_counter() - start
    if args.timings:
        cli.write_json(args.timings, collage.timings)
    cli.print_summary(collage, args.output)


def main(argv=None) -> int:
    """:func:`animcollage.cli.main` with ``bake`` run here; returns the exit code."""
    return animcollage.cli.main(argv, commands={"bake": cmd_bake})


def command(argv) -> int:
    """``blender -c animcollage COMMAND …`` on the arguments after ``animcollage``: ``batch …`` is
    :func:`batch.main`, every other command :func:`main`. Returns the exit code (``--help`` too, instead of
    leaving Blender at once)."""
    try:
        if argv[:1] == ["batch"]:
            return batch.main(argv[1:], prog="blender -c animcollage batch")
        return main(argv)
    except SystemExit as done:  # argparse's --help
        return done.code or 0
