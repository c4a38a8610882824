"""Levels of the blast puzzle: the JSON schema, loading with clear errors, and writing.

A level file is one JSON object (schema ``"sbi_churn/level-v1"``)::

    {
      "schema": "sbi_churn/level-v1",
      "name": "level_001",
      "columns": 8,                      # playfield width in bubble diameters, 5..12
      "rows": 9,                         # playfield height in bubble diameters, 5..12
      "colors": ["red", "green", "blue"],   # 2..6 names from PALETTE, no repeats
      "spawn_weights": [1, 1, 1],        # one positive weight per colour
      "move_limit": 25,                  # the human move limit, >= 1
      "goals": [{"type": "color", "color": "red", "count": 30},
                {"type": "crate", "count": 4},
                {"type": "balloon", "count": 3}],
      "layout": ["........", ...],       # `rows` strings of `columns` cells, top row first
      "seed": 12345                      # fixes the random fill of '.' cells and the jitter
    }

Layout cells: ``.`` a bubble of a colour drawn from the spawn weights, ``a``..``f`` a bubble of
colour 0..5, ``A``..``F`` a balloon of colour 0..5, ``1``..``3`` a crate with that many hit
points, ``-`` an empty cell (what is above it falls in). Crate and balloon goals may not ask
for more than the layout holds, since obstacles never respawn.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sbi_churn.tables.errors import SbiChurnError

__all__ = [
    "GOAL_TYPES",
    "PALETTE",
    "SCHEMA",
    "Goal",
    "Level",
    "LevelError",
    "level_to_dict",
    "load_level",
    "write_level",
]

SCHEMA = "sbi_churn/level-v1"
#: Colour names a level may use, with their RGB values for rendering.
PALETTE: dict[str, tuple[int, int, int]] = {
    "red": (226, 62, 62),
    "green": (70, 190, 80),
    "blue": (60, 120, 230),
    "yellow": (245, 205, 50),
    "purple": (160, 80, 200),
    "orange": (245, 140, 40),
}
GOAL_TYPES = ("color", "crate", "balloon")
MIN_SIZE, MAX_SIZE = 5, 12  # 32 taps per axis stay finer than a bubble up to 12 diameters
CELL_CHARS = set(".-abcdefABCDEF123")


class LevelError(SbiChurnError, ValueError):
    """A level file or dict breaks the schema; the message names the file and the field."""

    def __init__(self, source: str, field_name: str, problem: str) -> None:
        self.source = source
        self.field = field_name
        super().__init__(f"{source}, field '{field_name}': {problem}.")


@dataclass(frozen=True)
class Goal:
    """One goal of a level: pop ``count`` bubbles of ``color``, or break ``count`` crates, or
    pop ``count`` balloons. ``color`` is a colour name for ``type == "color"``, else None."""

    type: str
    count: int
    color: str | None = None


@dataclass(frozen=True)
class Level:
    """A validated level (see the module docstring for the meaning of each field)."""

    name: str
    columns: int
    rows: int
    colors: tuple[str, ...]
    spawn_weights: tuple[float, ...]
    move_limit: int
    goals: tuple[Goal, ...]
    layout: tuple[str, ...]
    seed: int
    source: str = field(default="<dict>", compare=False)

    @property
    def goals_required(self) -> int:
        """Total goal units of the level, sum of the goals' counts."""
        return sum(g.count for g in self.goals)

    def count_cells(self, chars: str) -> int:
        """How many layout cells hold one of ``chars``."""
        return sum(row.count(c) for row in self.layout for c in chars)


def _require(data: dict, key: str, types: tuple[type, ...], source: str, what: str) -> Any:
    if key not in data:
        raise LevelError(source, key, f"is missing; expected {what}")
    value = data[key]
    # bool is an int in Python; a level never means True as a number.
    if (isinstance(value, bool) and bool not in types) or not isinstance(value, types):
        raise LevelError(source, key, f"is {value!r}; expected {what}")
    return value


def _int_in(data: dict, key: str, lo: int, hi: int, source: str) -> int:
    value = _require(data, key, (int,), source, f"an integer in [{lo}, {hi}]")
    if not lo <= value <= hi:
        raise LevelError(source, key, f"is {value}; expected an integer in [{lo}, {hi}]")
    return value


def _goals(data: dict, colors: tuple[str, ...], layout: tuple[str, ...], source: str):
    raw = _require(data, "goals", (list,), source, "a non-empty list of goal objects")
    if not raw or len(raw) > 4:
        raise LevelError(source, "goals", f"has {len(raw)} goals; expected 1 to 4")
    goals = []
    for k, g in enumerate(raw):
        where = f"goals[{k}]"
        if not isinstance(g, dict):
            raise LevelError(source, where, f"is {g!r}; expected an object")
        kind = g.get("type")
        if kind not in GOAL_TYPES:
            raise LevelError(source, f"{where}.type", f"is {kind!r}; expected one of {GOAL_TYPES}")
        count = g.get("count")
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise LevelError(source, f"{where}.count", f"is {count!r}; expected an integer >= 1")
        color = None
        if kind == "color":
            color = g.get("color")
            if color not in colors:
                raise LevelError(
                    source, f"{where}.color", f"is {color!r}; expected one of the level's colors"
                )
        else:
            chars = "123" if kind == "crate" else "ABCDEF"
            have = sum(row.count(c) for row in layout for c in chars)
            if count > have:
                raise LevelError(
                    source,
                    f"{where}.count",
                    f"asks for {count} {kind}s but the layout holds {have} (obstacles never "
                    "respawn)",
                )
        goals.append(Goal(type=kind, count=count, color=color))
    return tuple(goals)


