"""What a move does to the board: item kinds, touching groups, and booster blasts.

Items are circles of radius R (:data:`sbi_churn.env.physics.RADIUS`). Two items *touch* when
their centres are closer than ``TOUCH = 2.2 R`` (10 % slack over contact, so a settled pile's
neighbours touch and its diagonal neighbours, 2.83 R apart, do not).

Boosters (made where the tap was, from a popped group of ``s`` bubbles):

- ``s >= 5``: a *rocket*, horizontal or vertical at random: clears a line 2 R wide.
- ``s >= 7``: a *bomb*: clears every item within ``BOMB_RADIUS = 5 R``.
- ``s >= 9``: a *colour bomb*: clears every bubble of the group's colour.

Tapping a booster fires it together with every booster touching it (a combination, fired at
the tapped booster's position): k combined boosters widen rockets to both directions and
``(1 + (k - 1) / 2)`` times their width, widen the bomb radius by the same factor, and each
non-colour-bomb booster combined with a colour bomb adds the board's most common other colour.
Boosters hit by a blast fire on their own (chain reactions).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import kernels
from .physics import RADIUS

__all__ = [
    "BALLOON",
    "BOMB",
    "BOOSTERS",
    "BUBBLE",
    "COLOR_BOMB",
    "CRATE",
    "KIND_NAMES",
    "ROCKET",
    "blast",
    "booster_for",
    "group_labels",
    "group_labels_numpy",
    "touched_by",
    "touching",
    "touching_groups",
    "touching_pairs",
]

BUBBLE, BALLOON, CRATE, ROCKET, BOMB, COLOR_BOMB = range(6)
KIND_NAMES = ("bubble", "balloon", "crate", "rocket", "bomb", "color_bomb")
BOOSTERS = (ROCKET, BOMB, COLOR_BOMB)
TOUCH = 2.2 * RADIUS
TOUCH2 = TOUCH * TOUCH
BOMB_RADIUS = 5.0 * RADIUS
ROCKET_MIN, BOMB_MIN, COLOR_BOMB_MIN = 5, 7, 9


def booster_for(group_size: int) -> int | None:
    """The booster kind a popped group of ``group_size`` bubbles makes, or None."""
    if group_size >= COLOR_BOMB_MIN:
        return COLOR_BOMB
    if group_size >= BOMB_MIN:
        return BOMB
    if group_size >= ROCKET_MIN:
        return ROCKET
    return None


def _components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Connected-component labels ``(n,)`` of the graph with edges (i, j), by union-find; each
    component's label is its lowest node (every union hangs the larger root under the smaller
    one). Without path compression: on a board's few dozen edges the trees stay shallow, and
    the plain walk costs half as much in Python."""
    parent = list(range(n))
    for a, b in zip(i.tolist(), j.tolist(), strict=True):
        while parent[a] != a:
            a = parent[a]
        while parent[b] != b:
            b = parent[b]
        if a < b:
            parent[b] = a
        elif b < a:
            parent[a] = b
    roots = [0] * n
    for k in range(n):
        r = k
        while parent[r] != r:
            r = parent[r]
        roots[k] = r
    return np.asarray(roots)


@lru_cache(maxsize=64)
def _upper_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Every index pair ``i < j`` of ``n`` items, row-major, read-only."""
    i, j = np.triu_indices(n, 1)
    i.setflags(write=False)
    j.setflags(write=False)
    return i, j


@lru_cache(maxsize=64)
def _negative_codes(n: int) -> np.ndarray:
    """``-1, -2, ..., -n``, read-only."""
    codes = -1 - np.arange(n)
    codes.setflags(write=False)
    return codes


def touching_pairs(pos: np.ndarray) -> np.ndarray:
    """All pairs ``(p, 2)`` of items at most :data:`TOUCH` apart, ``i < j``, row-major.

    Every pair's squared distance at once: on a board's ~80 items (3 200 pairs) this beats
    building and querying a k-d tree (~37 against ~44 µs), and finds the same pairs."""
    i, j = _upper_pairs(len(pos))
    near = _within_touch(pos, i, j)
    return np.stack([i[near], j[near]], axis=1)


def _within_touch(pos: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Whether items ``i`` and ``j`` are at most :data:`TOUCH` apart, per pair."""
    x, y = pos[:, 0], pos[:, 1]
    dx = x[i] - x[j]
    dy = y[i] - y[j]
    return dx * dx + dy * dy <= TOUCH2


def touching_groups(pairs: np.ndarray, kind: np.ndarray, color: np.ndarray) -> np.ndarray:
    """Group label per item ``(n,)``: bubbles in a same-colour touching group of >= 2 share a
    label (the group's lowest item index); every other item has label -1. ``pairs`` from
    :func:`touching_pairs`."""
    i, j = pairs[:, 0], pairs[:, 1]
    code = _group_code(kind, color)
    keep = code[i] == code[j]
    return _labels(len(kind), i[keep], j[keep])


def group_labels(pos: np.ndarray, kind: np.ndarray, color: np.ndarray) -> np.ndarray:
    """``touching_groups(touching_pairs(pos), kind, color)``: per item ``(n,)`` the lowest
    index of its same-colour touching group of >= 2 bubbles, else -1. Compiled
    (:func:`sbi_churn.env.kernels.group_labels`) where numba is installed, else
    :func:`group_labels_numpy`; the same labels."""
    if kernels.AVAILABLE:
        return kernels.group_labels(pos, kind, color)
    return group_labels_numpy(pos, kind, color)


