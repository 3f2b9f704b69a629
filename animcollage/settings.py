"""Every knob of the pipeline, defined once: default, range, unit, help text, and where it was chosen.

:class:`Settings` is the one place a default lives. The command line (:mod:`.cli`), the batch job keys
and the Blender panel's properties take their options from :data:`OPTIONS` (a test checks the panel
against it); the stages take a Settings object (``segment(anim, settings)``, ``build_cells(anim, labels,
settings)``, ``fit_cells(cells, shapes, settings)``, ``animate_parts(…, settings)``), and no function
default repeats a value of it. The artist's knobs have a command-line flag; the expert ones (the
segmentation's, the cells', the fit's and the animation's tuned constants) are reached by
``--set NAME=VALUE``. Sizes are relative to the data where the data sets the scale: the cage offset
defaults to a share of the bounding-box diagonal, the other constants are ratios or voxels of a cell.
Each field's metadata says on which inputs its value was chosen (``chosen``).
"""

import argparse
from dataclasses import dataclass, field, fields, replace

from .errors import InputError


def _option(default, help, unit="", low=None, high=None, cli=None, chosen=""):
    """A :class:`Settings` field with its help, unit, range [low, high], command-line flag (None: an expert knob,
    ``--set NAME=VALUE``) and where its value was chosen."""
    return field(default=default, metadata=dict(help=help, unit=unit, low=low, high=high, cli=cli, chosen=chosen))