def level_from_dict(data: Any, source: str = "<dict>") -> Level:
    """Validate a level dict (parsed JSON) and return the :class:`Level`."""
    if not isinstance(data, dict):
        raise LevelError(source, "<root>", f"is {type(data).__name__}; expected a JSON object")
    schema = data.get("schema", SCHEMA)
    if schema != SCHEMA:
        raise LevelError(source, "schema", f"is {schema!r}; expected {SCHEMA!r}")
    name = _require(data, "name", (str,), source, "a string")
    columns = _int_in(data, "columns", MIN_SIZE, MAX_SIZE, source)
    rows = _int_in(data, "rows", MIN_SIZE, MAX_SIZE, source)
    colors = _require(data, "colors", (list,), source, "a list of 2 to 6 colour names")
    if not 2 <= len(colors) <= 6 or len(set(colors)) != len(colors):
        raise LevelError(source, "colors", f"is {colors!r}; expected 2 to 6 distinct names")
    for c in colors:
        if c not in PALETTE:
            raise LevelError(source, "colors", f"has {c!r}; expected names from {list(PALETTE)}")
    weights = _require(data, "spawn_weights", (list,), source, "a list of positive numbers")
    if len(weights) != len(colors) or not all(
        isinstance(w, int | float) and not isinstance(w, bool) and w > 0 for w in weights
    ):
        raise LevelError(
            source,
            "spawn_weights",
            f"is {weights!r}; expected {len(colors)} positive numbers, one per colour",
        )
    move_limit = _int_in(data, "move_limit", 1, 10_000, source)
    layout = _require(data, "layout", (list,), source, f"a list of {rows} strings")
    if len(layout) != rows:
        raise LevelError(source, "layout", f"has {len(layout)} rows; expected {rows}")
    for r, row in enumerate(layout):
        if not isinstance(row, str) or len(row) != columns:
            raise LevelError(
                source, f"layout[{r}]", f"is {row!r}; expected a string of {columns} cells"
            )
        bad = set(row) - CELL_CHARS
        if bad:
            raise LevelError(
                source,
                f"layout[{r}]",
                f"has cells {sorted(bad)}; expected cells from '.-a-fA-F1-3'",
            )
        for ch in row:
            idx = "abcdef".find(ch.lower())
            if ch in "abcdefABCDEF" and idx >= len(colors):
                raise LevelError(
                    source,
                    f"layout[{r}]",
                    f"cell {ch!r} names colour {idx}, but the level has {len(colors)} colours",
                )
    filled = sum(len(row) - row.count("-") for row in layout)
    if filled < 2:
        raise LevelError(source, "layout", "holds fewer than 2 items; expected a filled board")
    seed = _require(data, "seed", (int,), source, "an integer")
    goals = _goals(data, tuple(colors), tuple(layout), source)
    return Level(
        name=name,
        columns=columns,
        rows=rows,
        colors=tuple(colors),
        spawn_weights=tuple(float(w) for w in weights),
        move_limit=move_limit,
        goals=goals,
        layout=tuple(layout),
        seed=seed,
        source=source,
    )


def load_level(path_or_dict: str | Path | dict | Level) -> Level:
    """Load and validate a level from a JSON file path or a parsed dict.

    Raises :class:`LevelError` naming the file and the field when the level breaks the schema.
    """
    if isinstance(path_or_dict, Level):
        return path_or_dict
    if isinstance(path_or_dict, dict):
        return level_from_dict(path_or_dict)
    path = Path(path_or_dict)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise LevelError(str(path), "<file>", f"cannot be read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LevelError(str(path), "<json>", f"is not valid JSON ({exc})") from None
    return level_from_dict(data, source=str(path))


def level_to_dict(level: Level) -> dict:
    """The JSON-ready dict of a level (inverse of :func:`level_from_dict`)."""
    goals = []
    for g in level.goals:
        d: dict[str, Any] = {"type": g.type}
        if g.color is not None:
            d["color"] = g.color
        d["count"] = g.count
        goals.append(d)
    weights = [int(w) if float(w).is_integer() else w for w in level.spawn_weights]
    return {
        "schema": SCHEMA,
        "name": level.name,
        "columns": level.columns,
        "rows": level.rows,
        "colors": list(level.colors),
        "spawn_weights": weights,
        "move_limit": level.move_limit,
        "goals": goals,
        "layout": list(level.layout),
        "seed": level.seed,
    }


def write_level(level: Level, path: str | Path) -> None:
    """Write one level as pretty JSON (layout rows one per line, so diffs stay readable)."""
    text = json.dumps(level_to_dict(level), indent=2)
    Path(path).write_text(text + "\n", encoding="utf-8")
