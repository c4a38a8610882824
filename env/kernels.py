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

__all__ = [
    "AVAILABLE",
    "compact_grid",
    "draw_target_tap",
    "first_valid_taps",
    "group_labels",
    "legal_candidates",
    "pop_group",
    "resolve_tap",
    "respawn",
    "stack_heights",
]

#: Whether the compiled kernels are in use (numba imported).
AVAILABLE = numba is not None

_TOUCH = 2.2 * RADIUS  # effects.TOUCH, repeated: effects imports this module
_TOUCH2 = _TOUCH * _TOUCH
_GRID = 32
_BUBBLE, _BALLOON, _CRATE, _ROCKET = 0, 1, 2, 3  # as in effects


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


@_jit
def _nearest_item(pos, x, y):  # pragma: no cover - compiled
    """The item nearest to ``(x, y)``: the first argmin of ``dx^2 + dy^2`` (as
    :meth:`BlastGame.resolve_tap` computes it)."""
    best, best_d2 = 0, np.inf
    for k in range(pos.shape[0]):
        dx = pos[k, 0] - x
        dy = pos[k, 1] - y
        d2 = dx * dx + dy * dy
        if d2 < best_d2:
            best, best_d2 = k, d2
    return best


@_jit
def resolve_tap(pos, targets, x, y):  # pragma: no cover - compiled
    """:meth:`BlastGame.resolve_tap` for the tap point ``(x, y)``: ``(item, missed)``, the
    nearest item if it is a target, else the nearest target (the first of equals)."""
    nearest, nearest_d2 = 0, np.inf
    target, target_d2 = 0, np.inf  # item 0 if there is no target, as numpy's argmin of infs
    for k in range(pos.shape[0]):
        dx = pos[k, 0] - x
        dy = pos[k, 1] - y
        d2 = dx * dx + dy * dy
        if d2 < nearest_d2:
            nearest, nearest_d2 = k, d2
        if targets[k] and d2 < target_d2:
            target, target_d2 = k, d2
    if targets[nearest]:
        return nearest, False
    return target, True


@_jit
def draw_target_tap(cdf, targets, tap_xy, pos, rng, max_draws):  # pragma: no cover
    """For :meth:`BlastGame.draw_target_tap`: taps drawn with probabilities ``diff(cdf)``
    (``cdf`` the unnormalised cumulative weights) until one's nearest item is a target, at
    most ``max_draws``; -1 if none was. One ``rng.random()`` a draw, as numpy's generator
    gives it."""
    last = cdf.shape[0] - 1
    total = cdf[last]
    verdict = np.zeros(cdf.shape[0], np.int8)  # 0 not yet looked at, 1 a target, -1 not
    for _ in range(max_draws):
        tap = min(np.searchsorted(cdf, rng.random() * total, side="right"), last)
        if verdict[tap] == 0:
            item = _nearest_item(pos, tap_xy[tap, 0], tap_xy[tap, 1])
            verdict[tap] = 1 if targets[item] else -1
        if verdict[tap] == 1:
            return tap
    return -1


@_jit
def respawn(pos, kind, color, hp, aux, remove, colors, jitter, width, reach):  # pragma: no cover
    """:meth:`BlastGame._respawn` after its random draws, in place: the removed items (mask
    ``remove``) become bubbles of ``colors`` (in index order), dropped lowest first (a stable
    sort by height) at their own column plus ``jitter`` (in drop order), clamped to the box,
    and stacked by :func:`stack_heights`."""
    slots = np.flatnonzero(remove)
    k = slots.shape[0]
    order = slots.copy()
    for a in range(1, k):  # insertion sort by height, stable: k is a move's few pops
        s = order[a]
        y = pos[s, 1]
        b = a - 1
        while b >= 0 and pos[order[b], 1] > y:
            order[b + 1] = order[b]
            b -= 1
        order[b + 1] = s
    xs = np.empty(k, np.float64)
    for a in range(k):
        xs[a] = min(max(pos[order[a], 0] + jitter[a], RADIUS), width - RADIUS)
    stay = np.flatnonzero(~remove)
    heights = stack_heights(pos[stay, 0], pos[stay, 1], xs, reach, -RADIUS)
    for a in range(k):
        pos[order[a], 0] = xs[a]
        pos[order[a], 1] = heights[a]
        s = slots[a]
        color[s] = colors[a]
        kind[s] = _BUBBLE
        hp[s] = 0
        aux[s] = 0


@_jit
def compact_grid(
    pos, kind, color, hp, width, height, g, channel_of, value_of, wanted_colors, crates, balloons
):  # pragma: no cover - compiled
    """:func:`sbi_churn.env.render.compact_grid`'s channels on a ``g x g`` grid, flat
    ``(12 g^2,)`` float32:
    items in index order, each marking the cell holding its centre in the channel
    ``channel_of[kind]`` (-1: its colour's) with ``value_of[kind]`` (a crate: hp / 3), a
    balloon also in channel 10; in channel 11 the items an open goal wants (bubbles of
    ``wanted_colors[colour] > 0``, crates if ``crates``, balloons if ``balloons``)."""
    cells = g * g
    grid = np.zeros(12 * cells, np.float32)
    sx, sy = g / width, g / height
    for k in range(kind.shape[0]):
        col = int(np.floor(pos[k, 0] * sx))
        row = int(np.floor((height - pos[k, 1]) * sy))
        if row < 0 or row >= g or col < 0 or col >= g:
            continue
        cell = row * g + col
        kd = kind[k]
        channel = channel_of[kd]
        if channel < 0:
            channel = color[k]
        value = hp[k] / 3.0 if kd == _CRATE else value_of[kd]
        grid[channel * cells + cell] = value
        if kd == _BALLOON:
            grid[10 * cells + cell] = 1.0
        if (
            (kd == _BUBBLE and wanted_colors[color[k]] > 0)
            or (kd == _CRATE and crates)
            or (kd == _BALLOON and balloons)
        ):
            grid[11 * cells + cell] = 1.0
    return grid


@_jit
def pop_group(pos, kind, color, labels, tapped):  # pragma: no cover - compiled
    """For :meth:`BlastGame._move`, a tap on a bubble: ``(popped, balloons, crates)`` masks
    ``(n,)``: the tapped bubble's group; the balloons of its colour and the crates within
    ``TOUCH`` of a member (:func:`sbi_churn.env.effects.touching`'s squared distances)."""
    n = kind.shape[0]
    popped = labels == labels[tapped]
    members = np.flatnonzero(popped)
    balloons = np.zeros(n, np.bool_)
    crates = np.zeros(n, np.bool_)
    for k in range(n):
        kd = kind[k]
        if not (kd == _CRATE or (kd == _BALLOON and color[k] == color[tapped])):
            continue
        for m in members:
            dx = pos[k, 0] - pos[m, 0]
            dy = pos[k, 1] - pos[m, 1]
            if dx * dx + dy * dy <= _TOUCH2:
                if kd == _CRATE:
                    crates[k] = True
                else:
                    balloons[k] = True
                break
    return popped, balloons, crates
