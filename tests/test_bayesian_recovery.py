"""Heavier parameter recovery for the Bayesian population model (opt-in: ``pytest -m slow``).

Tables are simulated from the model with known parameters (features are standard normals);
the fast version of these checks lives in test_bayesian_predictor.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sbi_churn.population.bayes_model import GLOBAL_SITES, simulate_dataset
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor

pytestmark = pytest.mark.slow

N_LEVELS = 80


@pytest.fixture(scope="module")
def fitted():
    features, human, truth = simulate_dataset(N_LEVELS, 3, seed=5)
    held_out = np.arange(4, N_LEVELS + 1, 5)  # every fifth level: 16 levels without telemetry
    model = BayesianPopulationPredictor(num_chains=4, num_warmup=500, num_samples=500, seed=3)
    model.fit(features, human[~human.level.isin(held_out)])
    return model, features, human, truth, held_out


def test_global_parameters_fall_in_their_90_percent_intervals(fitted):
    model, _, _, truth, _ = fitted
    misses, n_params = [], 0
    for name in GLOBAL_SITES:
        draws = model.samples_[name].reshape(len(model.samples_[name]), -1)
        lo, hi = np.quantile(draws, [0.05, 0.95], axis=0)
        true = np.atleast_1d(truth[name])
        n_params += true.size
        misses += [f"{name}[{i}]" for i in range(true.size) if not lo[i] <= true[i] <= hi[i]]
    assert len(misses) <= int(stats.binom.ppf(0.99, n_params, 0.1)), f"missed {misses}"


def test_held_out_coverage_is_90_percent_within_binomial_error(fitted):
    model, features, human, _, held_out = fitted
    table = model.predict(features, interval=0.9).loc[held_out]
    obs = human.set_index("level").loc[held_out]
    hits = np.r_[
        (obs.pass_rate >= table.pass_rate_lo) & (obs.pass_rate <= table.pass_rate_hi),
        (obs.churn_rate >= table.churn_rate_lo) & (obs.churn_rate <= table.churn_rate_hi),
    ]
    # 32 intervals: the binomial standard error of the coverage is sqrt(0.9 * 0.1 / 32) = 0.053;
    # accept within 3 standard errors.
    se = np.sqrt(0.9 * 0.1 / hits.size)
    assert abs(hits.mean() - 0.9) <= 3 * se


def test_sampler_reports_no_divergences_and_converged_globals(fitted):
    diag = fitted[0].diagnostics()
    assert diag["divergences"] == 0
    assert diag["max_rhat"] <= 1.01
