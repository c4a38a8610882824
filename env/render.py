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
from . import kernels
from .levels import PALETTE
from .physics import RADIUS

__all__ = [
    "COMPACT_CHANNELS",
    "COMPACT_GRID",
    "VECTOR_SIZE",
    "compact_grid",
    "frame",
    "observation_shapes",
    "vector",
]

BACKGROUND = np.array((32, 36, 48), dtype=np.uint8)
FIELD = np.array((52, 58, 76), dtype=np.uint8)
CRATE_RGB = np.array([(150, 105, 60), (120, 80, 40), (90, 55, 25)], dtype=np.uint8)  # hp 1..3
BOOSTER_RGB = {fx.ROCKET: (235, 235, 235), fx.BOMB: (20, 20, 20), fx.COLOR_BOMB: (255, 255, 255)}
COMPACT_GRID = 16
#: Compact channels: 6 bubble colours (balloons 0.5), rocket, bomb, colour bomb, crate hp / 3,
#: balloon, goal (1 where the item is one an open goal still wants).
COMPACT_CHANNELS = 12
#: Vector: moves left, budget, 4 goal slots' units left, 4 in-use flags, share cleared, booster
#: on board (12), then what the goals still want: per colour of the level (6), crates, balloons.
VECTOR_SIZE = 20
_MAX_COLORS = 6


def observation_shapes(obs_mode: str) -> tuple[tuple[int, int, int], int]:
    """``(image shape, vector length)`` of the observation in ``obs_mode``: the 84 x 84 RGB
    frame (channels last) or the compact grid (channels first)."""
    if obs_mode == "rgb":
        return (84, 84, 3), VECTOR_SIZE
    return (COMPACT_CHANNELS, COMPACT_GRID, COMPACT_GRID), VECTOR_SIZE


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


