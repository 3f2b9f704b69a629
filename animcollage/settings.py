"""Every knob of the pipeline, defined once: default, range, unit and help text.

:class:`Settings` is the one place a default lives. The command line (:mod:`.cli`), the
batch job keys and the Blender panel's properties take their options from :data:`OPTIONS`
(a test checks the panel against it), and every stage function's default reads
:data:`DEFAULTS`. Sizes are relative to the data where the data sets the scale: the cage
offset defaults to a share of the bounding-box diagonal, the cage and fit constants are in
voxels of the cell or ratios.
"""

import argparse
from dataclasses import dataclass, field, fields, replace

from .errors import InputError


def _option(default, help, unit="", low=None, high=None, cli=None):
    """A :class:`Settings` field with its help, unit, range [low, high] and command-line flag."""
    return field(default=default, metadata=dict(help=help, unit=unit, low=low, high=high, cli=cli))


@dataclass(frozen=True)
class Settings:
    """The pipeline's parameters (scikit-learn style: explicit, seeded, no hidden state).

    Build one with keywords (``Settings(k=35, seed=2)``), from a mapping
    (:meth:`from_mapping`, for batch jobs) or with :meth:`replace`; :meth:`check` validates
    every value against its range and raises :class:`InputError` naming the option.
    """

    k: object = _option("auto", "patch count, or 'auto' to let the eigengap choose", "patches", 1, None, "-k")
    samples: int = _option(1500, "sample vertices whose motion is clustered", "vertices", 2, None, "--samples")
    seed: int = _option(0, "random seed; same seed, same result", "", 0, None, "--seed")
    representatives: int = _option(4, "representative frames per cell that matching sums over", "frames", 1, None,
                                   "--representatives")
    offset: object = _option(None, "cage offset radius; larger is stiffer (default: offset_share of the "
                                   "bounding-box diagonal)", "scene units", 0.0, None, "--offset")
    offset_share: float = _option(0.015, "cage offset when none is given, as a share of the bounding-box "
                                         "diagonal of frame 0", "of the diagonal", 0.0, 1.0)
    # 3 at least: at 2, Blender 5.0.1 crashed re-binding and removing parts in the panel's stages
    precision: int = _option(4, "MeshDeform bind precision (binding time grows steeply with it)", "",
                             3, 10, "--precision")
    shapes: object = _option(None, "comma-separated shape names or tags to match from (default: all)", "", None, None,
                             "--shapes")
    shapes_dir: object = _option(None, "folder of user shapes (OBJ, glTF, PLY, STL or OFF files) added to the "
                                       "built-in library", "", None, None,
                                 "--shapes-dir")
    conform: float = _option(0.7, "how far each fitted shape is bent toward its cell's surface: 0 keeps the "
                                  "library shape as it is (the paper), 1 wraps it onto the cell; above 0, "
                                  "fully where the shape sticks out of the body",
                             "share of the gap", 0.0, 1.0, "--conform")
    # fill and candidates chosen on every bench/quality row once the cells held 95 % of the body
    # (ribbon closure): fill 4 with 3 candidates left horse/fruit to 4 of its 11 fruits, one on 31 % of the parts
    fill: float = _option(3.0, "weight of coverage against precision in the fit's scale search", "", 0.0, None)
    max_stretch: float = _option(2.0, "bound on uneven scaling of a fitted shape (largest / smallest axis scale)",
                                 "", 1.0, None)
    candidates: int = _option(4, "best descriptor matches per cell that are fitted and ranked by how well they fit",
                              "shapes", 1, None)
    repetition: float = _option(0.5, "cost of reusing a shape, times the share of cells already using it "
                                      "(variety; 0: none)", "", 0.0, None)
    cage_resolution: int = _option(48, "voxels along a cell's longest side when its offset cage is built",
                                   "voxels", 8, 512)
    cage_vertices: int = _option(300, "vertex budget of an offset cage (weights and binding cost grow with it)",
                                 "vertices", 20, None)
    viewport_vertices: int = _option(400, "vertex budget of a baked part in the viewport: a larger shape plays "
                                          "as a decimated copy there, renders show it whole (playback cost "
                                          "grows with it)", "vertices", 20, None, "--viewport-vertices")

    def replace(self, **changes) -> "Settings":
        """A copy with ``changes`` applied (unknown names raise InputError)."""
        unknown = set(changes) - NAMES
        if unknown:
            raise InputError(f"unknown setting(s) {', '.join(sorted(unknown))}")
        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, values: dict, where: str = "settings") -> "Settings":
        """Settings from a dict such as a batch job's style; ``where`` names it in error messages."""
        unknown = set(values) - NAMES
        if unknown:
            raise InputError(f"{where}: unknown option(s) {', '.join(sorted(unknown))}")
        return cls(**values).check(where)

    def check(self, where: str = "settings") -> "Settings":
        """These settings with every value validated (type and range) and normalised; raises InputError."""
        from .segment.stage import parse_k

        values = {}
        for f in fields(self):
            value, low, high = getattr(self, f.name), f.metadata["low"], f.metadata["high"]
            if f.name == "k" and isinstance(value, str):
                value = parse_k(value)
            if value is None or value == "auto" and f.name == "k":
                values[f.name] = value
                continue
            if f.name in ("shapes", "shapes_dir"):
                if not isinstance(value, str):
                    raise InputError(f"{where}: {f.name} must be text, got {value!r}")
                values[f.name] = value
                continue
            whole = f.name == "k" or isinstance(f.default, int)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or (whole and value != int(value)):
                raise InputError(f"{where}: {f.name} must be {'a whole number' if whole else 'a number'}, "
                                 f"got {value!r}")
            value = int(value) if whole else float(value)
            if f.name == "offset" and not value > 0:
                raise InputError(f"{where}: offset must be positive, got {value}")
            if (low is not None and value < low) or (high is not None and value > high):
                span = f"{low}..{high}" if high is not None else f">= {low}"
                raise InputError(f"{where}: {f.name} must be {span}, got {value}")
            values[f.name] = value
        return replace(self, **values)

    def offset_radius(self, diagonal: float) -> float:
        """The cage offset in scene units for data whose frame-0 bounding-box diagonal is ``diagonal``."""
        return float(self.offset) if self.offset is not None else self.offset_share * float(diagonal)


