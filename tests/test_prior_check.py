"""The prior predictive check: the model's own prior draws of every level's rates, and shares
of them inside the plausible ranges of a released game."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numpyro")

from sbi_churn.population.prior_check import PLAUSIBLE, prior_predictive_check
from sbi_churn.population.typegrid import TypeGrid
from sbi_churn.tables.errors import SbiChurnError

GRID = TypeGrid(4, 8)


@pytest.fixture(scope="module")
def check():
    covariates = np.random.default_rng(1).standard_normal((6, 2))
    return prior_predictive_check(covariates, draws=40, grid=GRID, seed=3)


def test_draws_cover_every_level_and_are_rates(check):
    for rates in (check.pass_rate, check.churn_rate):
        assert rates.shape == (40, 6)
        assert np.all((rates >= 0) & (rates <= 1))
    assert check.pass_rate.std(axis=0).min() > 0  # draws, not one value


def test_shares_count_the_draws_inside_the_ranges(check):
    lo, hi = PLAUSIBLE["churn_rate"]
    inside = (check.churn_rate >= lo) & (check.churn_rate <= hi)
    assert check.share_within()["churn_rate"] == pytest.approx(inside.mean())
    assert check.share_of_games_within()["churn_rate"] == pytest.approx(inside.all(axis=1).mean())
    assert check.share_of_games_within()["pass_rate"] <= check.share_within()["pass_rate"]
    table = check.quantiles()
    assert table.loc["highest churn_rate of a game", "q50"] == pytest.approx(
        np.quantile(check.churn_rate.max(axis=1), 0.5)
    )
    assert "of draws at every level" in check.to_text()


def test_the_same_seed_gives_the_same_draws_and_a_range_nothing_meets_fails(check):
    covariates = np.random.default_rng(1).standard_normal((6, 2))
    again = prior_predictive_check(covariates, draws=40, grid=GRID, seed=3)
    np.testing.assert_array_equal(again.churn_rate, check.churn_rate)
    impossible = prior_predictive_check(
        covariates, draws=5, grid=GRID, ranges={"pass_rate": (2.0, 3.0), "churn_rate": (0, 1)}
    )
    assert impossible.share_within() == {"pass_rate": 0.0, "churn_rate": 1.0}


def test_bad_covariates_and_draws_are_named():
    with pytest.raises(SbiChurnError, match="covariates must be a finite"):
        prior_predictive_check(np.array([1.0, np.nan]))
    with pytest.raises(SbiChurnError, match="draws must be a whole number"):
        prior_predictive_check(np.zeros((3, 1)), draws=0)


def test_the_predictor_checks_the_covariates_a_fit_would_see():
    from sbi_churn.population.bayes_model import simulate_dataset
    from sbi_churn.predictors.bayesian import BayesianPopulationPredictor

    features, human, _ = simulate_dataset(8, 2, seed=4)
    model = BayesianPopulationPredictor(n_skill=4, max_failures=8, position_trend=True)
    check = model.prior_predictive(features, human[human["level"] <= 6], draws=10, seed=1)
    assert check.pass_rate.shape == (10, 8)
    assert not hasattr(model, "draws_")  # no fit