@lru_cache(maxsize=64)
def _color_tables(colors: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Body and inner-mark colour look-up tables ``(6 kinds, 7 colours + none, 3)`` uint8,
    indexed by ``[kind, color + 1]``."""
    palette = np.zeros((7, 3), dtype=np.uint8)
    palette[1 : len(colors) + 1] = [PALETTE[c] for c in colors]
    body = np.tile(palette, (6, 1, 1))
    for k, booster_rgb in BOOSTER_RGB.items():
        body[k] = booster_rgb
    inner = np.tile(palette, (6, 1, 1))
    inner[fx.BALLOON] = 255
    return body, inner


def _item_colors(game) -> tuple[np.ndarray, np.ndarray]:
    """Body and inner-mark colours ``(n, 3)`` uint8 of every item."""
    body_lut, inner_lut = _color_tables(game.level.colors)
    code = (game.kind, game.color + 1)
    body = body_lut[code]
    crate = game.kind == fx.CRATE
    if crate.any():
        body[crate] = CRATE_RGB[np.clip(game.hp[crate], 1, 3) - 1]
    return body, inner_lut[code]


@lru_cache(maxsize=64)
def _code_tables(colors: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For the small frame: body and inner colour *codes* ``(6 kinds, 8, )`` uint8 indexed by
    ``[kind, color + 1]`` (crates add their hit points), and the code -> RGB table ``(15, 3)``.

    Codes: 0 background, 1 playfield, 2-7 the level's colours, 8 rocket, 9 bomb, 10 colour
    bomb, 11-13 crates with 1-3 hit points, 14 a balloon's white centre."""
    rgb = np.zeros((15, 3), dtype=np.uint8)
    rgb[0], rgb[1] = BACKGROUND, FIELD
    rgb[2 : 2 + len(colors)] = [PALETTE[c] for c in colors]
    rgb[8], rgb[9], rgb[10] = (BOOSTER_RGB[k] for k in (fx.ROCKET, fx.BOMB, fx.COLOR_BOMB))
    rgb[11:14] = CRATE_RGB
    rgb[14] = 255
    own = np.concatenate([[1], 2 + np.arange(7)]).astype(np.uint8)  # colour c -> code 2 + c
    body = np.tile(own, (6, 1))
    body[fx.ROCKET], body[fx.BOMB], body[fx.COLOR_BOMB], body[fx.CRATE] = 8, 9, 10, 10
    inner = np.tile(own, (6, 1))
    inner[fx.BALLOON] = 14
    return body, inner, rgb


@lru_cache(maxsize=256)
def _backdrop(width: float, height: float, size: int, pad: int) -> np.ndarray:
    """The empty padded frame: background with the playfield rectangle (read-only)."""
    full = size + 2 * pad
    scale = size / max(width, height)
    ox, oy = pad + (size - width * scale) / 2, pad + (size - height * scale) / 2
    img = np.empty((full, full, 3), dtype=np.uint8)
    img[:] = BACKGROUND
    img[round(oy) : round(oy + height * scale), round(ox) : round(ox + width * scale)] = FIELD
    img.setflags(write=False)
    return img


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
    img = _backdrop(W, H, size, pad).copy()  # a cached copy: filling costs ~50x more
    pos, kind = game.pos, game.kind
    visible = pos[:, 1] < H + 0.5 * RADIUS
    cx = np.floor(ox + pos[:, 0] * scale).astype(np.int64)
    cy = np.floor(oy + (H - pos[:, 1]) * scale).astype(np.int64)
    centre = cy * full + cx
    shaded = size > 84
    if not shaded:
        return _small_frame(game, size, pad, full, centre, visible, st)
    body, inner = _item_colors(game)
    flat = img.reshape(-1, 3)
    crate = kind == fx.CRATE
    m = visible & ~crate
    _paint(flat, full, centre[m], st["disc"], body[m], shaded)
    m = visible & crate
    _paint(flat, full, centre[m], st["square"], body[m], shaded)
    m = visible & ((kind == fx.BALLOON) | (kind == fx.ROCKET) | (kind == fx.COLOR_BOMB))
    _paint(flat, full, centre[m], st["inner"], inner[m], False)
    return np.ascontiguousarray(img[pad : pad + size, pad : pad + size])


def _small_frame(game, size, pad, full, centre, visible, st) -> np.ndarray:
    """An unshaded frame painted as colour codes (one byte a pixel, a scalar fancy assignment
    per shape, ~3x faster than RGB triples), then turned to RGB by one table look-up."""
    body_lut, inner_lut, rgb = _code_tables(game.level.colors)
    kind = game.kind
    code = (kind, game.color + 1)
    body = body_lut[code]
    crate = kind == fx.CRATE
    body[crate] = 10 + np.clip(game.hp[crate], 1, 3)
    label = _backdrop_codes(game.width, game.height, size, pad).copy()
    flat = label.reshape(-1)
    for mask, stamp, codes in (
        (visible & ~crate, st["disc"], body),
        (visible & crate, st["square"], body),
        (
            visible & ((kind == fx.BALLOON) | (kind == fx.ROCKET) | (kind == fx.COLOR_BOMB)),
            st["inner"],
            inner_lut[code],
        ),
    ):
        dy, dx, _ = stamp
        flat[centre[mask][:, None] + (dy * full + dx)[None, :]] = codes[mask][:, None]
    crop = np.ascontiguousarray(label[pad : pad + size, pad : pad + size]).reshape(-1)
    return rgb.take(crop, axis=0).reshape(size, size, 3)  # take: 4x faster than rgb[crop]


@lru_cache(maxsize=256)
def _backdrop_codes(width: float, height: float, size: int, pad: int) -> np.ndarray:
    """:func:`_backdrop` as colour codes (0 background, 1 playfield), read-only."""
    img = _backdrop(width, height, size, pad)
    codes = (img[..., 0] == FIELD[0]).astype(np.uint8)
    codes.setflags(write=False)
    return codes


#: Compact channel of each item kind (-1: the item's colour) and value (-1: crate hp / 3).
_COMPACT_CHANNEL = np.array([-1, -1, 9, fx.ROCKET + 3, fx.BOMB + 3, fx.COLOR_BOMB + 3])
_COMPACT_VALUE = np.array([1.0, 0.5, -1.0, 1.0, 1.0, 1.0])


def compact_grid(game) -> np.ndarray:
    """Occupancy channels ``(COMPACT_CHANNELS, 16, 16)`` float32 in [0, 1], channels first.

    Each item marks the grid cell holding its centre, the playfield stretched over the grid as
    the 32 x 32 taps are (so tap ``(r, c)`` falls in cell ``(r // 2, c // 2)``, whatever the
    level's shape: a policy can give each cell's taps a logit of their own); channel values
    as in :data:`COMPACT_CHANNELS`. Items are written in index order, so where two share a
    cell and channel the later one's value stays. The last channel
    is the goal panel laid on the board: 1 where the item counts towards a goal still open (a
    bubble of a colour still wanted, a crate or a balloon while their goal is open), which is
    what a person reads off the panel before choosing a tap.
    """
    G = COMPACT_GRID
    W, H = game.width, game.height
    if kernels.AVAILABLE:  # the same channels, written item by item (a sixth of the time)
        demand = game.goal_demand()
        grid = kernels.compact_grid(
            game.pos,
            game.kind,
            game.color,
            game.hp,
            float(W),
            float(H),
            G,
            _COMPACT_CHANNEL,
            _COMPACT_VALUE,
            demand.bubbles_by_color,
            demand.crates,
            demand.balloons,
        )
        return grid.reshape(COMPACT_CHANNELS, G, G)
    grid = np.zeros(COMPACT_CHANNELS * G * G, dtype=np.float32)
    pos, kind = game.pos, game.kind
    col = np.floor(pos[:, 0] * (G / W)).astype(np.int64)
    row = np.floor((H - pos[:, 1]) * (G / H)).astype(np.int64)
    # Viewed unsigned, a negative index is huge: one comparison per bound instead of two.
    ok = (row.view(np.uint64) < G) & (col.view(np.uint64) < G)
    channel = _COMPACT_CHANNEL[kind]
    own = channel < 0  # bubbles and balloons: the channel of their colour
    channel[own] = game.color[own]
    value = _COMPACT_VALUE[kind]
    crate = kind == fx.CRATE
    if crate.any():
        value[crate] = game.hp[crate] / 3.0
    cell = row * G + col
    grid[(channel * (G * G) + cell)[ok]] = value[ok]
    balloon = ok & (kind == fx.BALLOON)
    if balloon.any():
        grid[10 * G * G + cell[balloon]] = 1.0
    wanted = _wanted_items(game) & ok
    grid[11 * G * G + cell[wanted]] = 1.0
    return grid.reshape(COMPACT_CHANNELS, G, G)


def _wanted_items(game) -> np.ndarray:
    """``(n_items,)`` bool: the items an open goal still wants (see :func:`compact_grid`)."""
    demand = game.goal_demand()
    kind = game.kind
    bubble = kind == fx.BUBBLE
    wanted = np.zeros(len(kind), dtype=bool)
    if bubble.any():
        wanted[bubble] = demand.bubbles_by_color[game.color[bubble]] > 0
    if demand.crates:
        wanted |= kind == fx.CRATE
    if demand.balloons:
        wanted |= kind == fx.BALLOON
    return wanted


def vector(game) -> np.ndarray:
    """The numeric state ``(20,)`` float32 in [0, 1]: moves left / budget, budget / 200
    (capped), then per goal slot (4) goal units left / required, then the 4 slots' in-use
    flags, then the level's share of goal units cleared, then whether a booster is on the
    board; then the goal panel's content: per colour of the level (6 slots, in the level's
    colour order) the bubbles still wanted / the level's goal units, and whether a crate goal
    and a balloon goal are still open."""
    v = np.zeros(VECTOR_SIZE, dtype=np.float32)
    v[0] = game.moves_left / game.move_budget
    v[1] = min(game.move_budget, 200) / 200
    n = len(game.level.goals)
    v[2 : 2 + n] = game.goals_left / game.goal_counts
    v[6 : 6 + n] = 1.0
    v[10] = game.goals_cleared / game.goals_required
    v[11] = float((game.kind >= fx.ROCKET).any())
    demand = game.goal_demand()
    wanted = demand.bubbles_by_color[:_MAX_COLORS]
    v[12 : 12 + len(wanted)] = np.minimum(wanted / game.goals_required, 1.0)
    v[18] = float(demand.crates)
    v[19] = float(demand.balloons)
    return v
