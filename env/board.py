"""A level's starting board: the layout's items placed, settled and made playable.

The board depends only on the level (its own ``seed`` fills ``.`` cells and jitters the
columns), so every play of a level starts on the same board, and it is computed once per
level per process.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import effects as fx
from .levels import Level
from .physics import INITIAL, RADIUS, Pile

__all__ = ["initial_board"]


@lru_cache(maxsize=512)
def _board(level: Level, width: float, height: float):
    rng = np.random.default_rng(level.seed)
    cdf = np.cumsum(level.spawn_weights) / sum(level.spawn_weights)
    pos, kind, color, hp = [], [], [], []
    for r, row in enumerate(level.layout):
        y = (level.rows - 1 - r + 0.5) * 2 * RADIUS
        for c, ch in enumerate(row):
            if ch == "-":
                continue
            x = 0.25 * RADIUS + (c + 0.5) * 2 * RADIUS + rng.uniform(-0.05, 0.05) * RADIUS
            pos.append((x, y))
            if ch == ".":
                drawn = int(np.searchsorted(cdf, rng.random(), "right"))
                kind.append(fx.BUBBLE), color.append(drawn), hp.append(0)
            elif ch in "abcdef":
                kind.append(fx.BUBBLE), color.append("abcdef".index(ch)), hp.append(0)
            elif ch in "ABCDEF":
                kind.append(fx.BALLOON), color.append("ABCDEF".index(ch)), hp.append(0)
            else:
                kind.append(fx.CRATE), color.append(-1), hp.append(int(ch))
    pos = np.array(pos, dtype=np.float64)
    kind = np.array(kind, dtype=np.int8)
    color = np.array(color, dtype=np.int8)
    hp = np.array(hp, dtype=np.int8)
    pile = Pile(len(kind), width, height)
    pos = pile.settle(pos, INITIAL)
    bubbles = np.flatnonzero(kind == fx.BUBBLE)
    for _ in range(50):
        labels = fx.group_labels(pos, kind, color)
        if (labels >= 0).any() or len(bubbles) < 2:
            break
        color[bubbles] = color[rng.permutation(bubbles)]
    for a in (pos, kind, color, hp):
        a.setflags(write=False)
    return pos, kind, color, hp


def initial_board(level: Level, width: float, height: float):
    """``(pos (n, 2), kind (n,), color (n,), hp (n,))`` of the level's starting board, read-only
    arrays shared between games (copy before changing them)."""
    return _board(level, width, height)
