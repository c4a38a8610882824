"""Level schema: loading, clear errors naming file and field, and the committed ladder."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from sbi_churn.env import LevelError, generate_ladder, ladder, load_level, write_level
from sbi_churn.env.levels import level_to_dict
from tiny_levels import level_data


def small_level(**changes) -> dict:
    """A 6 x 6 level with boosters and two crates in its layout."""
    six_by_six = {
        "columns": 6,
        "rows": 6,
        "colors": ["red", "green", "blue"],
        "move_limit": 10,
        "goals": [{"type": "color", "color": "red", "count": 10}, {"type": "crate", "count": 2}],
        "layout": ["......", "......", "..AB..", "......", ".1..2.", "......"],
        "seed": 7,
    }
    return level_data(**{**six_by_six, **changes})


def test_a_valid_level_round_trips_through_json(tmp_path):
    level = load_level(small_level())
    path = tmp_path / "tiny.json"
    write_level(level, path)
    again = load_level(path)
    assert again == level
    assert again.source == str(path)
    assert again.goals_required == 12


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"columns": 20}, "columns"),
        ({"colors": ["red", "mauve", "blue"]}, "colors"),
        ({"spawn_weights": [1, 1]}, "spawn_weights"),
        ({"move_limit": 0}, "move_limit"),
        ({"move_limit": True}, "move_limit"),
        ({"layout": ["......"] * 5}, "layout"),
        ({"layout": ["......"] * 5 + ["....."]}, "layout[5]"),
        ({"layout": ["......"] * 5 + ["..x..."]}, "layout[5]"),
        ({"layout": ["......"] * 5 + ["..f..."]}, "layout[5]"),
        ({"goals": []}, "goals"),
        ({"goals": [{"type": "coins", "count": 3}]}, "goals[0].type"),
        ({"goals": [{"type": "color", "color": "purple", "count": 3}]}, "goals[0].color"),
        ({"goals": [{"type": "crate", "count": 5}]}, "goals[0].count"),
        ({"goals": [{"type": "balloon", "count": -1}]}, "goals[0].count"),
        ({"schema": "other/v9"}, "schema"),
    ],
)
def test_a_malformed_level_names_the_file_and_the_field(tmp_path, changes, field):
    path = tmp_path / "broken.json"
    path.write_text(json.dumps(small_level(**changes)))
    with pytest.raises(LevelError) as err:
        load_level(path)
    assert err.value.field == field
    assert str(path) in str(err.value) and f"'{field}'" in str(err.value)


def test_a_missing_field_and_bad_json_are_reported(tmp_path):
    data = small_level()
    del data["move_limit"]
    with pytest.raises(LevelError, match="'move_limit': is missing"):
        load_level(data)
    path = tmp_path / "bad.json"
    path.write_text("{not json")
    with pytest.raises(LevelError, match=r"bad\.json.*not valid JSON"):
        load_level(path)
    with pytest.raises(LevelError, match="cannot be read"):
        load_level(tmp_path / "absent.json")


def test_the_committed_ladder_has_168_levels_that_the_generator_reproduces():
    levels = ladder()
    assert len(levels) == 168
    assert [lv.name for lv in levels[:2]] == ["level_001", "level_002"]
    # Level i depends only on (seed, i): the first levels regenerate exactly, move limits too.
    assert generate_ladder(n=2) == levels[:2]
    assert level_to_dict(levels[0])["schema"] == "sbi_churn/level-v1"


def test_difficulty_rises_along_the_ladder_in_colours_goals_and_obstacles():
    levels = ladder()
    early, late = levels[:40], levels[-40:]

    def mean(values):
        return sum(values) / len(values)

    assert mean([len(lv.colors) for lv in late]) > mean([len(lv.colors) for lv in early]) + 1
    assert mean([lv.goals_required for lv in late]) > 1.5 * mean(
        [lv.goals_required for lv in early]
    )
    assert mean([lv.count_cells("123ABCDEF") for lv in late]) > mean(
        [lv.count_cells("123ABCDEF") for lv in early]
    )