def parse_k(text: str):
    """A ``-k`` value: ``"auto"``, or an integer (its range is checked by :meth:`Settings.check`)."""
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise InputError(f"-k must be an integer or 'auto', got {text!r}") from None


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
    conform: float = _option(0.9, "how far each fitted shape is bent toward its cell's surface: 0 keeps the "
                                  "library shape as it is (the paper), 1 wraps it onto the cell; above 0, "
                                  "fully where the shape sticks out of the body",
                             "share of the gap", 0.0, 1.0, "--conform",
                             chosen="every bench/quality row but face, corpus included, against 0.5, 0.8 and 1: the "
                                    "most bend whose mean deviation R stays within 0.1 on every row")
    fill: float = _option(3.0, "weight of coverage against precision in the fit's scale search", "", 0.0, None,
                          chosen="every bench/quality row, with candidates")
    max_stretch: float = _option(2.0, "bound on uneven scaling of a fitted shape (largest / smallest axis scale)",
                                 "", 1.0, None)
    candidates: int = _option(4, "best descriptor matches per cell that are fitted and ranked by how well they fit",
                              "shapes", 1, None, chosen="every bench/quality row, with fill")
    repetition: float = _option(0.5, "cost of reusing a shape, times the share of cells already using it "
                                      "(variety; 0: none)", "", 0.0, None)
    max_share: float = _option(0.3, "share of the cells one shape may take while the cells have other candidates "
                                    "(beyond it, each further cell costs a whole IoU)", "of the cells", 0.0, 1.0,
                               chosen="the collage's variety goal (issue 29: dominant shape share <= 30 %)")
    cage_resolution: int = _option(48, "voxels along a cell's longest side when its offset cage is built",
                                   "voxels", 8, 512)
    cage_vertices: int = _option(300, "vertex budget of an offset cage (weights and binding cost grow with it)",
                                 "vertices", 20, None)
    viewport_vertices: int = _option(400, "vertex budget of a baked part in the viewport: a larger shape plays "
                                          "as a decimated copy there, renders show it whole (playback cost "
                                          "grows with it)", "vertices", 20, None, "--viewport-vertices")
    # intake (animcollage.intake)
    weld: float = _option(1e-6, "vertices within this share of the diagonal of each other in every frame are welded",
                          "of the diagonal", 0.0, 1e-2, chosen="the issue's rule: file rounding, not an artist's gap")
    zero_area: float = _option(1e-12, "triangles below this share of the squared diagonal in every frame are dropped",
                               "of the diagonal squared", 0.0, 1e-4, chosen="the issue's rule")
    # segmentation (animcollage.segment)
    neighbours: int = _option(7, "which most similar sample sets each sample's affinity scale", "samples", 1, None,
                              chosen="Zelnik-Manor and Perona's value (2004)")
    max_k: int = _option(40, "largest patch count that k=auto may choose", "patches", 2, None,
                         chosen="above the paper's k=35 for the horse")
    oversegment: float = _option(1.5, "clusters per patch that k-means makes before their pieces merge down to k",
                                 "", 1.0, None, chosen="horse (k=17, 35), lion, pdance (k=11, 17), creature, cylinder, "
                                                       "seeds 0-1, against 1 and 2")
    min_patch: float = _option(0.2, "pieces of a cluster smaller than this share of a mean patch fold into a "
                                    "neighbour", "of a mean patch", 0.0, 1.0,
                               chosen="horse (k=17, 25, 35), lion, pdance, creature, cylinder, seeds 0-2, against 0, "
                                      "0.1, 0.3 and 0.5")
    smoothness: float = _option(0.1, "price of patch boundary in refinement: a mean edge length of it costs this share "
                                     "of a triangle's mean fit cost", "", 0.0, None,
                                chosen="cylinder, creature, six quadrupeds, the corpus, horse k=17/35, lion, cat, "
                                       "against 0.05, 0.15, 0.25 (the cylinder's ARI is the same from 0.05 to 0.15)")
    min_share: float = _option(0.25, "refinement never shrinks a patch below this share of a mean patch",
                               "of a mean patch", 0.0, 1.0, chosen="horse, lion, pdance, creature, cylinder")
    merge_rounds: int = _option(2, "most rounds of refinement of the clusters' pieces before they merge down to k "
                                   "(their borders onto the joints)", "rounds", 0, None,
                                chosen="six generated quadrupeds, corpus animal/character/icosphere, horse k=17 and 35, "
                                       "cylinder: 2 as good as 6, against 0")
    refine_rounds: int = _option(4, "most rounds of rigid fits and boundary moves in refinement", "rounds", 0, None,
                                 chosen="with min_patch, against 10; 4 after merge_rounds as good as 6 on its rows")
    # cells (animcollage.cells)
    sheet: float = _option(0.07, "a patch thinner than this share of its breadth is a sheet (rides its cell's "
                                 "surface)", "of the breadth", 0.0, 1.0,
                           chosen="every sequence of ../shared/data (the chicken's feathers below, every other cell "
                                  "well above); checked on the corpus")
    depth_frames: int = _option(1, "frames where the cells' medial depth is measured, spread over the sequence, the "
                                   "depth of a frame between them interpolated (1: the reference frame's depth in "
                                   "every frame; more for a body whose thickness changes: a melting, squashing or "
                                   "growing body, a segmentation transferred from another motion)", "frames", 1, None,
                                chosen="1 on horse, lion, cylinder (per-frame depths lower their coverage: an "
                                       "articulated body's depths jitter from pose to pose); 4 or 16 raise horse-melt's "
                                       "coverage, IoU and kappa")
    closure_area: float = _option(3.0, "most area a loop's closure may take, times a flat fan across the loop",
                                  "", 1.0, None, chosen="the issue's bound")
    closure_shallowest: float = _option(0.125, "shallowest closure, a share of the way down to the skeleton, before "
                                               "a flat fan", "", 0.0, 1.0, chosen="three halvings")
    min_volume_ratio: float = _option(1e-3, "a closure of less volume than this times its patch's area^1.5 in some "
                                            "frame is degenerate (its loops go less deep; closed as a shell where "
                                            "flat fans leave it that little too)", "", 0.0, None)
    shell_thickness: float = _option(0.05, "least thickness of a shell, a share of the square root of its patch's "
                                           "area", "", 0.0, None)
    # fit (animcollage.fit)
    icp_iterations: int = _option(8, "most ICP iterations of a fit", "iterations", 1, None,
                                  chosen="the horse's fits, and every bench/quality row against 6 and 10")
    icp_samples: int = _option(400, "surface samples of the shape and of the cell for ICP", "samples", 10, None,
                               chosen="every bench/quality row, against 600")
    protrusion_weight: float = _option(1.0, "weight of a shape's share outside the body: against its IoU with its cell "
                                            "when candidates are ranked, against the fill score in the fit's scale "
                                            "search", "", 0.0, None,
                                       chosen="with spill and protrusion_tolerance, against 0.5 and 2")
    spill: float = _option(0.5, "share of the fit's precision measured against the body rather than the cell: a shape "
                                "may reach into the neighbouring cells (they then overlap), hardly out of the body",
                           "", 0.0, 1.0, chosen="horse, cat, pcow and the corpus's cylinder, animal and torus, against "
                                                "0 and 1")
    protrusion_tolerance: float = _option(0.0, "share of a shape that may lie outside the body before the fit's "
                                                "scale search counts it against the shape", "", 0.0, 1.0,
                                          chosen="with spill, against 0.05 and 0.15")
    stretch_weight: float = _option(0.05, "weight of a candidate's stretch (log of largest / smallest axis scale, over "
                                          "log max_stretch)", "", 0.0, None)
    press_inset: float = _option(0.05, "depth a sheet's shape is pressed beneath its surface", "of its thickness",
                                 0.0, 1.0, chosen="the chicken's sheets, against 0.15")
    conform_steps: int = _option(3, "steps of the bend toward the cell; each closes the same share of the remaining "
                                    "gap", "steps", 1, None)
    conform_samples: int = _option(750, "surface samples of the shape and of the cell per bending step", "samples",
                                   10, None, chosen="every bench/quality row, against 1500")
    conform_neighbours: int = _option(16, "samples whose pulls a vertex averages when bent (the bend is smooth at "
                                          "that scale)", "samples", 1, None, chosen="with conform_samples")
    conform_smoothing: int = _option(10, "times each vertex's bend is averaged with its neighbours'", "passes", 0,
                                     None)
    max_deviation: float = _option(0.1, "largest non-affine deviation R of a placed shape bound by a cage (RMS of its "
                                        "distance to its best affine image of the library shape, over that image's "
                                        "RMS radius): the bend is taken back until it holds", "", 0.0, None,
                                   chosen="horse, lion, cat, chicken, cylinder and the corpus's torus and suzanne "
                                          "(blend, abc, obj), against 0.25 and no bound (bench/RESULTS.md)")
    max_anisotropy: float = _option(3.0, "largest anisotropy (largest / smallest singular value) of a placed shape's "
                                         "best affine map from the library shape, for a shape bound by a cage: the "
                                         "bend is taken back until it holds", "", 1.0, None,
                                    chosen="issue 29's bound of a recognisable shape (kappa <= 3)")
    # animation (animcollage.animate)
    stray: float = _option(0.1, "how far a stiff part may stray from its cell's motion, a share of the cell's "
                                "thickness plus the cage offset", "", 0.0, None,
                           chosen="the horse's stiffness line and the chicken's parts out of its body, against 0.25")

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


