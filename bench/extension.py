"""The extension's Blender layer for the benchmarks: the repo root loaded as the extension package it is."""

import importlib
import importlib.util
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def blender_module(name):
    """A module of the extension's Blender layer (e.g. "operators.bake_file"), the repo root loaded as the package."""
    if "animcollage_extension" not in sys.modules:
        spec = importlib.util.spec_from_file_location("animcollage_extension", ROOT / "__init__.py",
                                                      submodule_search_locations=[str(ROOT)])
        sys.modules[spec.name] = package = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(package)
    return importlib.import_module(f"animcollage_extension.{name}")
