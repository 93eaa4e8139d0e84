"""Continuation order of a sweep: each case right after a solved neighbour.

A batch's case k is the k-th element of the Cartesian product of its axes in file order
(last axis fastest, `hybrid_casadi.batch`). Solved in index order, a warm start jumps back to
the start of the last axis at every carry (e.g. from 13.7 N back to 0 N), which can cost more
than a cold start. The reflected mixed-radix Gray code ("snake", boustrophedon) order visits
the same grid so that consecutive cases differ by one step along one axis (Knuth, TAOCP
7.2.1.1, "reflected mixed-radix Gray code"), so the previous solution is always a nearest
neighbour's. Cases of different NLP structures keep separate warm starts: `continuation_order`
groups them and keeps the snake order inside each group.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable, Sequence


def snake_order(shape: Sequence[int]) -> list[int]:
    """Flat (row-major, last axis fastest) indices of a grid in reflected Gray-code order.

    Consecutive indices differ by +-1 in exactly one axis.

    Examples
    --------
    >>> snake_order((2, 3))
    [0, 1, 2, 5, 4, 3]
    >>> snake_order((2, 2, 2))
    [0, 1, 3, 2, 6, 7, 5, 4]
    """
    shape = [int(n) for n in shape]
    if any(n < 1 for n in shape):
        return []
    order: list[tuple[int, ...]] = [()]
    for n in reversed(shape):  # prepend the slower axes: each sweep of the faster ones reversed on odd steps
        order = [(i, *rest) for i in range(n) for rest in (order if i % 2 == 0 else order[::-1])]
    flat = []
    for digits in order:
        k = 0
        for d, n in zip(digits, shape, strict=True):
            k = k * n + d
        flat.append(k)
    return flat


def continuation_order(shape: Sequence[int], indices: Iterable[int] | None = None,
                       key: Callable[[int], Hashable] | None = None) -> list[int]:
    """The case indices to solve, in continuation order.

    Parameters
    ----------
    shape : the number of values of each axis, in file order (``len`` of each axis' list).
    indices : the cases to solve (default all); the others (e.g. reused) are skipped.
    key : the structure of a case (cases with equal keys share a compiled NLP and its warm
        start); groups are solved one after the other, in the order of their first case.

    Returns
    -------
    list of int
        A permutation of `indices`: inside each group, the snake order.

    Examples
    --------
    >>> continuation_order((2, 3), [0, 1, 2, 3, 5])
    [0, 1, 2, 5, 3]
    >>> continuation_order((2, 3), key=lambda k: k // 3 == 1)
    [0, 1, 2, 5, 4, 3]
    """
    wanted = set(range(_size(shape))) if indices is None else {int(i) for i in indices}
    snake = [k for k in snake_order(shape) if k in wanted]
    if key is None:
        return snake
    groups: dict = {}
    for k in snake:
        groups.setdefault(key(k), []).append(k)
    first = {g: min(v) for g, v in groups.items()}
    return [k for g in sorted(groups, key=first.__getitem__) for k in groups[g]]


def _size(shape: Sequence[int]) -> int:
    size = 1
    for n in shape:
        size *= int(n)
    return size
