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


def is_continuous(values: Sequence) -> bool:
    """Whether an axis' values are real numbers (a tension, a length, ...), along which a
    solution is continued: not booleans, vectors (a field direction) or text."""
    return bool(values) and all(isinstance(v, int | float) and not isinstance(v, bool)
                                and v == v for v in values)


def sweep_segments(axes: Sequence[Sequence], indices: Iterable[int] | None = None,
                   key: Callable[[int], Hashable] | None = None) -> list[list[int]]:
    """The cases of a batch grid as warm-start segments, each a continuation path.

    The values of every continuous axis (`is_continuous`) are ranked ascending (ties in file
    order); for each combination of the other axes (in file order), the sub-grid of the
    continuous axes is visited in snake order (`snake_order`) from its smallest corner
    (every segment starts at the smallest values: a warm start from the cold-started
    small-load solution, the easiest cold start). A segment is a
    maximal run of that order, inside one structure group (`key`), in which consecutive
    cases differ by one step along one continuous axis (adjacent values of its sorted
    list); its first case starts cold, every other one warm from the one before it. A step
    along any other axis (a field direction, a structure) starts a new segment: a warm
    start across it costs more than the cold start (scripts/bench_batch.py,
    docs/performance.md). The segments depend only on the set of cases (the values of each
    axis, not their order in the file), so a warm batch's results do not depend on the
    order of the values in its file.

    Parameters
    ----------
    axes : the values of each axis, in file order; case k is the k-th element of their
        Cartesian product (last axis fastest, `hybrid_casadi.batch.Cases`).
    indices : the cases to solve (default all); a case left out ends its segment.
    key : the structure of a case; groups are listed one after the other, in the order of
        their smallest case index.

    Returns
    -------
    list of list of int
        The segments; their concatenation is a permutation of `indices`.

    Examples
    --------
    >>> sweep_segments([[2.0, 0.0, 1.0], ["+y", "-y"]])  # case k = 2 i + j
    [[2, 4, 0], [3, 5, 1]]
    """
    axes = [list(a) for a in axes]
    sizes = [len(a) for a in axes]
    wanted = set(range(_size(sizes))) if indices is None else {int(i) for i in indices}
    cont = [is_continuous(a) for a in axes]
    # ranked value positions of each axis (a stable sort: ties keep file order)
    ranked = [sorted(range(n), key=lambda j, a=a: a[j]) if c else list(range(n))
              for a, n, c in zip(axes, sizes, cont, strict=True)]
    order_axes = [i for i, c in enumerate(cont) if not c] + [i for i, c in enumerate(cont) if c]
    shape = [sizes[i] for i in order_axes]
    strides = [_size(sizes[i + 1:]) for i in range(len(sizes))]
    n_other = cont.count(False)
    # the other axes in plain order, the continuous sub-grid in snake order from its smallest
    # corner for each of their combinations (a step along another axis starts cold anyway)
    inner = snake_order(shape[n_other:])
    outer = _size(shape[n_other:])
    path: list[tuple[int, tuple[int, ...]]] = []  # (case index, rank digits in file axis order)
    for flat in (o * outer + i for o in range(_size(shape[:n_other])) for i in inner):
        digits = [0] * len(sizes)
        rest = flat
        for pos in range(len(order_axes) - 1, -1, -1):
            rest, d = divmod(rest, shape[pos])
            digits[order_axes[pos]] = d
        case = sum(ranked[i][d] * strides[i] for i, d in enumerate(digits))
        path.append((case, tuple(digits)))
    groups: dict = {}
    for case, digits in path:
        if case in wanted:
            groups.setdefault(None if key is None else key(case), []).append((case, digits))
    segments: list[list[int]] = []
    for g in sorted(groups, key=lambda g: min(c for c, _ in groups[g])):
        prev = None
        for case, digits in groups[g]:
            if prev is not None:
                steps = [i for i, (a, b) in enumerate(zip(prev, digits, strict=True)) if a != b]
                if len(steps) == 1 and cont[steps[0]] and abs(prev[steps[0]] - digits[steps[0]]) == 1:
                    segments[-1].append(case)
                    prev = digits
                    continue
            segments.append([case])
            prev = digits
    return segments
