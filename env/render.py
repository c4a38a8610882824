"""Pictures of a board: the agent's RGB view, a larger frame for people, the compact grid.

Rendering stamps precomputed shapes: for every item kind a list of pixel offsets and colours,
so one fancy assignment per kind draws all items of that kind (~30 µs for an 84 x 84 frame,
against ~230 µs for a loop over circles). World y points up; images have row 0 at the top.
The playfield is scaled uniformly into the square frame and centred (letterboxed).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from . import effects as fx
from .levels import PALETTE
from .physics import RADIUS

__all__ = [
    "COMPACT_CHANNELS",
    "COMPACT_GRID",
    "VECTOR_SIZE",
    "compact_grid",
    "frame",
    "vector",
]

BACKGROUND = np.array((32, 36, 48), dtype=np.uint8)
FIELD = np.array((52, 58, 76), dtype=np.uint8)
CRATE_RGB = np.array([(150, 105, 60), (120, 80, 40), (90, 55, 25)], dtype=np.uint8)  # hp 1..3
BOOSTER_RGB = {fx.ROCKET: (235, 235, 235), fx.BOMB: (20, 20, 20), fx.COLOR_BOMB: (255, 255, 255)}
COMPACT_GRID = 16
#: Compact channels: 6 bubble colours (balloons 0.5), rocket, bomb, colour bomb, crate hp / 3,
#: balloon.
COMPACT_CHANNELS = 11
VECTOR_SIZE = 12


@lru_cache(maxsize=64)
def _stamps(r_px: float):
    """Pixel offsets (dy, dx) and a shading factor for a disc, a ring and a square."""
    k = int(np.ceil(r_px))
    dy, dx = np.mgrid[-k : k + 1, -k : k + 1]
    d = np.hypot(dy + 0.5, dx + 0.5) / max(r_px, 0.5)
    disc = d <= 1.0
    # A soft highlight toward the upper left makes bubbles read as bubbles at large sizes.
    shade = np.clip(
        1.15 - 0.35 * np.hypot(dy / max(r_px, 1) + 0.35, dx / max(r_px, 1) + 0.35), 0.6, 1.15
    )
    square = (np.abs(dy + 0.5) <= 0.9 * r_px) & (np.abs(dx + 0.5) <= 0.9 * r_px)
    inner = d <= 0.45
    return {
        "disc": (dy[disc], dx[disc], shade[disc]),
        "square": (dy[square], dx[square], np.ones(square.sum())),
        "inner": (dy[inner], dx[inner], np.ones(inner.sum())),
    }


def _paint(flat, width, centre, stamp, rgb, shaded: bool):
    """Paint ``stamp`` at flat pixel indices ``centre`` ``(m,)`` of a padded image viewed as
    ``flat`` ``(pixels, 3)`` with rows ``width`` wide, in colours ``rgb`` ``(m, 3)``."""
    dy, dx, shade = stamp
    if len(centre) == 0:
        return
    idx = centre[:, None] + (dy * width + dx)[None, :]
    if shaded:
        flat[idx] = np.clip(rgb[:, None, :] * shade[None, :, None], 0, 255).astype(np.uint8)
    else:
        flat[idx] = rgb[:, None, :]


def _item_colors(game) -> tuple[np.ndarray, np.ndarray]:
    """Body and inner-mark colours ``(n, 3)`` uint8 of every item."""
    kind = game.kind
    palette = np.array([PALETTE[c] for c in game.level.colors], dtype=np.uint8)
    own = palette[np.clip(game.color, 0, len(palette) - 1)]
    body = own.copy()
    for k, booster_rgb in BOOSTER_RGB.items():
        body[kind == k] = booster_rgb
    crate = kind == fx.CRATE
    body[crate] = CRATE_RGB[np.clip(game.hp[crate], 1, 3) - 1]
    inner = own.copy()
    inner[kind == fx.BALLOON] = 255
    return body, inner


def frame(game, size: int = 84) -> np.ndarray:
    """The board as a ``(size, size, 3)`` uint8 image; items above the playfield are hidden.

    Bubbles are discs of their colour, balloons discs with a white centre, crates squares
    (darker with more hit points), rockets white discs and colour bombs white discs with a
    centre of their colour, bombs black discs. Frames larger than 84 px are shaded."""
    W, H = game.width, game.height
    scale = size / max(W, H)
    st = _stamps(RADIUS * scale * 0.95)
    pad = 2 * int(np.ceil(RADIUS * scale)) + 2  # stamps never fall off the padded image
    full = size + 2 * pad
    ox, oy = pad + (size - W * scale) / 2, pad + (size - H * scale) / 2
    img = np.empty((full, full, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    y0, y1 = round(oy), round(oy + H * scale)
    x0, x1 = round(ox), round(ox + W * scale)
    img[y0:y1, x0:x1] = FIELD
    pos, kind = game.pos, game.kind
    visible = pos[:, 1] < H + 0.5 * RADIUS
    cx = np.floor(ox + pos[:, 0] * scale).astype(np.int64)
    cy = np.floor(oy + (H - pos[:, 1]) * scale).astype(np.int64)
    centre = cy * full + cx
    body, inner = _item_colors(game)
    shaded = size > 84
    flat = img.reshape(-1, 3)
    crate = kind == fx.CRATE
    m = visible & ~crate
    _paint(flat, full, centre[m], st["disc"], body[m], shaded)
    m = visible & crate
    _paint(flat, full, centre[m], st["square"], body[m], shaded)
    m = visible & ((kind == fx.BALLOON) | (kind == fx.ROCKET) | (kind == fx.COLOR_BOMB))
    _paint(flat, full, centre[m], st["inner"], inner[m], False)
    return np.ascontiguousarray(img[pad : pad + size, pad : pad + size])


def compact_grid(game) -> np.ndarray:
    """Occupancy channels ``(COMPACT_CHANNELS, 16, 16)`` float32 in [0, 1], channels first.

    Each item marks the grid cell holding its centre (the playfield scaled into the grid like
    the image); channel values as in :data:`COMPACT_CHANNELS`.
    """
    G = COMPACT_GRID
    W, H = game.width, game.height
    scale = G / max(W, H)
    ox, oy = (G - W * scale) / 2, (G - H * scale) / 2
    grid = np.zeros((COMPACT_CHANNELS, G, G), dtype=np.float32)
    pos, kind = game.pos, game.kind
    col = np.floor(ox + pos[:, 0] * scale).astype(np.int64)
    row = np.floor(oy + (H - pos[:, 1]) * scale).astype(np.int64)
    ok = (row >= 0) & (row < G) & (col >= 0) & (col < G)
    channel = np.where(kind == fx.CRATE, 9, np.where(kind >= fx.ROCKET, kind + 3, game.color))
    value = np.where(kind == fx.CRATE, game.hp / 3.0, np.where(kind == fx.BALLOON, 0.5, 1.0))
    grid[channel[ok], row[ok], col[ok]] = value[ok]
    balloon = ok & (kind == fx.BALLOON)
    grid[10, row[balloon], col[balloon]] = 1.0
    return grid


def vector(game) -> np.ndarray:
    """The numeric state ``(12,)`` float32 in [0, 1]: moves left / budget, budget / 200
    (capped), then per goal slot (4) goal units left / required, then the 4 slots' in-use
    flags, then the level's share of goal units cleared, then whether a booster is on the
    board."""
    v = np.zeros(VECTOR_SIZE, dtype=np.float32)
    v[0] = game.moves_left / game.move_budget
    v[1] = min(game.move_budget, 200) / 200
    n = len(game.level.goals)
    v[2 : 2 + n] = game.goals_left / game.goal_counts
    v[6 : 6 + n] = 1.0
    v[10] = game.goals_cleared / game.goals_required
    v[11] = float((game.kind >= fx.ROCKET).any())
    return v
