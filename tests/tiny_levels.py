"""Small level files for the game's tests: one 5 x 5 board with a crate, varied per test."""

from __future__ import annotations


def level_data(**changes) -> dict:
    """A valid level-v1 dict (5 x 5, three colours, a red goal and a crate goal, one crate),
    with ``changes`` replacing its keys."""
    data = {
        "schema": "sbi_churn/level-v1",
        "name": "tiny",
        "columns": 5,
        "rows": 5,
        "colors": ["red", "blue", "green"],
        "spawn_weights": [1, 1, 1],
        "move_limit": 8,
        "goals": [{"type": "color", "color": "red", "count": 12}, {"type": "crate", "count": 1}],
        "layout": [".....", ".....", ".....", "..1..", "....."],
        "seed": 3,
    }
    data.update(changes)
    return data
