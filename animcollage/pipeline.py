"""The whole pipeline (paper Sects. 4-7) as one object: run it, re-run it from a stage, keep the artist's choices.

:class:`Pipeline` holds an animation, the shape library and the :class:`~.settings.Settings`,
and the results of each stage: the segmentation's face labels, the cells, a fit per cell and
the animated parts. The command line runs it once (:func:`make_collage`); the Blender panel
keeps its results in the .blend, rebuilds a Pipeline from them for every operator and runs
one stage at a time. The rules for what survives a re-run live here, once:

- re-segmenting keeps the choices of every cell whose triangles did not change
  (:func:`kept_cells`) and drops the others;
- re-matching leaves a locked cell's fit as it is, refits a hand-picked shape, and gives
  every other cell the best of the candidate shapes.
"""

import time
from dataclasses import dataclass

import numpy as np

from .animate.collage import Collage, animate_parts
from .cells.closure import build_cells
from .errors import InputError
from .fit.stage import Fit, fit_cells
from .intake import clean
from .segment.stage import segment
from .settings import DEFAULTS, Settings

STAGES = ("segment", "cells", "fit", "animate")
"""The stages in order, under the keys of the paper's Table 1 (also the keys of ``timings``)."""


@dataclass
class Choice:
    """What the artist decided for one cell.

    Attributes
    ----------
    shape : str or None
        Shape picked by hand: matching refits it instead of ranking the candidates.
    locked : bool
        Matching keeps ``fit`` as it is.
    fit : fit.Fit or None
        The cell's current fit (what a lock keeps).
    """

    shape: str = None
    locked: bool = False
    fit: Fit = None


def kept_cells(old: np.ndarray, new: np.ndarray) -> set:
    """Labels whose triangles are exactly the same in the label arrays ``old`` and ``new`` (T,) int."""
    pairs = np.unique(np.stack([old, new], axis=1), axis=0)
    same = pairs[pairs[:, 0] == pairs[:, 1], 0]
    once_old = np.unique(pairs[:, 0], return_counts=True)
    once_new = np.unique(pairs[:, 1], return_counts=True)
    single = set(once_old[0][once_old[1] == 1]) & set(once_new[0][once_new[1] == 1])
    return {int(p) for p in same if p in single}


