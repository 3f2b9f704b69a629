"""Batch bakes without the user interface (operators/batch.py), from the source tree; with the extension installed,
``blender -c animcollage batch …`` takes the same arguments.

One object of a .blend:

    blender -b scene.blend --python animcollage_batch.py -- --object Horse -k 35 -o horse-collage.blend
    python animcollage_batch.py --blend scene.blend --object Horse -k 35 -o horse-collage.blend   (bpy module)

A JSON job list of inputs × styles, with a progress line per job and a summary:

    blender -b --python animcollage_batch.py -- --jobs jobs.json

    {"output": "out/batch",
     "inputs": [{"blend": "horse.blend", "object": "Horse"}, {"path": "gallop-frames/"},
                {"path": "rig.fbx", "object": "Body"},
                {"path": "collapse-frames/", "segmentation": "gallop-seg.npz"}],
     "styles": [{"name": "fruit", "k": 35, "shapes": "fruit", "render": true},
                {"name": "steel", "k": 17, "shapes": "industrial", "offset": 0.05},
                "fruit+vegetable"]}

An input's ``segmentation`` (a ``segment`` output, e.g. of another sequence of the same mesh)
is used instead of segmenting it. A style given by its name alone is a named style (fruit,
vegetable, industrial, fruit+vegetable: its shapes, as the panel's Shapes offers them). Exit code
0, or 2 on bad input or when any job failed (the others still run). This folder is loaded as the
extension package it is.
"""

import importlib.util
import sys
from pathlib import Path

_spec = importlib.util.spec_from_file_location("animcollage_extension", Path(__file__).with_name("__init__.py"),
                                               submodule_search_locations=[str(Path(__file__).parent)])
sys.modules[_spec.name] = _extension = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_extension)

code = importlib.import_module(f"{_spec.name}.operators.batch").main(
    sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:])
if code:
    sys.exit(code)
