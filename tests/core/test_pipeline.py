"""The core pipeline: one run, re-runs from a stage, and the rules for what survives them (no bpy)."""

import dataclasses

import numpy as np
import pytest

from animcollage.data.creature import make_creature
from animcollage.errors import InputError
from animcollage.library.catalogue import builtin_shapes
from animcollage.library.model import select_shapes
from animcollage.pipeline import STAGES, Choice, Pipeline, kept_cells, make_collage
from animcollage.settings import Settings

SETTINGS = Settings(k=8, samples=300)


@pytest.fixture(scope="module")
def creature():
    return make_creature(n_frames=8).animation


@pytest.fixture(scope="module")
def shapes():
    return select_shapes(builtin_shapes(), "fruit")


@pytest.fixture(scope="module")
def fitted(creature, shapes):
    """A pipeline run up to the fits."""
    p = Pipeline(creature, shapes, SETTINGS)
    p.segment()
    p.fit()
    return p


def test_kept_cells_are_those_with_exactly_the_same_triangles():
    old = np.array([0, 0, 1, 1, 2, 2, 3])
    new = np.array([0, 0, 1, 2, 2, 2, 3])  # patch 1 lost a triangle to 2; 0 and 3 untouched
    assert kept_cells(old, new) == {0, 3}
    assert kept_cells(old, old) == {0, 1, 2, 3}
    assert kept_cells(old, np.array([0, 0, 1, 1, 3, 3, 2])) == {0, 1}  # 2 and 3 swapped names


@pytest.mark.slow
def test_make_collage_is_the_pipeline_run_once(creature, shapes):
    collage = make_collage(creature, shapes, SETTINGS, assignments={2: "pear"})
    assert list(collage.timings) == list(STAGES)
    by_cell = {p.cell: p for p in collage.parts}
    assert by_cell[2].shape == "pear" and len(by_cell) == collage.face_labels.max() + 1
    again = Pipeline(creature, shapes, SETTINGS, choices={2: Choice(shape="pear")}).run()
    assert [p.shape for p in again.parts] == [p.shape for p in collage.parts]
    assert all(np.array_equal(a.positions, b.positions) for a, b in zip(again.parts, collage.parts))


@pytest.mark.slow
def test_resegmenting_with_the_same_settings_keeps_every_choice(fitted, creature, shapes):
    p = Pipeline(creature, shapes, SETTINGS, face_labels=fitted.face_labels,
                 choices={c: Choice(fit=f) for c, f in fitted.fits.items()})
    assert p.segment() == set() and p.fits == fitted.fits


@pytest.mark.slow
def test_resegmenting_drops_the_choices_of_changed_cells_only(fitted, creature, shapes):
    labels = fitted.face_labels.copy()
    moved = np.flatnonzero(labels == 1)[:5]
    labels[moved] = 2  # cells 1 and 2 change; the others keep their triangles
    p = Pipeline(creature, shapes, SETTINGS, face_labels=fitted.face_labels,
                 choices={c: Choice(fit=f, locked=c == 1) for c, f in fitted.fits.items()})
    assert p.use_labels(labels) == {1, 2}
    assert set(p.fits) == set(fitted.fits) - {1, 2}


@pytest.mark.slow
def test_a_locked_cell_keeps_its_fit_and_a_hand_picked_shape_is_refitted(fitted, creature):
    library = select_shapes(builtin_shapes(), "fruit,gear")
    locked = fitted.fits[0]
    p = Pipeline(creature, library, SETTINGS, candidates=["gear"], face_labels=fitted.face_labels,
                 choices={0: Choice(fit=locked, locked=True), 1: Choice(shape="pear")})
    p.run(start="fit")
    assert p.fits[0] is locked  # even though its shape is no candidate now
    assert p.fits[1].shape == "pear"
    assert {f.shape for c, f in p.fits.items() if c > 1} == {"gear"}
    assert len(p.parts) == len(p.cells)
    fit = p.choose(p.cells[0], "apple")  # a hand-pick on a locked cell refits it and keeps the lock
    assert fit.shape == "apple" and p.choices[0].locked and p.fits[0] is fit


@pytest.mark.slow
def test_bad_choices_and_missing_stages_are_input_errors(fitted, creature, shapes):
    with pytest.raises(InputError, match="no shape named 'anvil'"):
        Pipeline(creature, shapes, SETTINGS, choices={1: Choice(shape="anvil")})
    with pytest.raises(InputError, match="no segmentation yet"):
        Pipeline(creature, shapes, SETTINGS).run(start="cells")
    p = Pipeline(creature, shapes, SETTINGS, face_labels=fitted.face_labels, choices={99: Choice(shape="pear")})
    with pytest.raises(InputError, match="assignment for cell 99: there is no such cell"):
        p.run(start="cells")
    p = Pipeline(creature, shapes, SETTINGS, face_labels=fitted.face_labels)
    with pytest.raises(InputError, match="have no shape yet"):
        p.animate()


@pytest.mark.slow
def test_fits_read_back_without_their_vertices_animate_the_same(fitted, creature, shapes):
    """A fit from a file or a scene has no placed vertices: animate remakes them as the fit stage made them
    (bent onto the cell where they stick out of the body too)."""
    bare = {c: Choice(fit=dataclasses.replace(f, vertices=None), locked=True) for c, f in fitted.fits.items()}
    p = Pipeline(creature, shapes, SETTINGS, face_labels=fitted.face_labels, choices=bare)
    again = {part.cell: part for part in p.animate()}
    for part in fitted.animate():
        np.testing.assert_allclose(again[part.cell].positions, part.positions, atol=1e-6)
