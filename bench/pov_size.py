"""Bytes per frame of the POV-Ray export (issue 14: at most 1.5 MB a frame).

    .venv/bin/python bench/pov_size.py [--only demo,horse] [--out out/bench-pov]

Each sequence is baked as a user does (``python -m animcollage bake … --pov DIR``, default
settings, k as in bench/quality.py) and the export's bytes are counted: the frame scenes, and
the part include files written once (shared by all frames: their bytes per frame are
``include bytes / frames``). Checks that the demo stays within 1.5 MB a frame and that
``povray collage.ini`` parses every frame (rendering the first and last at 64×36).
"""

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEQUENCES = {"demo": ["demo", "-k", "auto"], "horse": [str(ROOT.parent / "shared/data/horse-gallop"), "-k", "35"]}
LIMIT = 1.5e6
"""Bytes per frame the demo may take."""


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="demo,horse")
    parser.add_argument("--out", default=str(ROOT / "out" / "bench-pov"))
    args = parser.parse_args()
    ok = True
    for name in args.only.split(","):
        folder = Path(args.out) / name
        subprocess.run([sys.executable, "-m", "animcollage", "bake", *SEQUENCES[name], "--quiet",
                        "-o", str(folder / f"{name}.blend"), "--pov", str(folder / "pov")], cwd=ROOT, check=True)
        pov = folder / "pov"
        frames = sorted(pov.glob("frame_*.pov"))
        scenes = sum(p.stat().st_size for p in frames)
        shared = sum(p.stat().st_size for p in pov.glob("part_*.inc"))
        per_frame = (scenes + shared) / len(frames)
        print(f"{name}: {len(frames)} frames, {scenes / len(frames) / 1e6:.2f} MB a frame scene + "
              f"{shared / 1e6:.2f} MB of part includes once = {per_frame / 1e6:.2f} MB a frame")
        last = int(frames[-1].stem.split("_")[1])
        for frame in (int(frames[0].stem.split("_")[1]), last):
            subprocess.run(["povray", "-D", "+FN", "collage.ini", f"+SF{frame}", f"+EF{frame}", "+W64", "+H36", "-A"],
                           cwd=pov, check=True, capture_output=True)
        if name == "demo" and per_frame > LIMIT:
            print(f"demo: {per_frame / 1e6:.2f} MB a frame is over {LIMIT / 1e6} MB")
            ok = False
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
