"""Human-like players and Monte-Carlo skill curves of the virtual-human benchmark."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("pymunk")

from sbi_churn.agents.human_like import (
    FEATURE_NAMES,
    HumanLikePlayer,
    visible_move_features,
)
from sbi_churn.agents.skill_curves import (
    CurveSettings,
    curves_from_plays,
    estimate_skill_curves,
)
from sbi_churn.env import BlastGame, load_level
from tiny_levels import level_data


def _level(move_limit: int = 6, red: int = 12) -> object:
    goals = [{"type": "color", "color": "red", "count": red}, {"type": "crate", "count": 1}]
    return load_level(level_data(move_limit=move_limit, goals=goals))


def test_visible_features_describe_every_legal_move():
    game = BlastGame(_level(), seed=1)
    legal, features = visible_move_features(game)
    assert features.shape == (len(legal), len(FEATURE_NAMES))
    np.testing.assert_array_equal(legal, game.legal_actions())
    labels = game.group_labels()
    _, items = game.legal_targets()
    for k, item in enumerate(items):
        if labels[item] >= 0:
            size = int((labels == labels[item]).sum())
            assert features[k, 2] == size
            is_red = game.color[item] == 0
            assert features[k, 0] == (min(size, 12) if is_red else 0)
            assert features[k, 3] == (size >= 5)


def test_higher_skill_is_greedier_on_the_utility():
    game = BlastGame(_level(), seed=1)
    low = HumanLikePlayer(-3.0).probabilities(game)[1]
    high = HumanLikePlayer(3.0).probabilities(game)[1]
    assert np.isclose(low.sum(), 1) and np.isclose(high.sum(), 1)
    assert high.max() > low.max()
    entropy = lambda p: -(p * np.log(p + 1e-300)).sum()  # noqa: E731
    assert entropy(high) < entropy(low)


def test_skill_curves_resume_do_not_depend_on_the_workers_and_are_monotone(tmp_path):
    levels = [_level(move_limit=4), _level(move_limit=8)]
    settings = CurveSettings(skills=(-2.0, 0.0, 2.0), episodes=3, fidelity="full")
    plays = estimate_skill_curves(levels, tmp_path, settings, progress=False)
    assert len(plays) == 2 * 3 * 3
    first = (tmp_path / "plays_level_001.csv").read_bytes()
    (tmp_path / "plays_level_002.csv").unlink()  # as if interrupted after level 1
    again = estimate_skill_curves(levels, tmp_path, settings, progress=False)
    assert (tmp_path / "plays_level_001.csv").read_bytes() == first
    pd.testing.assert_frame_equal(again, plays)  # seeds depend on (level, skill, episode) only
    pooled = estimate_skill_curves(levels, tmp_path / "pooled", settings, workers=2, progress=False)
    pd.testing.assert_frame_equal(pooled, plays)  # and not on the number of worker processes
    curves = curves_from_plays(plays)
    assert curves.pass_probability.shape == (2, 3)
    assert np.all(np.diff(curves.pass_probability, axis=1) >= 0)
    assert np.all((curves.pass_probability > 0) & (curves.pass_probability < 1))


def test_features_when_a_goal_colour_is_not_on_the_board():
    level = load_level(
        level_data(
            name="no-green-yet",
            move_limit=5,
            goals=[{"type": "color", "color": "green", "count": 5}],
            layout=["ababa", "babab", "aabba", "bbaab", "aabba"],
            seed=1,
        )
    )
    game = BlastGame(level, seed=0)
    assert not (game.color == 2).any()
    legal, features = visible_move_features(game)
    assert len(legal) and (features[:, 0] == 0).all()  # no move pops a green bubble yet
