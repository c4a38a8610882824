"""The observed residuals' coordinates of the Bayesian predictor: a pilot run's kappa_0 and
residual centre, taken from the data and stored as numbers, and bad settings named."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sbi_churn.population.bayes_model import simulate_dataset
from sbi_churn.population.typegrid import TypeGrid
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor
from sbi_churn.tables.errors import SbiChurnError

GRID = TypeGrid(n_skill=6, max_failures=12)
N_LEVELS = 30


def _small_model(**kwargs) -> BayesianPopulationPredictor:
    options = dict(num_chains=2, num_warmup=150, num_samples=150, seed=1)
    options.update(n_skill=GRID.n_skill, max_failures=GRID.max_failures)
    options.update(kwargs)
    return BayesianPopulationPredictor(**options)


def _pilot_fit_stored_and_loaded(tmp_path, **option):
    """A quick fit with a pilot option on pass telemetry with little misfit (kappa_p 3000,
    30 x the default kappa_0), stored and loaded: ``(model, stored params, loaded, features,
    truth)``; the loaded model must predict exactly as the fitted one."""
    import json

    from sbi_churn.inference.model_store import load_model, save_model

    features, human, truth = simulate_dataset(
        N_LEVELS, 2, seed=5, grid=TypeGrid(4, 6), truth={"pass_precision": 3000.0}
    )
    settings = dict(num_chains=1, num_warmup=30, num_samples=20, n_skill=4, max_failures=6)
    model = _small_model(**settings, **option).fit(features, human)
    stored = save_model(model, tmp_path / "model")
    params = json.loads((stored / "model.json").read_text())["params"]
    loaded = load_model(stored)
    pd.testing.assert_frame_equal(loaded.predict(features), model.predict(features))
    return model, params, loaded, features, truth


def test_pilot_scale_precision_is_taken_from_the_data_and_stored_as_a_number(tmp_path):
    model, params, loaded, _, _ = _pilot_fit_stored_and_loaded(tmp_path, scale_precision="pilot")
    # The pilot's posterior median must move kappa_0 well above 100 (a short pilot starting at
    # the prior median falls short of 3000: about 280 here; it need only be nearer).
    assert model.scale_precision == "pilot"
    assert model.scale_precision_ > 150.0
    assert model.model_kwargs_["scale_precision"] == model.scale_precision_
    assert params["scale_precision"] == pytest.approx(model.scale_precision_)
    assert loaded.scale_precision_ == pytest.approx(model.scale_precision_)


def test_pilot_residual_centre_is_taken_from_the_data_and_stored_as_numbers(tmp_path):
    from sbi_churn.population.bayes_model import ResidualCentre

    model, params, loaded, _, truth = _pilot_fit_stored_and_loaded(
        tmp_path, residual_centre="pilot"
    )
    centre = model.residual_centre_
    assert isinstance(centre, ResidualCentre)
    assert model.scale_precision_ is None
    assert "difficulty_centred" in model.draws_ and "difficulty_scaled" not in model.draws_
    # The pilot's residuals follow the true ones (pinned by 3000-precision pass rates).
    true_resid = truth["difficulty_eps"] * truth["difficulty_sd"]
    assert np.corrcoef(centre.residual, true_resid)[0, 1] > 0.8
    assert params["residual_centre"]["residual"] == pytest.approx(list(centre.residual))
    assert params["scale_precision"] is None
    np.testing.assert_array_equal(loaded.residual_centre_.residual, centre.residual)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ("auto", "residual_centre must be None, 'pilot' or a mapping"),
        ({"residual": [0.0] * 3, "pass_precision": 100.0, "difficulty_sd": 1.0}, "3 residuals"),
        ({"residual": [0.0] * 6, "pass_precision": -1.0, "difficulty_sd": 1.0}, "pass_precision"),
        ({"residual": [np.nan] * 6, "pass_precision": 1.0, "difficulty_sd": 1.0}, "finite"),
    ],
)
def test_bad_residual_centre_is_refused_naming_what_is_wrong(bad, message):
    features, human, _ = simulate_dataset(6, 2, seed=0, grid=GRID)
    with pytest.raises(SbiChurnError, match=message):
        _small_model(residual_centre=bad).fit(features, human)


def test_residual_centre_and_scale_precision_together_are_refused():
    features, human, _ = simulate_dataset(6, 2, seed=0, grid=GRID)
    with pytest.raises(SbiChurnError, match="give one of them"):
        _small_model(residual_centre="pilot", scale_precision=200.0).fit(features, human)


@pytest.mark.parametrize("bad", [0.0, -5.0, float("nan"), "auto"])
def test_bad_scale_precision_is_refused_naming_the_value(bad):
    features, human, _ = simulate_dataset(6, 2, seed=0, grid=GRID)
    with pytest.raises(SbiChurnError, match="scale_precision must be a positive number"):
        _small_model(scale_precision=bad).fit(features, human)
