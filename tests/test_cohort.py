"""The virtual-human cohort simulator: reproducible from its seed, and behaving as documented."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sbi_churn.tables.errors import SbiChurnError
from sbi_churn.virtual_humans.cohort import CohortConfig, SkillCurves, simulate_cohort


def _curves(n_levels: int = 12, hard: tuple[int, ...] = (6, 11)) -> SkillCurves:
    grid = np.linspace(-3, 3, 9)
    difficulty = np.linspace(-1.5, 0.5, n_levels)
    difficulty[list(hard)] += 1.5
    p = 0.01 + 0.98 / (1 + np.exp(-(grid[None] - difficulty[:, None]) / 0.6))
    return SkillCurves(grid, p, 0.5 * p)


def test_small_cohort_is_bit_identical_from_its_seed():
    config = CohortConfig(n_players=2000)
    first = simulate_cohort(_curves(), config, seed=7)
    second = simulate_cohort(_curves(), config, seed=7)
    for a, b in zip(first, second, strict=True):
        pd.testing.assert_frame_equal(a, b, check_exact=True)
    other, _ = simulate_cohort(_curves(), config, seed=8)
    assert not other.equals(first[0])


def test_rates_are_valid_and_players_only_decrease():
    human, attempts = simulate_cohort(_curves(), CohortConfig(n_players=3000), seed=1)
    assert human["level"].tolist() == list(range(1, 13))
    assert np.all(np.diff(human["players"].to_numpy()) <= 0)
    # churned at level l = players(l) - players(l + 1)
    churned = human["churn_rate"].to_numpy()[:-1] * human["players"].to_numpy()[:-1]
    np.testing.assert_allclose(churned, -np.diff(human["players"].to_numpy()), atol=1e-6)
    assert (attempts["passed"] <= attempts["players"]).all()


def test_spike_levels_are_harder_and_lose_more_players():
    human, _ = simulate_cohort(_curves(), CohortConfig(n_players=20_000), seed=3)
    spike, before = human.set_index("level").loc[7], human.set_index("level").loc[6]
    assert spike["pass_rate"] < before["pass_rate"] - 0.1
    assert spike["churn_rate"] > before["churn_rate"]


def test_background_hazard_alone_gives_its_rate():
    grid = np.array([-1.0, 1.0])
    curves = SkillCurves(grid, np.ones((5, 2)), np.zeros((5, 2)))  # always pass, never bored
    config = CohortConfig(n_players=50_000, background_hazard=0.02, boredom_max=0.0)
    human, _ = simulate_cohort(curves, config, seed=0)
    se = np.sqrt(0.02 * 0.98 / human["players"].to_numpy())
    assert np.all(np.abs(human["churn_rate"].to_numpy() - 0.02) < 4 * se)
    assert np.allclose(human["pass_rate"], 1.0)


def test_curves_must_be_monotone_in_skill_and_well_shaped():
    grid = np.array([0.0, 1.0])
    with pytest.raises(SbiChurnError, match="level 2 decreases with skill"):
        SkillCurves(grid, np.array([[0.2, 0.5], [0.6, 0.4]]), np.zeros((2, 2)))
    with pytest.raises(SbiChurnError, match="shape"):
        SkillCurves(grid, np.zeros((2, 3)), np.zeros((2, 3)))
    with pytest.raises(SbiChurnError, match="strictly increasing"):
        SkillCurves(np.array([1.0, 0.0]), np.zeros((2, 2)), np.zeros((2, 2)))