def add_expert_argument(parser):
    """Add ``--set NAME=VALUE`` (repeatable) to an argparse ``parser``: any setting, the expert ones too."""
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="expert",
                        help="any setting by name, e.g. --set sheet=0.05 (repeatable; see animcollage.settings)")


def _expert(items) -> dict:
    """``["sheet=0.05", …]`` as {name: value}, numbers as floats (:meth:`Settings.check` makes whole ones int);
    InputError naming a bad item."""
    out = {}
    for item in items:
        name, _, text = (part.strip() for part in item.partition("="))
        if name not in OPTIONS or not text:
            raise InputError(f"--set {item!r}: expected NAME=VALUE with NAME a setting "
                             f"({', '.join(sorted(NAMES))})")
        if name in ("k", "shapes", "shapes_dir"):
            out[name] = text
            continue
        try:
            out[name] = float(text)
        except ValueError:
            raise InputError(f"--set {item!r}: {name} takes a number") from None
    return out


def from_arguments(args, base: Settings = DEFAULTS) -> Settings:
    """Settings from parsed arguments: every attribute of ``args`` that names a setting and is given (not None),
    and the ``--set`` items (:func:`add_expert_argument`)."""
    given = {n: getattr(args, n) for n in NAMES if getattr(args, n, None) is not None}
    return base.replace(**given, **_expert(getattr(args, "expert", []))).check("command line")
