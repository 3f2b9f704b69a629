"""Command line: ``python -m animcollage COMMAND …``.

Each command is a function ``cmd_<name>(args)`` registered in :func:`build_parser`. Error
contract: bad input raises :class:`InputError`; :func:`main` prints ``error: <message>`` on
stderr and returns 2. Outputs are written atomically (``io.atomic_output``), so nothing is
left half-written.
"""

import argparse
import json
import sys

from .errors import InputError


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage mistakes through the same one-line error contract."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message}")


def _add_input(p):
    p.add_argument("input", help="OBJ frame folder, .npz, .pc2 or .mdd (with --base), or 'demo' for the demo creature")
    p.add_argument("--base", help="base OBJ giving the faces of a .pc2/.mdd point cache")
    p.add_argument("--fps", type=float, default=24.0, help="frames per second for formats without it (default 24)")


def _load(args):
    from .io import load_animation

    if args.input == "demo":
        from .creature import make_creature

        return make_creature().animation
    return load_animation(args.input, base=args.base, fps=args.fps)


def write_json(path, data):
    """Write ``data`` as indented JSON to ``path`` atomically."""
    from .io import atomic_output

    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2) + "\n")


def cmd_info(args):
    anim = _load(args)
    lo, hi = anim.bounds()
    report = anim.manifold_report()
    print(f"name:       {anim.name}")
    print(f"frames:     {anim.n_frames} at {anim.fps:g} fps")
    print(f"vertices:   {anim.n_vertices}")
    print(f"triangles:  {anim.n_faces}")
    print(f"bounds:     min {' '.join(f'{x:.4g}' for x in lo)}  max {' '.join(f'{x:.4g}' for x in hi)}")
    print(f"manifold:   {'closed' if report['closed'] else 'not closed'}; "
          f"{report['boundary_edges']} boundary edges, {report['nonmanifold_edges']} non-manifold edges, "
          f"{report['degenerate_faces']} degenerate triangles, {report['components']} component(s), "
          f"{report['unused_vertices']} unused vertices")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="animcollage", description="Animation collage: mesh animation to moving shape assembly.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("info", help="frames, vertices, triangles, bounds and manifold report of an animation")
    _add_input(p)
    p.set_defaults(run=cmd_info)

    return parser


def main(argv=None) -> int:
    """Run one command; returns the exit code (0 ok, 2 bad input)."""
    try:
        args = build_parser().parse_args(argv)
        args.run(args)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    return 0
