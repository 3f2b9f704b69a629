"""The per-cell work of the fit and animate stages on every core.

numpy and scipy release the GIL only inside their larger kernels, and fitting or animating a
cell is mostly many small operations: threads gain little over one core, forked processes
nearly a core each (bench/RESULTS.md). So
:func:`map_cells` forks worker processes where that is safe: on Linux (macOS system libraries do
not survive a fork) and outside Blender (the add-on runs the stages inside Blender's own process,
beside its threads). Elsewhere it uses threads. Either way the results are the same: every cell
is computed on its own, in the same way.
"""

import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

_WORK = None  # (function, argument tuples) of the running map: forked workers inherit it


def _run(i: int):
    function, arguments = _WORK
    return function(*arguments[i])


def processes_allowed() -> bool:
    """Whether :func:`map_cells` may fork: Linux, and no Blender (``bpy``) in this process."""
    return sys.platform.startswith("linux") and "bpy" not in sys.modules


def map_cells(function, *iterables, cost=None, workers: int = None) -> list:
    """``[function(*args) for args in zip(*iterables)]``, one worker per core (or ``workers``).

    ``function`` may be a closure: forked workers inherit it, only its results are pickled back
    (an exception raised in a worker is raised here). ``cost(*args)``, optional, estimates an
    item's work: the costliest items start first, so that no worker is left alone with a large
    one at the end; the results keep the items' order.
    """
    global _WORK
    arguments = list(zip(*iterables))
    workers = max(1, min(workers or os.cpu_count() or 1, len(arguments)))
    if workers == 1:
        return [function(*a) for a in arguments]
    order = list(range(len(arguments)))
    if cost is not None:
        order.sort(key=lambda i: -cost(*arguments[i]))
    if processes_allowed():
        _WORK = (function, arguments)
        try:
            with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("fork")) as pool:
                done = list(pool.map(_run, order))
        finally:
            _WORK = None
    else:
        with ThreadPoolExecutor(workers) as pool:
            done = list(pool.map(lambda i: function(*arguments[i]), order))
    results = [None] * len(arguments)
    for i, result in zip(order, done):
        results[i] = result
    return results
