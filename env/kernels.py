"""Compiled inner loops of a move (numba), for the game's hot path.

A move of the blast puzzle works on a board of ~40-100 items. At that size numpy's cost is
its per-call overhead (about a microsecond a call, tens of calls per query), not arithmetic:
the touching groups took ~45 µs a move and the legal taps ~50 µs, a sixth of a planning move.
The loops here do the same arithmetic, element by element in the same floating-point order, so
they give bit-identical results (``tests/test_env_kernels.py`` checks each against the numpy
implementation it replaces, on boards from play, and ``tests/test_env_golden.py`` the whole
game).

The numpy implementations stay as the reference and the fallback: without numba (a Python or
platform it has no wheels for yet) :data:`AVAILABLE` is False and the game runs them, slower.
Compiled code is cached on disk (``cache=True``), so a new process loads it instead of
compiling again.
"""

from __future__ import annotations

import numpy as np

from .physics import RADIUS

try:
    import numba
except ImportError:  # pragma: no cover - numba is in the game extra
    numba = None

__all__ = ["AVAILABLE", "first_valid_taps", "group_labels", "legal_candidates", "stack_heights"]

#: Whether the compiled kernels are in use (numba imported).
AVAILABLE = numba is not None

_TOUCH2 = (2.2 * RADIUS) ** 2  # effects.TOUCH2, repeated: effects imports this module
_GRID = 32
_BUBBLE, _ROCKET = 0, 3  # effects.BUBBLE, effects.ROCKET


def _jit(function):
    return numba.njit(cache=True)(function) if AVAILABLE else function


@_jit
def _root(parent, a):  # pragma: no cover - compiled
    """The root of ``a`` in the union-find forest ``parent`` (no path compression: the trees
    of a board's few dozen unions stay shallow)."""
    while parent[a] != a:
        a = parent[a]
    return a


@_jit
def group_labels(pos, kind, color):  # pragma: no cover - compiled; tested against effects
    """:func:`sbi_churn.env.effects.group_labels`: per item ``(n,)`` the lowest index of its
    same-colour touching group of >= 2 bubbles, else -1.

    Every pair ``i < j`` with equal group codes and squared distance ``<= TOUCH^2`` is a union
    (the larger root hangs under the smaller, so a component's root is its lowest item)."""
    n = kind.shape[0]
    code = np.empty(n, np.int64)
    for k in range(n):
        code[k] = color[k] if kind[k] == _BUBBLE else -1 - k
    parent = np.arange(n)
    for i in range(n):
        xi, yi, ci = pos[i, 0], pos[i, 1], code[i]
        for j in range(i + 1, n):
            if code[j] != ci:
                continue
            dx = xi - pos[j, 0]
            dy = yi - pos[j, 1]
            if dx * dx + dy * dy <= _TOUCH2:
                a, b = _root(parent, i), _root(parent, j)
                parent[max(a, b)] = min(a, b)
    size = np.zeros(n, np.int64)
    for k in range(n):  # in index order, so a parent (a lower index) is already final
        parent[k] = _root(parent, k)
        size[parent[k]] += 1
    labels = np.empty(n, np.int64)
    for k in range(n):
        labels[k] = parent[k] if size[parent[k]] >= 2 else -1
    return labels


@_jit
def legal_candidates(pos, labels, kind, width, height):  # pragma: no cover - compiled
    """For :meth:`BlastGame.legal_targets`: the targets ``(m,)`` in item order (bubbles in a
    group, boosters), each one's key (its group label, or its own index for a booster) and
    the grid cell holding its centre (``BlastGame._cell_of``, the same operations)."""
    n = kind.shape[0]
    m = 0
    for k in range(n):
        if labels[k] >= 0 or kind[k] >= _ROCKET:
            m += 1
    target = np.empty(m, np.int64)
    key = np.empty(m, np.int64)
    cells = np.empty(m, np.int64)
    t = 0
    for k in range(n):
        if labels[k] >= 0 or kind[k] >= _ROCKET:
            target[t] = k
            key[t] = labels[k] if labels[k] >= 0 else k
            col = int((pos[k, 0] + 0.0) / width * _GRID)
            row = int((pos[k, 1] * -1.0 + height) / height * _GRID)
            col = min(max(col, 0), _GRID - 1)
            row = min(max(row, 0), _GRID - 1)
            cells[t] = row * _GRID + col
            t += 1
    return target, key, cells


@_jit
def first_valid_taps(labels, targets, key, cells, hit):  # pragma: no cover - compiled
    """For :meth:`BlastGame.legal_targets`, given each target's cell and the item that cell's
    tap hits: per key the first target (in item order) whose cell's tap acts on the key,
    as ``(cells, items)``; and the targets whose cell hits no target at all and whose key has
    no such tap (``missing``: they snap)."""
    n = labels.shape[0]
    m = key.shape[0]
    covered = np.zeros(n, np.bool_)
    out_cells = np.empty(m, np.int64)
    out_items = np.empty(m, np.int64)
    found = 0
    for t in range(m):
        h = hit[t]
        owner = labels[h] if labels[h] >= 0 else h
        if owner == key[t] and not covered[key[t]]:
            covered[key[t]] = True
            out_cells[found] = cells[t]
            out_items[found] = h
            found += 1
    missing = np.zeros(m, np.bool_)
    for t in range(m):
        h = hit[t]
        owner = labels[h] if labels[h] >= 0 else h
        missing[t] = owner != key[t] and not targets[h] and not covered[key[t]]
    return out_cells[:found], out_items[:found], missing


@_jit
def stack_heights(stay_x, stay_y, xs, reach, floor):  # pragma: no cover - compiled
    """For :meth:`BlastGame._respawn`: the height ``(k,)`` at which each new item (columns
    ``xs``, in drop order) lands: ``2 R + 0.5`` above the highest item within ``reach`` of its
    column, among the staying items and the new items dropped before it; ``floor`` where
    there is none."""
    k = xs.shape[0]
    placed = np.empty(k, np.float64)
    for a in range(k):
        x = xs[a]
        top = -np.inf
        for s in range(stay_x.shape[0]):
            if abs(stay_x[s] - x) < reach and stay_y[s] > top:
                top = stay_y[s]
        for b in range(a):
            if placed[b] > top and abs(xs[b] - x) < reach:
                top = placed[b]
        if top == -np.inf:
            top = floor
        placed[a] = top + 2 * RADIUS + 0.5
    return placed