OPTIONS = {f.name: f for f in fields(Settings)}
"""Every setting's dataclass field: ``.default`` and ``.metadata`` (help, unit, low, high, cli)."""
NAMES = frozenset(OPTIONS)
DEFAULTS = Settings()
"""The defaults, for stage functions' keyword defaults."""


def help_text(name: str, default: bool = True) -> str:
    """The help of option ``name`` with its unit and (if ``default``) its default, as the command line shows it."""
    meta, value = OPTIONS[name].metadata, OPTIONS[name].default
    notes = [meta["unit"]] if meta["unit"] and name != "k" else []
    if default and value is not None:
        notes.append(f"default {value}")
    return meta["help"] + (f" ({'; '.join(notes)})" if notes else "")


def add_arguments(parser, names, required=()):
    """Add the command-line options of settings ``names`` to an argparse ``parser``.

    Each takes its flag, help and default from :data:`OPTIONS`; ``required`` names must be given
    (have no default; in a mutually exclusive group, the group says whether one must be given).
    Values are checked later by :meth:`Settings.check` (via :func:`from_arguments`).
    """
    for name in names:
        f = OPTIONS[name]
        flags = [f.metadata["cli"]] + (["-r"] if name == "representatives" else [])
        kind = float if name == "offset" or isinstance(f.default, float) else int if isinstance(f.default, int) else str
        extra = dict(default=f.default) if name not in required else (
            dict(required=True) if isinstance(parser, argparse.ArgumentParser) else {})
        parser.add_argument(*sorted(flags, key=len), dest=name, type=kind,
                            help=help_text(name, name not in required).replace("%", "%%"), **extra)


def from_arguments(args, base: Settings = DEFAULTS) -> Settings:
    """Settings from parsed arguments: every attribute of ``args`` that names a setting and is given (not None)."""
    return base.replace(**{n: getattr(args, n) for n in NAMES if getattr(args, n, None) is not None}).check(
        "command line")
