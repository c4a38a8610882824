"""Planning fidelity: a coarse settle that still keeps the pile inside the playfield."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from sbi_churn.env import BlastGame, load_level
from sbi_churn.env.physics import RADIUS
from sbi_churn.env.policies import random_policy
from tiny_levels import level_data

FULL_5X5 = level_data(name="full 5x5")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_full_board_at_planning_fidelity_stays_within_reach_of_the_taps(seed):
    # Before the overflow steps, 6 fixed steps let columns hang: on this board the pile grew
    # towers 10+ rows above the top and every target ended out of the taps' reach.
    game = BlastGame(load_level(FULL_5X5), seed=seed, move_budget=40, fidelity="planning")
    rng = np.random.default_rng(seed)
    while not game.done:
        assert game.action_mask().any() and game.legal_actions().size
        game.step(random_policy(game, rng))
        assert game.pos[:, 1].max() <= game.height + 3 * RADIUS
