"""Run the ``animcollage`` command line inside a Blender install:

    blender -b --python animcollage_cli.py -- bake INPUT -k 35 -o OUT.blend

Everything after ``--`` is what ``python -m animcollage`` takes. Blender's Python needs the
core's packages (scipy, scikit-learn, trimesh, scikit-image): installing the extension
(``make extension``) brings them, or ``pip install`` them into Blender's Python.
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from animcollage.cli import main  # noqa: E402

argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
code = main(argv)
if code:
    sys.exit(code)
