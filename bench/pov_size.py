"""Bytes of the collage's exports: POV-Ray per frame (issue 14), Alembic and USD against the positions (issue 30).

    .venv/bin/python bench/pov_size.py [--only demo,horse,cow] [--formats pov,alembic,usd] [--options]
                                       [--out out/bench-pov]

Each sequence is baked as a user does (``python -m animcollage bake … -o X.blend`` with ``--pov DIR``,
``--alembic X.abc``, ``--usd X.usdc`` as it has them, default settings): the demo creature (k=auto,
POV-Ray), the galloping horse (k=35, all three) and the cow (``../shared/data/pcow/pcow.abc``, a scene
file read through Blender's Alembic importer, k=12, Alembic and USD).

POV-Ray: the frame scenes, and the part include files written once (shared by all frames: their bytes
per frame are ``include bytes / frames``). Checks that the demo stays within 1.5 MB a frame and that
``povray collage.ini`` parses every frame (rendering the first and last at 64×36).

Alembic and USD (issue 30): the file's size over the bytes of the parts' positions alone (the parts'
vertices × frames × 12 bytes: float32 x, y, z), ``x positions``, with the goal <= 1.5 x (the issue
measured 183 MB = 5.1 x on the horse, 397 MB on the cow); USD's images written beside the file
(``textures/``) are counted apart. The parts' vertices and frames are read from the baked .blend
in bpy (each render-visible part's mesh: MeshDeform keeps its vertex count; the export's edge split at sharp
edges adds vertices to the file, not to the positions counted).

With ``--options``, where the bytes go: the baked .blend is opened again and its parts exported by
Blender's exporters with the arguments the bake used before issue 30 (``operators.collage_export``
without its edge split and with normals: "as baked" is the old export) and one option changed at a time (Alembic: ``normals``, ``uvs``, ``orcos`` (generated coordinates),
``export_custom_properties`` off; USD: ``export_normals``, ``export_uvmaps``, ``export_materials``,
``export_custom_properties`` off), then all of them off together (what is left: positions, topology,
transforms), then none off but every shape smooth-shaded (its sharp edges cleared, so that its normals
are the points', not the face corners': the baked shapes have sharp edges, ``materials.SHARP_ANGLE``):
each variant's size and its ``x positions``. A file can be smaller than the positions: both formats
store a sample equal to an earlier one once (the horse repeats 5 of its 48 poses exactly, and a cell
its own pose more often).
"""

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
DATA = ROOT.parent / "shared" / "data"

from bench.extension import blender_module  # noqa: E402  (the extension's Blender layer: operators.compat)

SEQUENCES = {"demo": (["demo", "-k", "auto"], ("pov",)),
             "horse": ([str(DATA / "horse-gallop"), "-k", "35"], ("pov", "alembic", "usd")),
             "cow": ([str(DATA / "pcow" / "pcow.abc"), "-k", "12"], ("alembic", "usd"))}
"""Per sequence: its arguments of ``bake`` and the exports it is measured with."""
LIMIT = 1.5e6
"""Bytes per frame the demo's POV-Ray export may take."""
POSITIONS_GOAL = 1.5
"""An Alembic or USD file's bytes over its parts' positions (vertices × frames × 12), at most (issue 30)."""
OPTIONS = {"alembic": ("normals", "uvs", "orcos", "export_custom_properties"),
           "usd": ("export_normals", "export_uvmaps", "export_materials", "export_custom_properties")}
"""The exporters' options switched off one at a time (and all together) by ``--options``."""


def measure(blend, out, options):
    """In bpy: the parts' vertices and frames of the baked ``blend``; with ``options``, the sizes of the exports
    with each option of :data:`OPTIONS` off (into folder ``out``). Prints one JSON line."""
    import bpy

    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    cell = blender_module("operators.names").CELL
    parts = [o for o in scene.objects if o.type == 'MESH' and cell in o and not o.hide_render]
    result = dict(parts=len(parts), vertices=sum(len(o.data.vertices) for o in parts),
                  frames=scene.frame_end - scene.frame_start + 1, variants={})
    if options:
        compat = blender_module("operators.compat")
        layer = bpy.context.view_layer
        for obj in layer.objects:
            obj.select_set(obj in parts)
        layer.objects.active = parts[0]
        for kind in options:
            changed = [(name,) for name in OPTIONS[kind]] + [OPTIONS[kind]]
            for off in [()] + changed:
                path = Path(out) / kind / ("-".join(off) or "as-baked") / ("x.abc" if kind == "alembic" else "x.usdc")
                path.parent.mkdir(parents=True, exist_ok=True)
                flags = {name: False for name in off}
                if kind == "alembic":
                    bpy.ops.wm.alembic_export(filepath=str(path), selected=True, start=scene.frame_start,
                                              end=scene.frame_end, evaluation_mode='RENDER', as_background_job=False,
                                              **flags)
                else:
                    bpy.ops.wm.usd_export(filepath=str(path), selected_objects_only=True, export_animation=True,
                                          evaluation_mode='RENDER', convert_world_material=False,
                                          **compat.usd_texture_export(), **flags)
                result["variants"].setdefault(kind, []).append((" + ".join(off) or "as baked", path.stat().st_size))
        for obj in parts:  # every option on again, the shapes smooth: their normals on the points, not the corners
            obj.data.shade_smooth()
            if "sharp_edge" in obj.data.attributes:
                obj.data.attributes.remove(obj.data.attributes["sharp_edge"])
        domains = {obj.data.normals_domain for obj in parts}
        for kind in options:
            path = Path(out) / kind / "smooth" / ("x.abc" if kind == "alembic" else "x.usdc")
            path.parent.mkdir(parents=True, exist_ok=True)
            if kind == "alembic":
                bpy.ops.wm.alembic_export(filepath=str(path), selected=True, start=scene.frame_start,
                                          end=scene.frame_end, evaluation_mode='RENDER', as_background_job=False)
            else:
                bpy.ops.wm.usd_export(filepath=str(path), selected_objects_only=True, export_animation=True,
                                      evaluation_mode='RENDER', convert_world_material=False,
                                      **compat.usd_texture_export())
            result["variants"][kind].append((f"none; shapes smooth (normals on the {'/'.join(domains).lower()}s)",
                                             path.stat().st_size))
    print(json.dumps(result), flush=True)