class Pipeline:
    """Segment, build cells, fit and animate one animation; any stage can be run again.

    The stages run on :attr:`mesh`, the animation welded and cleaned (:func:`~.intake.clean`); labels
    given and returned (``face_labels``) are those of ``anim``'s own triangles.

    Parameters
    ----------
    anim : MeshAnimation
    shapes : list of library.Shape
        Every shape a cell may get (hand-picked shapes must be among them).
    settings : Settings
        Validated on construction.
    candidates : list of str, optional
        Names of the shapes matching chooses from (default: all of ``shapes``).
    cache_dir : path, optional
        Descriptor cache folder (:func:`~animcollage.fit.descriptor.cached_descriptor`); none by default.
    face_labels : (T,) int, optional
        A segmentation of ``anim``'s triangles to start from (the stages after it can run at once).
    choices : dict[int, Choice], optional
        The artist's choices by cell label.
    analysis : segment.MotionAnalysis, optional
        The motion analysis of an earlier segmentation: :meth:`segment` reuses it when it fits
        (same animation, samples and seed), so a new k costs only the clustering onwards.
    intake : intake.Intake, optional
        :func:`~.intake.clean` of ``anim`` made before with the same ``weld`` and ``zero_area`` settings
        (made here when not given).

    Attributes
    ----------
    intake : intake.Intake
        What cleaning ``anim`` welded and dropped, and the map back to its triangles.
    mesh : MeshAnimation
        The cleaned animation the stages run on (``intake.mesh``).
    labels : (T',) int32 or None
        The segmentation of :attr:`mesh`'s triangles.
    segmentation : segment.Segmentation or None
        Of the last :meth:`segment` run (on :attr:`mesh`).
    analysis : segment.MotionAnalysis or None
        Of the last :meth:`segment` run (or as given).
    face_labels : (T,) int32 or None
        :attr:`labels` on ``anim``'s own triangles.
    cells : list of cells.Cell or None
    fits : dict[int, fit.Fit]
        The current fit of every cell that has one, by label (kept in its :class:`Choice`).
    parts : list of collage.Part or None
    timings : dict[str, float]
        Seconds of the stages run, by :data:`STAGES` key.
    """

    def __init__(self, anim, shapes, settings: Settings = DEFAULTS, candidates=None, cache_dir=None,
                 face_labels=None, choices=None, analysis=None, intake=None):
        if not shapes:
            raise InputError("no shapes to build the collage from (check --shapes / --shapes-dir)")
        self.anim, self.settings, self.cache_dir = anim, settings.check(), cache_dir
        self.intake = clean(anim, self.settings) if intake is None else intake
        self.mesh = self.intake.mesh
        self.library = {s.name: s for s in shapes}
        self.candidates = list(self.library) if candidates is None else list(candidates)
        self.choices = dict(choices or {})
        for cell, choice in self.choices.items():
            if choice.shape is not None and choice.shape not in self.library:
                raise InputError(f"assignment for cell {cell}: no shape named {choice.shape!r} "
                                 f"(shapes: {', '.join(self.library)})")
        self.segmentation, self.analysis = None, analysis
        self.labels = None if face_labels is None else self._mesh_labels(face_labels)
        self.cells, self.parts, self.timings = None, None, {}

    def _mesh_labels(self, face_labels) -> np.ndarray:
        labels = np.asarray(face_labels)
        if labels.shape != (self.anim.n_faces,):
            raise InputError(f"{len(labels)} labels for the {self.anim.n_faces} triangles of {self.anim.name}")
        return self.intake.mesh_labels(labels).astype(np.int32)

    @property
    def face_labels(self):
        """(T,) int32: the segmentation on ``anim``'s own triangles, None before there is one."""
        return None if self.labels is None else self.intake.input_labels(self.labels)

    @property
    def fits(self) -> dict:
        return {cell: choice.fit for cell, choice in self.choices.items() if choice.fit is not None}

    def _timed(self, stage, fn, *args, **kwargs):
        start = time.perf_counter()
        result = fn(*args, **kwargs)
        self.timings[stage] = time.perf_counter() - start
        return result

    # ------------------------------------------------------------------------- stages

    def segment(self, motion=None) -> set:
        """Segment the animation (Sect. 4); returns the labels of cells whose triangles changed.

        ``motion``, another animation of the same mesh (a MeshAnimation with as many triangles),
        is segmented instead: its kinematic motion gives the labels (paper Sect. 8, the melting
        horse cut like the galloping one). The choices and fits of changed cells are dropped;
        the cells are rebuilt when next needed.
        """
        s = self.settings
        if motion is None:
            motion = self.mesh
        elif motion.n_faces != self.anim.n_faces or motion.n_vertices != self.anim.n_vertices:
            raise InputError(f"{motion.name} has {motion.n_vertices} vertices and {motion.n_faces} triangles, "
                             f"{self.anim.name} {self.anim.n_vertices} and {self.anim.n_faces}: a segmentation "
                             f"comes only from the same mesh")
        else:
            motion = self.intake.apply(motion)
        self.segmentation = self._timed("segment", segment, motion, s, analysis=self.analysis)
        self.analysis = self.segmentation.analysis
        return self._use(self.segmentation.face_labels)

    def use_labels(self, face_labels) -> set:
        """Take ``face_labels`` (T,) int of ``anim``'s triangles as the segmentation; returns the labels of cells
        that changed."""
        return self._use(self._mesh_labels(face_labels))

    def _use(self, new) -> set:
        new = np.asarray(new, np.int32)
        old, self.labels = self.labels, new
        if old is None:  # the choices were made for these labels
            changed = set()
        else:
            changed = set(self.choices) - (kept_cells(old, new) if len(old) == len(new) else set())
        for label in changed:
            del self.choices[label]
        if old is None or not np.array_equal(old, new):
            self.cells = self.parts = None
        return changed

    def build_cells(self) -> list:
        """The cells of the current segmentation (Sect. 5), built once."""
        if self.labels is None:
            raise InputError("no segmentation yet: run Segment first")
        if self.cells is None:
            self.cells = self._timed("cells", build_cells, self.mesh, self.labels, self.settings)
            labels = {c.patch for c in self.cells}
            unknown = sorted(set(self.choices) - labels)
            for label in unknown:
                if self.choices[label].shape is not None:
                    raise InputError(f"assignment for cell {label}: there is no such cell (cells: {sorted(labels)})")
        return self.cells

    def _fit(self, cells) -> list:
        """Fits for ``cells`` by the rules above; kept in the choices, returned in cell order.

        The cells without a lock or a hand-picked shape are matched together, so that the
        choice among them pays for repeating a shape (``Settings.repetition``).
        """
        s = self.settings
        common = dict(cache_dir=self.cache_dir, body=(self.mesh.faces, self.mesh.positions))
        fits, free = {}, []
        for cell in cells:
            choice = self.choices.get(cell.patch, Choice())
            if choice.locked and choice.fit is not None:
                fits[cell.patch] = choice.fit
            elif choice.shape is not None:
                fits[cell.patch] = fit_cells([cell], [self.library[choice.shape]], s,
                                             assignments={cell.patch: choice.shape}, **common)[0]
            else:
                free.append(cell)
        if free:
            if not self.candidates:
                raise InputError("no shapes to match against")
            fits.update((f.cell, f) for f in fit_cells(free, [self.library[n] for n in self.candidates], s, **common))
        for label, fit in fits.items():
            self.choices.setdefault(label, Choice()).fit = fit
        return [fits[c.patch] for c in cells]

    def fit_cell(self, cell) -> Fit:
        """Match and fit one cell (Sect. 6) by the rules above; the fit is kept in its choice."""
        return self._fit([cell])[0]

    def choose(self, cell, shape: str) -> Fit:
        """Hand-pick ``shape`` for ``cell`` and fit it (a lock stays, and keeps this new fit)."""
        if shape not in self.library:
            raise InputError(f"no shape named {shape!r} in the library")
        locked = self.choices.get(cell.patch, Choice()).locked
        self.choices[cell.patch] = Choice(shape=shape)
        fit = self.fit_cell(cell)
        self.choices[cell.patch].locked = locked
        return fit

    def fit(self) -> list:
        """Match and fit every cell (Sect. 6; beyond the paper, fit-aware and varied); the fits in cell order."""
        cells = self.build_cells()
        return self._timed("fit", self._fit, cells)

    def animate(self, cells=None) -> list:
        """Parts for ``cells`` (default all) from their fits (Sect. 7); all cells' parts are kept in :attr:`parts`."""
        every = cells is None
        cells = self.build_cells() if every else cells
        fits = self.fits
        missing = [c.patch for c in cells if c.patch not in fits]
        if missing:
            raise InputError(f"cells {', '.join(map(str, missing))} have no shape yet: run Match first")
        gone = sorted({fits[c.patch].shape for c in cells} - set(self.library))
        if gone:
            raise InputError(f"shapes {', '.join(gone)} are not in the library any more: run Match or swap them")
        radius = self.settings.offset_radius(self.mesh.diagonal(0))
        parts = self._timed("animate", animate_parts, cells, [fits[c.patch] for c in cells],
                            list(self.library.values()), radius, self.settings, (self.mesh.faces, self.mesh.positions))
        if every:
            self.parts = parts
        return parts

    def run(self, start: str = "segment", progress=None) -> Collage:
        """Run the stages from ``start`` (one of :data:`STAGES`) to the end; returns the collage.

        Stages before ``start`` must have results (e.g. :meth:`use_labels` before starting at
        ``cells``). ``progress(stage, fraction)`` is called as the stages advance.
        """
        if start not in STAGES:
            raise ValueError(f"unknown stage {start!r}; stages: {', '.join(STAGES)}")
        report = progress or (lambda stage, fraction: None)
        first = STAGES.index(start)
        for i, stage in enumerate(STAGES[first:], first):
            report(stage, i / len(STAGES))
            if stage == "segment":
                self.segment()
            elif stage == "cells":
                self.cells = None
                self.build_cells()
            elif stage == "fit":
                self.fit()
            else:
                self.animate()
        report("done", 1.0)
        return Collage(self.parts, self.face_labels, {k: self.timings[k] for k in STAGES if k in self.timings})


