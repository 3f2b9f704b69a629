"""The command line with Blender: ``bake`` (defined here), ``batch`` (:mod:`.batch`) and every core command.

Blender's own command ``blender -c animcollage COMMAND …`` where the extension is installed and
enabled (:func:`command`); from the source tree ``animcollage_cli.py`` runs the same
(``blender -b --python animcollage_cli.py -- bake …``, and ``python -m animcollage bake …`` with the
bpy module, whose ``bake`` hands its arguments to that script). ``bake``'s parser is the core's
pipeline options (:func:`animcollage.cli.add_pipeline_arguments`) and Blender's own; it runs
through :func:`animcollage.cli.run`, so bad input is one ``error:`` line and exit code 2.
"""

from pathlib import Path

from .. import animcollage
from . import bake_file, batch, collage_export

COMMAND = "animcollage"
"""The extension's command line in Blender: ``blender -c animcollage COMMAND …``."""


def bake_parser(prog=f"{COMMAND} bake"):
    """The parser of ``bake`` (its usage line names ``prog``); the parsed arguments run :func:`cmd_bake`."""
    cli, scene_files = animcollage.cli, ", ".join(animcollage.io.SCENE_FILES)
    p = cli.Parser(prog=prog, description="The whole pipeline baked into a .blend (MeshDeform on offset cages, "
                                          "Surface Deform on sheets), framed and ready to render.")
    cli.add_pipeline_arguments(p, inputs=f"{cli.INPUTS}, a scene file ({scene_files}) read through Blender")
    p.add_argument("--object", metavar="NAME",
                   help="the animated mesh of a scene file (default: its only animated mesh)")
    animcollage.settings.add_arguments(p, ("precision", "viewport_vertices"))
    p.add_argument("--z-up", action="store_true", help="the input is Z-up already (default: Y-up, as OBJ files)")
    p.add_argument("-o", "--output", required=True, help=".blend file to write")
    p.add_argument("--render", help="also render one frame with Cycles to this PNG")
    p.add_argument("--frame", type=int, help="frame to render, 1..N (default 1)")
    p.add_argument("--render-animation", metavar="DIR", help="render every frame with Cycles to DIR/frame_0001.png …")
    p.add_argument("--pov", metavar="DIR", help="export every frame as a POV-Ray scene, with DIR/collage.ini")
    p.add_argument("--alembic", metavar="OUT.abc", help="export the collage's parts, deformed on every frame, as Alembic")
    p.add_argument("--usd", metavar="OUT.usdc", help="export the collage's parts, deformed on every frame, as USD")
    p.set_defaults(run=cmd_bake)
    return p


def check_bake_arguments(args):
    """The checks of ``bake``'s arguments among themselves (output kinds, --frame with --render, --object with a
    scene file), before anything is read."""
    if not str(args.output).endswith(".blend"):
        raise animcollage.InputError(f"{args.output}: the output of bake must be a .blend file")
    if args.frame is not None and args.render is None:
        raise animcollage.InputError("--frame goes with --render PNG")
    if args.object is not None and Path(args.input).suffix.lower() not in animcollage.io.SCENE_FILES:
        raise animcollage.InputError(f"--object goes with a scene file ({', '.join(animcollage.io.SCENE_FILES)}), "
                                     f"not {args.input}")
    if args.alembic is not None and not args.alembic.lower().endswith(".abc"):
        raise animcollage.InputError(f"{args.alembic}: --alembic writes an .abc file")
    if args.usd is not None and Path(args.usd).suffix.lower() not in collage_export.USD_SUFFIXES:
        raise animcollage.InputError(f"{args.usd}: --usd writes a {', '.join(collage_export.USD_SUFFIXES)} file")


def cmd_bake(args):
    """``bake``: the pipeline, baked into a .blend (optionally rendered and exported); the summary line."""
    cli = animcollage.cli
    check_bake_arguments(args)
    settings = animcollage.settings.from_arguments(args)
    with cli.Progress(args.quiet) as progress:
        collage = bake_file.bake_input(
            args.input, args.output, settings, object_name=args.object, base=args.base, fps=args.fps,
            z_up=args.z_up, segmentation=args.segmentation, assignments=cli.parse_assignments(args.assign),
            render_png=args.render, render_frame=1 if args.frame is None else args.frame,
            render_folder=args.render_animation, pov_folder=args.pov, alembic=args.alembic, usd=args.usd,
            progress=progress)
    if args.timings:
        cli.write_json(args.timings, collage.timings)
    cli.print_summary(collage, args.output)


def main(argv, prog=COMMAND) -> int:
    """Run one command line ``argv`` (``prog`` names it in usage lines): ``bake …`` here, ``batch …``
    (:func:`batch.main`), every other command the core's (:func:`animcollage.cli.main`). Returns the exit code."""
    if argv[:1] == ["bake"]:
        return animcollage.cli.run(bake_parser(f"{prog} bake"), argv[1:])
    if argv[:1] == ["batch"]:
        return batch.main(argv[1:], prog=f"{prog} batch")
    return animcollage.cli.main(argv)


def command(argv) -> int:
    """``blender -c animcollage COMMAND …`` on the arguments after ``animcollage`` (:func:`main`). Returns the exit
    code (``--help`` too, instead of leaving Blender at once)."""
    try:
        return main(argv, prog=f"blender -c {COMMAND}")
    except SystemExit as done:  # argparse's --help
        return done.code or 0