def pov_row(name, pov):
    """Print the POV-Ray export's bytes a frame, parse its first and last frames; the bytes a frame."""
    frames = sorted(pov.glob("frame_*.pov"))
    scenes = sum(p.stat().st_size for p in frames)
    shared = sum(p.stat().st_size for p in pov.glob("part_*.inc"))
    per_frame = (scenes + shared) / len(frames)
    print(f"{name}: {len(frames)} frames, {scenes / len(frames) / 1e6:.2f} MB a frame scene + "
          f"{shared / 1e6:.2f} MB of part includes once = {per_frame / 1e6:.2f} MB a frame", flush=True)
    last = int(frames[-1].stem.split("_")[1])
    for frame in (int(frames[0].stem.split("_")[1]), last):
        subprocess.run(["povray", "-D", "+FN", "collage.ini", f"+SF{frame}", f"+EF{frame}", "+W64", "+H36", "-A"],
                       cwd=pov, check=True, capture_output=True)
    return per_frame


def ratio(size, positions):
    value = size / positions
    return f"{value:.2f}" + ("" if value <= POSITIONS_GOAL else " !")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(SEQUENCES), help=f"comma-separated, of {', '.join(SEQUENCES)}")
    parser.add_argument("--formats", default="pov,alembic,usd", help="comma-separated, of pov, alembic, usd")
    parser.add_argument("--options", action="store_true", help="also the sizes with each exporter option off")
    parser.add_argument("--out", default=str(ROOT / "out" / "bench-pov"))
    parser.add_argument("--measure", nargs=3, metavar=("BLEND", "OUT", "KINDS"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.measure:
        blend, out, kinds = args.measure
        return measure(blend, out, [k for k in kinds.split(",") if k])
    formats = set(args.formats.split(","))
    ok, rows, variants = True, [], []
    for name in args.only.split(","):
        arguments, exports = SEQUENCES[name]
        exports = [e for e in exports if e in formats]
        if not exports:
            continue
        folder = Path(args.out) / name
        files = {"alembic": folder / f"{name}.abc", "usd": folder / f"{name}.usdc"}
        outputs = {"pov": ["--pov", str(folder / "pov")], "alembic": ["--alembic", str(files["alembic"])],
                   "usd": ["--usd", str(files["usd"])]}
        subprocess.run([sys.executable, "-m", "animcollage", "bake", *arguments, "--quiet",
                        "-o", str(folder / f"{name}.blend"), *(a for e in exports for a in outputs[e])],
                       cwd=ROOT, check=True)
        if "pov" in exports:
            per_frame = pov_row(name, folder / "pov")
            if name == "demo" and per_frame > LIMIT:
                print(f"demo: {per_frame / 1e6:.2f} MB a frame is over {LIMIT / 1e6} MB !")
                ok = False
        kinds = [e for e in exports if e != "pov"]
        if not kinds:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            run = subprocess.run([sys.executable, __file__, "--measure", str(folder / f"{name}.blend"), tmp,
                                  ",".join(kinds) if args.options else ""],
                                 cwd=ROOT, check=True, capture_output=True, text=True)
        m = json.loads(next(line for line in run.stdout.splitlines() if line.startswith("{")))
        positions = m["vertices"] * m["frames"] * 12
        for kind in kinds:
            size = files[kind].stat().st_size
            textures = sum(p.stat().st_size for p in (folder / "textures").rglob("*") if p.is_file()) \
                if kind == "usd" and (folder / "textures").is_dir() else 0
            rows.append(f"| {name} | {kind} | {m['parts']} | {m['vertices']} | {m['frames']} | {positions / 1e6:.1f} | "
                        f"{size / 1e6:.1f} | {ratio(size, positions)} | {textures / 1e6:.1f} | <= {POSITIONS_GOAL} |")
            for variant, bytes_ in m["variants"].get(kind, []):
                variants.append(f"| {name} | {kind} | {variant} | {bytes_ / 1e6:.1f} | {bytes_ / positions:.2f} |")
    if rows:
        print("\n| sequence | format | parts | part vertices | frames | positions MB | file MB | x positions | "
              "textures MB | goal |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|")
        print("\n".join(rows))
    if variants:
        print("\nWith exporter options off (the export before issue 30 otherwise: normals, no edge split):\n\n"
              "| sequence | format | options off | file MB | x positions |\n|---|---|---|---:|---:|")
        print("\n".join(variants))
    if rows:
        print(f"\n'!' marks a missed goal: Alembic and USD files <= {POSITIONS_GOAL} x the parts' positions "
              "(vertices x frames x 12 bytes).")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
