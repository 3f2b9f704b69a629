"""The ``animcollage`` command line with Blender: every command of ``python -m animcollage``, and ``bake``.

    blender -b --python animcollage_cli.py -- bake INPUT -k 35 -o OUT.blend
    python animcollage_cli.py -- bake INPUT -k 35 -o OUT.blend          (the bpy module)
    blender -c animcollage bake INPUT -k 35 -o OUT.blend                (the extension installed: no checkout)

Everything after ``--`` is one command line of the extension's ``operators.commands``: ``bake``
(which ``python -m animcollage bake`` hands to this script), ``batch``, or any command of
``python -m animcollage``. Blender's Python needs the core's packages (scipy, scikit-learn, trimesh,
scikit-image): installing the extension (``make extension``) brings them, or ``pip install``
them into Blender's Python. This folder is loaded as the extension package it is.
"""

import importlib.util
import sys
from pathlib import Path

_spec = importlib.util.spec_from_file_location("animcollage_extension", Path(__file__).with_name("__init__.py"),
                                               submodule_search_locations=[str(Path(__file__).parent)])
sys.modules[_spec.name] = _extension = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_extension)

code = importlib.import_module(f"{_spec.name}.operators.commands").main(
    sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
if code:
    sys.exit(code)
