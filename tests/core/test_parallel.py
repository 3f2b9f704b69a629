"""The per-cell map of the fit and animate stages: the same results on processes, threads or one core."""

import sys

import numpy as np
import pytest

from animcollage import parallel
from animcollage.errors import InputError


def test_a_closure_maps_alike_on_processes_threads_and_one_core(monkeypatch):
    offset = np.arange(3.0)

    def work(i, scale):  # a closure: forked workers inherit it, only results travel back
        return offset * scale + i

    expected = [offset * s + i for i, s in zip(range(5), [1, 2, 3, 4, 5])]
    runs = {"default": parallel.map_cells(work, range(5), [1, 2, 3, 4, 5])}
    monkeypatch.setattr(parallel, "processes_allowed", lambda: False)
    runs["threads"] = parallel.map_cells(work, range(5), [1, 2, 3, 4, 5])
    runs["one core"] = parallel.map_cells(work, range(5), [1, 2, 3, 4, 5], workers=1)
    for name, got in runs.items():
        assert all(np.array_equal(a, b) for a, b in zip(got, expected)), name


def test_a_worker_error_is_raised_to_the_caller():
    def work(i):
        if i == 3:
            raise InputError(f"cell {i}: no shape fits")
        return i

    with pytest.raises(InputError, match="cell 3: no shape fits"):
        parallel.map_cells(work, range(6))


def test_processes_only_on_linux_and_outside_blender(monkeypatch):
    monkeypatch.setattr(sys, "platform", "linux")
    monkeypatch.delitem(sys.modules, "bpy", raising=False)
    assert parallel.processes_allowed()
    monkeypatch.setitem(sys.modules, "bpy", object())
    assert not parallel.processes_allowed()
    monkeypatch.delitem(sys.modules, "bpy")
    monkeypatch.setattr(sys, "platform", "darwin")
    assert not parallel.processes_allowed()


def test_the_costliest_start_first_and_the_results_keep_their_order(monkeypatch):
    class InOrder:  # a pool of one worker that runs the items as they are handed out
        def __init__(self, workers):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *error):
            return False

        def map(self, function, items):
            return [function(i) for i in items]

    monkeypatch.setattr(parallel, "processes_allowed", lambda: False)
    monkeypatch.setattr(parallel, "ThreadPoolExecutor", InOrder)
    started = []

    def work(i):
        started.append(i)
        return 10 * i

    assert parallel.map_cells(work, range(6), cost=lambda i: i % 3, workers=2) == [0, 10, 20, 30, 40, 50]
    assert started == [2, 5, 1, 4, 0, 3]  # by cost, the ties in order
