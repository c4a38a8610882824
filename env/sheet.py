"""A contact sheet: many levels' starting boards tiled into one image, with captions."""

from __future__ import annotations

import numpy as np

from .game import BlastGame
from .ladder import is_spike
from .levels import Level
from .render import frame

__all__ = ["contact_sheet"]


def _caption(level: Level, number: int) -> str:
    goals = " ".join(
        f"{g.count}{g.color[0].upper()}" if g.type == "color" else f"{g.count}{g.type[0]}"
        for g in level.goals
    )
    spike = " !" if is_spike(number) else ""
    return f"{number}{spike} m{level.move_limit} {goals}"


def contact_sheet(
    levels: list[Level], numbers: list[int], columns: int = 12, tile: int = 160
) -> np.ndarray:
    """``(rows * (tile + 14), columns * tile, 3)`` uint8: each level's starting board and a
    caption ``number [! for spikes] m<move limit> <goals>`` (goal counts with the colour's
    initial, ``c`` crates, ``b`` balloons)."""
    from PIL import Image, ImageDraw

    rows = -(-len(levels) // columns)
    cap = 14
    sheet = Image.new("RGB", (columns * tile, rows * (tile + cap)), (16, 18, 24))
    draw = ImageDraw.Draw(sheet)
    for k, (level, number) in enumerate(zip(levels, numbers, strict=True)):
        game = BlastGame(level, seed=0)
        x, y = (k % columns) * tile, (k // columns) * (tile + cap)
        sheet.paste(Image.fromarray(frame(game, tile)), (x, y))
        colour = (255, 120, 120) if is_spike(number) else (220, 220, 220)
        draw.text((x + 3, y + tile + 1), _caption(level, number), fill=colour)
    return np.asarray(sheet)
