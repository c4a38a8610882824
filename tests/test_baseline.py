"""The baseline predictor: least squares on standardised features, for pass and churn."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sbi_churn import NotFittedError, TableError
from sbi_churn.predictors.baseline import BaselinePredictor


def linear_truth(n_levels: int = 60, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n_levels, 3)) * [1.0, 5.0, 0.1] + [0.0, 10.0, 1.0]
    pass_rate = 0.6 + x @ [0.05, -0.01, 0.8] - 0.8 + noise * rng.normal(size=n_levels)
    churn_rate = (
        0.04 + x @ [0.002, 0.0005, -0.01] - 0.005 + 0.02 * noise * rng.normal(size=n_levels)
    )
    features = pd.DataFrame(x, columns=["pass_mean", "moves_left_ratio_mean", "goals"])
    features.insert(0, "level", np.arange(1, n_levels + 1))
    human = pd.DataFrame(
        {"level": features["level"], "pass_rate": pass_rate, "churn_rate": churn_rate}
    )
    return features, human


def test_baseline_recovers_a_noiseless_linear_truth_on_unseen_levels():
    features, human = linear_truth()
    assert human[["pass_rate", "churn_rate"]].stack().between(0, 1).all()
    model = BaselinePredictor().fit(features, human.iloc[:40])
    predicted = model.predict(features)
    np.testing.assert_allclose(predicted["pass_rate"], human["pass_rate"], atol=1e-10)
    np.testing.assert_allclose(predicted["churn_rate"], human["churn_rate"], atol=1e-10)
    assert predicted.index.name == "level"


def test_baseline_coefficients_are_those_of_standardised_features():
    features, human = linear_truth()
    model = BaselinePredictor().fit(features, human)
    scale = model.design_.scale_
    np.testing.assert_allclose(model.pass_model_.coef_ / scale, [0.05, -0.01, 0.8], atol=1e-10)


def test_baseline_clips_rates_to_the_unit_interval_unless_told_not_to():
    features, human = linear_truth()
    far = features.copy()
    far["goals"] = 5.0  # pass rate 0.8 * 4 higher than any training level
    assert BaselinePredictor().fit(features, human).predict(far)["pass_rate"].max() == 1.0
    raw = BaselinePredictor(clip=False).fit(features, human).predict(far)
    assert raw["pass_rate"].max() > 1.0


def test_baseline_mse_with_noise_is_near_the_noise_variance():
    features, human = linear_truth(n_levels=2000, noise=0.05, seed=1)
    model = BaselinePredictor().fit(features, human.iloc[:1000])
    residual = model.predict(features)["pass_rate"].to_numpy()[1000:] - human["pass_rate"][1000:]
    # MSE of 1000 held-out levels: 0.05^2 with relative sd sqrt(2/1000) ~ 4.5 %; allow 5 sd.
    assert np.mean(residual**2) == pytest.approx(0.05**2, rel=5 * np.sqrt(2 / 1000) + 0.01)


def test_predict_before_fit_and_missing_columns_are_clear_errors():
    features, human = linear_truth()
    with pytest.raises(NotFittedError, match=r"call BaselinePredictor\.fit"):
        BaselinePredictor().predict(features)
    model = BaselinePredictor().fit(features, human)
    with pytest.raises(TableError, match="missing feature column 'goals'"):
        model.predict(features.drop(columns="goals"))


def test_human_levels_outside_the_feature_sequence_are_a_clear_error():
    features, human = linear_truth(n_levels=10)
    bad = pd.concat(
        [human, pd.DataFrame({"level": [12], "pass_rate": [0.5], "churn_rate": [0.01]})]
    )
    with pytest.raises(TableError, match="level 12 has telemetry but no features"):
        BaselinePredictor().fit(features, bad)
