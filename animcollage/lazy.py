"""Packages that load their modules on first use (PEP 562), so that importing one is cheap."""

import importlib


def lazy_attributes(package: str, modules, names=None):
    """A module ``__getattr__`` for package ``package``: ``package.<module>`` imports that module of ``modules``
    the first time it is asked for, and ``package.<name>`` of ``names`` (a mapping name -> module) gets ``name``
    from its module."""
    modules, names = set(modules), dict(names or {})

    def __getattr__(attribute):
        if attribute in modules:
            return importlib.import_module(f".{attribute}", package)
        if attribute in names:
            return getattr(importlib.import_module(f".{names[attribute]}", package), attribute)
        raise AttributeError(f"module {package!r} has no attribute {attribute!r}")

    return __getattr__
