"""The fitting stage (paper Sect. 6): a library shape per cell, matched, chosen and fitted.

:func:`fit_cells` ranks the shapes of every cell by descriptor (:mod:`.match`), fits the best
candidates (:mod:`.register`), chooses among them over all cells (:mod:`.choose`) and places the
chosen shape (:mod:`.conform`).
"""

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from ..errors import InputError
from ..parallel import map_cells
from ..settings import DEFAULTS, Settings
from .choose import _body_lookup, _quality_grids, _quality_score, assign_with_variety, fit_quality
from .conform import place
from .descriptor import cached_descriptor
from .match import match_cell, representative_frames
from .register import _cell_model, _shape_model, fit_shape, volume_iou


@dataclass
class Fit:
    """A library shape placed into one cell.

    Attributes
    ----------
    cell : int
        Patch label of the cell.
    shape : str
        Name of the shape.
    reference_frame : int
        t_m, the frame the shape was fitted at.
    matrix : (4, 4) float
        Affine placement of the shape's vertices at ``reference_frame`` (:func:`fit_shape`).
    distance : float
        d_glob, summed descriptor distance over the representative frames, radians.
    iou : float
        Volumetric IoU of the placed shape (:func:`place`) and the cell at ``reference_frame``.
    vertices : (V, 3) float or None
        The placed shape, as :func:`fit_cells` made it; None for a fit read back from a file or a
        scene (:func:`place` remakes it).
    """

    cell: int
    shape: str
    reference_frame: int
    matrix: np.ndarray
    distance: float
    iou: float
    vertices: np.ndarray = None


def fit_cells(cells, shapes, settings: Settings = DEFAULTS, assignments=None, cache_dir=None, body=None,
              scaling: str = "axes", iou_resolution: int = 32) -> list:
    """Match and fit a shape into every cell.

    The ``settings.candidates`` best shapes of the descriptor ranking (:func:`match_cell`) are each fitted
    (:func:`fit_shape`) and scored by how well they actually fit over the cell's representative
    frames (:func:`fit_quality`: IoU with the cell, protrusion out of ``body``, stretch); the
    choice over all cells then weighs those scores against repetition
    (:func:`assign_with_variety`). Cells with a hand-picked shape keep it.

    Parameters
    ----------
    cells : list of cells.Cell
        Each with ``patch`` (int), ``faces`` (m, 3) and ``positions`` (N, n, 3).
    shapes : list of library.Shape
        Candidates (``name``, ``vertices``, ``faces``); their descriptors are cached.
    settings : Settings
        ``representatives`` (frames per cell), ``seed`` (of every random choice), ``candidates``
        (descriptor candidates fitted per cell; 1: the descriptor's choice, as in the paper), ``repetition``
        (cost of reusing a shape, :func:`assign_with_variety`; 0 for none), ``conform`` (how far the chosen
        shape is bent toward its cell, :func:`place`; the candidates are ranked as the library made them),
        and those of :func:`fit_shape` and :func:`place`.
    assignments : dict[int, str], optional
        Shape name chosen by hand per cell patch; those cells skip the ranking (their
        reference frame is still the representative frame closest to that shape).
    cache_dir : path, optional
        Descriptor cache (:func:`~animcollage.fit.descriptor.cached_descriptor`).
    body : ((T, 3) int, (N, V, 3) float), optional
        The animated surface the cells come from: candidates that stick out of it score lower.
    scaling : {"axes", "uniform"}
        See :func:`fit_shape`.
    iou_resolution : int
        Voxels along the longest side for :attr:`Fit.iou`.

    Returns
    -------
    list of Fit
        One per cell, in the order of ``cells``.
    """
    if not shapes:
        raise InputError("no shapes to match against")
    names = [s.name for s in shapes]
    assignments = dict(assignments or {})
    patches = {c.patch for c in cells}
    for patch, name in assignments.items():
        if patch not in patches:
            raise InputError(f"assignment for cell {patch}: there is no such cell (cells: {sorted(patches)})")
        if name not in names:
            raise InputError(f"assignment for cell {patch}: no shape named {name!r} (shapes: {', '.join(names)})")
    models = {}

    def model(index):
        if index not in models:
            models[index] = _shape_model(shapes[index].vertices, shapes[index].faces)
        return models[index]

    def candidates_of(cell):
        """The fitted candidates of one cell and their scores; whether the cell is locked."""
        chosen = names.index(assignments[cell.patch]) if cell.patch in assignments else None
        pool = descriptors if chosen is None else descriptors[chosen:chosen + 1]
        try:
            frames = representative_frames(cell.positions, settings.representatives, settings.seed)
            ranking = match_cell(cell.faces, cell.positions, pool, settings, frames)
            if chosen is not None:
                ranking = [(chosen, ranking[0][1], ranking[0][2])]
            ranking = ranking[:max(int(settings.candidates), 1)]
            if len(ranking) == 1 and body is None:
                frames = ()  # nothing to score
            # the body where the candidates are fitted (their reference frames), the cell at every frame
            grids = _quality_grids(cell.faces, cell.positions, frames, body, body_frames={t for _, _, t in ranking})
            cell_models, cell_options, cell_scores = {}, [], []
            for best, d_glob, t_m in ranking:
                if t_m not in cell_models:
                    cell_models[t_m] = _cell_model(cell.positions[t_m], cell.faces)
                shape = shapes[best]
                matrix = fit_shape(shape.vertices, shape.faces, cell.positions[t_m], cell.faces, settings, scaling,
                                   shape_model=model(best), cell_model=cell_models[t_m],
                                   inside_body=_body_lookup(grids, t_m))
                cell_options.append((best, d_glob, t_m, matrix))
                if len(ranking) > 1:
                    quality = fit_quality(model(best), matrix, cell.faces, cell.positions, t_m, frames, body, grids=grids)
                    cell_scores.append(_quality_score(*quality, settings))
                else:
                    cell_scores.append(0.0)
        except InputError as e:
            raise InputError(f"cell {cell.patch}: {e}") from None
        return cell_options, np.array(cell_scores), chosen is not None

    def placed(cell, pick):
        best, d_glob, t_m, matrix = pick
        fit = Fit(cell.patch, shapes[best].name, t_m, matrix, d_glob, 0.0)
        fit.vertices = place(shapes[best], fit, cell, settings, body)
        fit.iou = volume_iou(fit.vertices, shapes[best].faces, cell.positions[t_m], cell.faces, iou_resolution)
        return fit

    with threadpool_limits(1, user_api="blas"):  # the matrices are tiny: BLAS threads only cost time
        # here, not in worker processes: the memory cache keeps them for the next fit
        descriptors = np.stack([cached_descriptor(s.vertices, s.faces, cache_dir) for s in shapes])
        results = map_cells(candidates_of, cells, cost=lambda cell: len(cell.faces))
        options = [o for o, _, _ in results]
        scores = [sc for _, sc, _ in results]
        shape_of = [[o[0] for o in opts] for opts in options]
        locked = {i for i, (_, _, lock) in enumerate(results) if lock}
        picks = assign_with_variety(scores, shape_of, settings.repetition, locked)
        return map_cells(placed, cells, [o[p] for o, p in zip(options, picks)], cost=lambda cell, pick: len(cell.faces))
