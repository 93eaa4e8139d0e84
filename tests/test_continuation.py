"""The continuation order of a sweep (hybrid_casadi/continuation.py): a permutation of the
cases in which consecutive cases are grid neighbours (decoded here with numpy's
unravel_index, the batch's row-major case numbering)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hybrid_casadi.continuation import continuation_order, snake_order


@pytest.mark.parametrize("shape", [(1,), (5,), (2, 3), (3, 4), (2, 2, 2), (3, 1, 4), (2, 3, 2, 3)])
def test_snake_visits_every_case_once_by_single_steps(shape):
    order = snake_order(shape)
    assert sorted(order) == list(range(int(np.prod(shape))))
    assert order[0] == 0
    coords = np.array(np.unravel_index(order, shape)).T
    steps = np.abs(np.diff(coords, axis=0)).sum(axis=1)
    assert np.all(steps == 1)


def test_matches_the_batch_enumeration():
    """Case k of a batch is the k-th element of itertools.product of the axes."""
    axes = [[0.0, 3.9, 13.7], ["+y", "-y"], [4, 8]]
    combos = list(itertools.product(*axes))
    order = snake_order([len(a) for a in axes])
    for a, b in itertools.pairwise(order):
        assert sum(x != y for x, y in zip(combos[a], combos[b], strict=True)) == 1


def test_subset_and_structure_groups():
    shape = (3, 4)
    keep = [0, 2, 3, 5, 7, 8, 11]
    order = continuation_order(shape, keep)
    assert sorted(order) == keep
    assert order == [k for k in snake_order(shape) if k in keep]
    group = continuation_order(shape, key=lambda k: k % 2)  # e.g. two NLP structures
    assert sorted(group) == list(range(12))
    evens, odds = group[:6], group[6:]
    assert all(k % 2 == 0 for k in evens) and all(k % 2 == 1 for k in odds)
    assert evens == [k for k in snake_order(shape) if k % 2 == 0]
    assert continuation_order((0, 3)) == []
