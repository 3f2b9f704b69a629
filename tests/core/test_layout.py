"""The packages' import graph: no module imports itself round a circle, at module level or inside a function, and the
core (``animcollage``) never imports the Blender layer. Read from the source with ``ast``; nothing is imported."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("animcollage", "operators", "panels")


def imports(root, packages=PACKAGES):
    """{module: set of the absolute names it imports} for every module below ``root``'s ``packages``.

    Counts ``import`` and ``from … import`` anywhere in a module (inside functions too); ``from . import x`` is an
    import of module ``x`` when there is one, else of the package; and ``x.y.z`` on an imported package ``x`` is an
    import of its module ``x.y`` (the packages load their modules on first use: :mod:`animcollage.lazy`).
    """
    modules = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {}
    for name, path in modules.items():
        here = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        imported, aliases = set(), {}
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                imported |= {a.name for a in node.names}
                aliases.update({a.asname or a.name.split(".")[0]: a.name if a.asname else a.name.split(".")[0]
                                for a in node.names})
            elif isinstance(node, ast.ImportFrom):
                base = ".".join(here[:len(here) - node.level + 1] + ([node.module] if node.module else []))
                if not node.level:
                    base = node.module
                for a in node.names:
                    full = f"{base}.{a.name}" if base else a.name
                    imported.add(full if full in modules else base)
                    aliases[a.asname or a.name] = full
        for node in ast.walk(tree):
            chain = []
            while isinstance(node, ast.Attribute):
                chain, node = [node.attr] + chain, node.value
            if chain and isinstance(node, ast.Name) and node.id in aliases:
                dotted = [aliases[node.id]] + chain
                known = [".".join(dotted[:n]) for n in range(len(dotted), 0, -1) if ".".join(dotted[:n]) in modules]
                imported |= set(known[:1])
        graph[name] = imported - {name}
    return graph


def import_graph(imported):
    """The graph of ``imported`` (:func:`imports`) among its own modules."""
    return {name: {m for m in names if m in imported} for name, names in imported.items()}


def circles(graph):
    """The import circles of ``graph``: its strongly connected components of more than one module (sorted lists)."""
    order, low, stack, found = {}, {}, [], []

    def visit(v):
        order[v] = low[v] = len(order)
        stack.append(v)
        for w in graph[v]:
            if w not in order:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], order[w])
        if low[v] == order[v]:
            component = stack[stack.index(v):]
            del stack[stack.index(v):]
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in order:
            visit(v)
    return found


def test_the_finder_finds_a_circle_broken_by_an_import_inside_a_function(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from . import b\n")
    (package / "b.py").write_text("def f():\n    from .a import x\n")
    (package / "c.py").write_text("from .a import b\n")
    (package / "d.py").write_text("from .. import pkg\n\ndef f():\n    return pkg.e.g\n")  # a lazy attribute
    (package / "e.py").write_text("from . import d\n")
    graph = import_graph(imports(tmp_path, ("pkg",)))
    assert graph == {"pkg": set(), "pkg.a": {"pkg.b"}, "pkg.b": {"pkg.a"}, "pkg.c": {"pkg.a"},
                     "pkg.d": {"pkg", "pkg.e"}, "pkg.e": {"pkg.d"}}
    assert circles(graph) == [["pkg.a", "pkg.b"], ["pkg.d", "pkg.e"]]


def test_no_import_circles_and_the_core_never_imports_blender():
    imported = imports(ROOT)
    graph = import_graph(imported)
    assert len(graph) > 60 and "operators.bake" in graph["operators.bake_file"]
    assert circles(graph) == []
    for module, names in imported.items():
        if module.split(".")[0] == "animcollage":
            assert not {m.split(".")[0] for m in names} & {"operators", "panels", "bpy", "mathutils", "bmesh"}, module