def group_labels_numpy(pos: np.ndarray, kind: np.ndarray, color: np.ndarray) -> np.ndarray:
    """:func:`group_labels` in numpy, without the touching pairs of different colours or
    kinds: only the pairs of equal :func:`_group_code` are measured (a fifth of them on a
    five-colour board), the same labels for less work."""
    n = len(kind)
    i, j = _upper_pairs(n)
    code = _group_code(kind, color)
    same = code[i] == code[j]
    i, j = i[same], j[same]
    near = _within_touch(pos, i, j)
    return _labels(n, i[near], j[near])


def _group_code(kind: np.ndarray, color: np.ndarray) -> np.ndarray:
    """One code per item: a bubble's colour, or a negative number of its own for any other
    item, so two touching items belong to one group exactly when their codes are equal."""
    return np.where(kind == BUBBLE, color, _negative_codes(len(kind)))


def _labels(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """Group labels ``(n,)`` from the same-group touching edges ``(i, j)``: each component's
    lowest item where it has >= 2 items, -1 elsewhere."""
    labels = np.empty(n, dtype=np.int64)
    labels.fill(-1)  # np.full's Python wrapper costs as much as the fill
    if len(i) == 0:
        return labels
    comp = _components(n, i, j)
    sizes = np.bincount(comp, minlength=n)
    in_group = sizes[comp] >= 2
    labels[in_group] = comp[in_group]
    return labels


def touching(pos: np.ndarray, members: np.ndarray) -> np.ndarray:
    """``touched_by(touching_pairs(pos), members)`` without the pairs, for a connected group
    (every member touches another): items within :data:`TOUCH` of a member, the members
    included; the same squared distances as :func:`touching_pairs`."""
    m = pos[members]
    dx = pos[:, 0] - m[:, 0, None]
    dy = pos[:, 1] - m[:, 1, None]
    return np.logical_or.reduce(dx * dx + dy * dy <= TOUCH2, axis=0)


def touched_by(pairs: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Mask ``(n,)`` of items touching at least one item of the mask ``members``."""
    out = np.zeros(len(members), dtype=bool)
    i, j = pairs[:, 0], pairs[:, 1]
    out[j[members[i]]] = True
    out[i[members[j]]] = True
    return out


def _touching_boosters(pairs: np.ndarray, kind: np.ndarray, start: int) -> np.ndarray:
    """Indices of the boosters connected to ``start`` through touching boosters."""
    is_booster = kind >= ROCKET
    both = pairs[is_booster[pairs[:, 0]] & is_booster[pairs[:, 1]]]
    reach = np.zeros(len(kind), dtype=bool)
    reach[start] = True
    while True:
        grown = reach | touched_by(both, reach)
        if grown.sum() == reach.sum():
            return np.flatnonzero(reach)
        reach = grown


def _area(pos, kind, color, at, kinds, aux_dirs, colors, k):
    """Items hit by boosters ``kinds`` fired together (k of them) at position ``at``."""
    hit = np.zeros(len(kind), dtype=bool)
    widen = 1.0 + 0.5 * (k - 1)
    dx = np.abs(pos[:, 0] - at[0])
    dy = np.abs(pos[:, 1] - at[1])
    for kd, direction in zip(kinds, aux_dirs, strict=True):
        if kd == ROCKET:
            half = RADIUS * widen
            if k > 1 or direction == 0:
                hit |= dy < half
            if k > 1 or direction == 1:
                hit |= dx < half
        elif kd == BOMB:
            hit |= dx * dx + dy * dy < (BOMB_RADIUS * widen) ** 2
    for c in colors:
        hit |= (kind == BUBBLE) & (color == c)
    return hit


def blast(
    pos: np.ndarray,
    kind: np.ndarray,
    color: np.ndarray,
    aux: np.ndarray,
    pairs: np.ndarray,
    start: int,
) -> tuple[np.ndarray, int]:
    """Fire the booster ``start`` with the boosters touching it, then any chain reactions.

    Returns ``(hit, fired)``: a bool mask ``(n,)`` of every item the blasts reached (fired
    boosters included) and how many boosters fired.
    """
    combo = _touching_boosters(pairs, kind, start)
    k = len(combo)
    combo_colors = [int(color[i]) for i in combo if kind[i] == COLOR_BOMB]
    if combo_colors and k > len(combo_colors):
        # Each other booster in a colour-bomb combination adds the most common other colour.
        bubbles = color[(kind == BUBBLE) & ~np.isin(color, combo_colors)]
        extra = np.argsort(-np.bincount(bubbles, minlength=6), kind="stable")
        combo_colors += [int(c) for c in extra[: k - len(combo_colors)]]
    hit = _area(pos, kind, color, pos[start], kind[combo], aux[combo], combo_colors, k)
    fired = np.zeros(len(kind), dtype=bool)
    fired[combo] = True
    hit[combo] = True
    while True:
        chain = np.flatnonzero(hit & ~fired & (kind >= ROCKET))
        if len(chain) == 0:
            return hit, int(fired.sum())
        for i in chain.tolist():
            colors = [int(color[i])] if kind[i] == COLOR_BOMB else []
            hit |= _area(pos, kind, color, pos[i], kind[i : i + 1], aux[i : i + 1], colors, 1)
            fired[i] = True
