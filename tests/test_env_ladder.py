"""The ladder plays as designed: goal-greedy beats random, and pass rates fall along it."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from sbi_churn.env import BlastGame, is_spike, ladder
from sbi_churn.env.policies import POLICIES

EARLY = (2, 3, 5, 7)
LATE = (150, 156, 162, 168)  # two of them spikes
RUNS = 2


def pass_count(policy: str, levels: tuple[int, ...]) -> int:
    all_levels = ladder()
    passed = 0
    for i in levels:
        for run in range(RUNS):
            game = BlastGame(all_levels[i - 1], seed=500 + run)
            rng = np.random.default_rng(run)
            while not game.done:
                game.step(POLICIES[policy](game, rng))
            passed += game.passed
    return passed


def test_goal_greedy_passes_more_than_random_and_pass_rates_fall_along_the_ladder():
    assert sum(is_spike(i) for i in LATE) == 2
    greedy_early, greedy_late = pass_count("goal_greedy", EARLY), pass_count("goal_greedy", LATE)
    random_early, random_late = pass_count("random", EARLY), pass_count("random", LATE)
    n = RUNS * len(EARLY)
    # With 8 plays per cell a binomial standard error is at most 0.18; the design gaps
    # (early greedy ~0.95, late greedy ~0.4, random well below greedy) are over 2 of them.
    assert greedy_early + greedy_late > random_early + random_late
    assert greedy_early - greedy_late >= 0.35 * n
    assert random_early >= random_late