def make_collage(anim, shapes, settings: Settings = DEFAULTS, assignments=None, cache_dir=None,
                 progress=None, face_labels=None, note=None) -> Collage:
    """Rebuild ``anim`` as a collage of ``shapes``: the :class:`Pipeline` run once.

    Parameters
    ----------
    anim : MeshAnimation
    shapes : list of library.Shape
        The shapes to choose from.
    settings : Settings
    assignments : dict[int, str], optional
        Shape name chosen by hand for some cells (by cell label); they skip matching.
    cache_dir : path, optional
        Descriptor cache folder.
    progress : callable(stage: str, fraction: float), optional
    face_labels : (T,) int, optional
        A segmentation to use (e.g. of another sequence of the same mesh): the stages after
        segmenting run on it.
    note : callable(text: str), optional
        Told, in one line, what cleaning the input welded and dropped (when it changed anything).

    Returns
    -------
    Collage
        Timings under the keys of the paper's Table 1: ``segment`` (unless ``face_labels`` are
        given), ``cells``, ``fit``, ``animate``.
    """
    choices = {cell: Choice(shape=name) for cell, name in (assignments or {}).items()}
    pipeline = Pipeline(anim, shapes, settings, cache_dir=cache_dir, face_labels=face_labels, choices=choices)
    if note is not None and pipeline.intake.changed():
        note(f"intake: {pipeline.intake.summary()}")
    return pipeline.run("segment" if face_labels is None else "cells", progress=progress)
