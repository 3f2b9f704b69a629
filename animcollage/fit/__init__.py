"""Matching and fitting (paper Sect. 6): a library shape per cell, matched, chosen among candidates, fitted and bent.

:mod:`.descriptor` (spherical-harmonic descriptors), :mod:`.match` (matching over representative frames),
:mod:`.register` (principal axes, ICP, scale search), :mod:`.choose` (candidates scored, chosen with
variety), :mod:`.conform` (the bend toward the cell, inside the body) make up :func:`~.stage.fit_cells`.
"""

from ..lazy import lazy_attributes

__getattr__ = lazy_attributes(__name__, ["choose", "conform", "descriptor", "match", "register", "stage"],
                              {"Fit": "stage", "fit_cells": "stage"})
