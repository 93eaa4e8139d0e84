"""The continuation order of a sweep (hybrid_casadi/continuation.py): a permutation of the
cases in which consecutive cases are grid neighbours (decoded here with numpy's
unravel_index, the batch's row-major case numbering)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hybrid_casadi.continuation import continuation_order, is_continuous, snake_order, sweep_segments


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


# ---------------------------------------------------------------------- warm segments
AXES = [[13.7, 0.0, 3.9], [[0, 1, 0], [0, 0, -1]], [5.0, 2.0]]  # two continuous axes, one vector


def _inputs(axes, k):
    return tuple(map(repr, next(itertools.islice(itertools.product(*axes), k, None))))


def test_segments_are_continuation_paths():
    """Every case once; inside a segment one step to the adjacent sorted value of one numeric
    axis (checked on the values themselves, from itertools.product)."""
    segs = sweep_segments(AXES)
    flat = [k for s in segs for k in s]
    assert sorted(flat) == list(range(12))
    combos = list(itertools.product(*AXES))
    ranks = [sorted(a) if is_continuous(a) else None for a in AXES]
    for seg in segs:
        a = combos[seg[0]]
        assert a[0] == 0.0 and a[2] == 2.0  # each segment starts at the smallest values (cold)
        for i, j in itertools.pairwise(seg):
            diff = [n for n in range(3) if combos[i][n] != combos[j][n]]
            assert len(diff) == 1 and ranks[diff[0]] is not None
            r = ranks[diff[0]]
            assert abs(r.index(combos[i][diff[0]]) - r.index(combos[j][diff[0]])) == 1
    assert len(segs) == 2  # one per field direction: the 3 x 2 numeric sub-grid is one path


def test_segments_do_not_depend_on_the_order_of_the_values():
    shuffled = [[3.9, 13.7, 0.0], [[0, 0, -1], [0, 1, 0]], [2.0, 5.0]]
    a = [[_inputs(AXES, k) for k in s] for s in sweep_segments(AXES)]
    b = [[_inputs(shuffled, k) for k in s] for s in sweep_segments(shuffled)]
    assert sorted(a) == sorted(b)


def test_segments_subset_groups_and_non_numeric_axes():
    axes = [[0.0, 1.0, 2.0], [True, False]]
    assert not is_continuous(axes[1]) and not is_continuous([[0, 1]]) and is_continuous([0, 2.5])
    assert sweep_segments(axes) == [[0, 2, 4], [1, 3, 5]]
    assert sweep_segments(axes, [0, 2, 3, 4, 5]) == [[0, 2, 4], [3, 5]]
    assert sweep_segments(axes, [0, 4]) == [[0], [4]]  # a gap ends a segment
    # structure groups (e.g. the chain length) never share a segment
    assert sweep_segments([[0.0, 1.0], [4, 8]], key=lambda k: k % 2) == [[0, 2], [1, 3]]
