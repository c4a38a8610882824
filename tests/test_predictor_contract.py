"""The one predictor contract, checked alike on the baseline, extended and Bayesian predictors.

scikit-learn's estimator contract (``clone``, ``get_params``/``set_params``, ``fit`` returning
``self``, ``NotFittedError`` before ``fit``) and this package's prediction table: indexed by
``level``, ``pass_rate`` and ``churn_rate`` first, the band columns where a predictor has
intervals, ``extrapolated`` last; ``predict_draws`` where the class declares ``supports_draws``.
Each predictor runs with tiny settings, fitted once per module.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.base import clone

from sbi_churn.population.bayes_model import simulate_dataset
from sbi_churn.population.typegrid import TypeGrid
from sbi_churn.predictors.base import PREDICTION_COLUMNS, RatePredictor
from sbi_churn.predictors.baseline import BaselinePredictor
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor
from sbi_churn.predictors.extended import ExtendedPredictor
from sbi_churn.tables.errors import NotFittedError

N_LEVELS, NO_TELEMETRY = 12, (4, 12)
BAND = ["pass_rate_lo", "pass_rate_hi", "churn_rate_lo", "churn_rate_hi"]

MAKERS = {
    "baseline": lambda: BaselinePredictor(alpha=0.1),
    "extended": lambda: ExtendedPredictor(
        n_seeds=1, n_players_fit=200, n_players_predict=500, max_evaluations=8, n_jobs=1
    ),
    "bayesian": lambda: BayesianPopulationPredictor(
        num_chains=1, num_warmup=20, num_samples=20, n_skill=4, max_failures=6, seed=3
    ),
}


@pytest.fixture(scope="module")
def data():
    features, human, _ = simulate_dataset(N_LEVELS, 2, seed=3, grid=TypeGrid(4, 6))
    return features, human[~human["level"].isin(NO_TELEMETRY)]


@pytest.fixture(scope="module")
def fits(data):
    """``name -> (predictor, what its fit returned)``, each fitted once, when first asked."""
    features, human = data
    cache: dict[str, tuple[RatePredictor, object]] = {}

    def get(name: str) -> tuple[RatePredictor, object]:
        if name not in cache:
            predictor = MAKERS[name]()
            cache[name] = (predictor, predictor.fit(features, human))
        return cache[name]

    return get


@pytest.fixture
def fitted(fits):
    return lambda name: fits(name)[0]


@pytest.fixture(params=sorted(MAKERS))
def name(request) -> str:
    return request.param


def test_fit_returns_the_predictor_itself(name, fits):
    predictor, returned = fits(name)
    assert returned is predictor
    assert hasattr(predictor, "feature_names_in_") and hasattr(predictor, "design_")


def test_clone_of_a_fitted_predictor_is_unfitted_with_equal_parameters(name, data, fitted):
    predictor = fitted(name)
    copy = clone(predictor)
    assert type(copy) is type(predictor) and copy is not predictor
    assert copy.get_params() == predictor.get_params()
    assert not hasattr(copy, "feature_names_in_")
    with pytest.raises(NotFittedError):
        copy.predict(data[0])


def test_predict_before_fit_raises_not_fitted(name, data):
    with pytest.raises(NotFittedError, match=rf"call {type(MAKERS[name]()).__name__}\.fit"):
        MAKERS[name]().predict(data[0])


def test_predict_gives_the_shared_table_for_every_level(name, data, fitted):
    predictor = fitted(name)
    table = predictor.predict(data[0])
    assert table.index.name == "level"
    assert table.index.tolist() == list(range(1, N_LEVELS + 1))
    shared = [c for c in table.columns if c in PREDICTION_COLUMNS]
    assert shared == [c for c in PREDICTION_COLUMNS if c in shared]  # in the contract's order
    assert list(table.columns[: len(shared)]) == shared  # and before the predictor's own
    assert shared[:2] == ["pass_rate", "churn_rate"]
    assert shared[2:] in ([], BAND)  # the whole band or none of it
    assert table.columns[-1] == "extrapolated"
    for rate in ("pass_rate", "churn_rate"):
        assert table[rate].between(0, 1).all()
    if shared[2:]:
        assert (table["pass_rate_lo"] <= table["pass_rate_hi"]).all()
        assert (table["churn_rate_lo"] <= table["churn_rate_hi"]).all()


def test_every_predictor_takes_the_interval_keyword(name, data, fitted):
    predictor = fitted(name)
    wide, narrow = (predictor.predict(data[0], interval=p) for p in (0.9, 0.5))
    pd.testing.assert_frame_equal(wide[["pass_rate"]], narrow[["pass_rate"]])
    if "pass_rate_lo" in wide:
        width = {k: t["pass_rate_hi"] - t["pass_rate_lo"] for k, t in (("w", wide), ("n", narrow))}
        assert (width["n"] <= width["w"]).all()


def test_predict_draws_gives_draws_by_level_where_the_class_declares_them(name, data, fitted):
    predictor = fitted(name)
    if not predictor.supports_draws:
        with pytest.raises(NotImplementedError, match="no draws"):
            predictor.predict_draws(data[0])
        return
    draws = predictor.predict_draws(data[0])
    table = predictor.predict(data[0])
    assert set(draws) == {"pass_rate", "churn_rate"}
    for rate, values in draws.items():
        assert values.ndim == 2 and values.shape[1] == N_LEVELS
        np.testing.assert_allclose(values.mean(axis=0), table[rate])  # what predict summarises


def test_get_params_and_set_params_round_trip(name):
    params = MAKERS[name]().get_params()
    fresh = type(MAKERS[name]())()
    assert fresh.set_params(**params) is fresh
    assert fresh.get_params() == params
    assert repr(fresh).startswith(f"{type(fresh).__name__}(")
    with pytest.raises(ValueError, match="Invalid parameter"):
        fresh.set_params(no_such_parameter=1)


def test_a_stored_bayesian_fit_loads_to_the_same_predictions(data, fitted, tmp_path):
    from sbi_churn.inference.model_store import load_model, save_model

    predictor = fitted("bayesian")
    loaded = load_model(save_model(predictor, tmp_path / "model"))
    assert loaded.get_params() == predictor.get_params()
    pd.testing.assert_frame_equal(loaded.predict(data[0]), predictor.predict(data[0]))
    for rate, values in predictor.predict_draws(data[0]).items():
        np.testing.assert_array_equal(loaded.predict_draws(data[0])[rate], values)
