"""The paper's baseline predictor: linear regression from AI features to human rates.

Roohi et al. (2020), Section "Pass and Churn Rate Prediction": two ordinary least-squares
regressions on the standardised features of a level,

    pass_rate_l  = a_p + sum_j w_pj * (x_lj - mean_j) / sd_j
    churn_rate_l = a_c + sum_j w_cj * (x_lj - mean_j) / sd_j,

fitted on the levels with telemetry (mean and sd over those levels too). scikit-learn does the
work (``StandardScaler`` then ``LinearRegression``, or ``Ridge`` when ``alpha > 0``).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.linear_model import LinearRegression, Ridge
from sklearn.pipeline import Pipeline, make_pipeline
from sklearn.preprocessing import StandardScaler

from .base import RatePredictor

__all__ = ["BaselinePredictor"]


class BaselinePredictor(RatePredictor):
    """Linear regression on standardised features, one for pass rate and one for churn rate.

    Parameters
    ----------
    alpha:
        Ridge penalty on the standardised weights; 0 (the default, the paper's) is plain least
        squares.
    clip:
        Clip predictions to [0, 1] (rates). A linear model can leave the unit interval on
        levels unlike the training ones; clipping never increases a squared error.

    Attributes
    ----------
    pass_model_, churn_model_:
        The fitted scikit-learn pipelines.
    """

    def __init__(self, alpha: float = 0.0, clip: bool = True) -> None:
        self.alpha = alpha
        self.clip = clip

    def _make_model(self) -> Pipeline:
        regression = LinearRegression() if self.alpha == 0 else Ridge(alpha=self.alpha)
        return make_pipeline(StandardScaler(), regression)

    def _fit(self, features: pd.DataFrame, human: pd.DataFrame) -> None:
        x = features.loc[human.index].to_numpy(dtype=float)
        self.pass_model_ = self._make_model().fit(x, human["pass_rate"].to_numpy())
        self.churn_model_ = self._make_model().fit(x, human["churn_rate"].to_numpy())

    def predict_pass_rate(self, features: pd.DataFrame, clip: bool | None = None) -> np.ndarray:
        """Raw pass-rate predictions ``(n_levels,)`` for validated features indexed by level."""
        values = self.pass_model_.predict(features.to_numpy(dtype=float))
        return np.clip(values, 0, 1) if (self.clip if clip is None else clip) else values

    def _predict(self, features: pd.DataFrame) -> pd.DataFrame:
        x = features.to_numpy(dtype=float)
        pass_rate = self.pass_model_.predict(x)
        churn_rate = self.churn_model_.predict(x)
        if self.clip:
            pass_rate, churn_rate = np.clip(pass_rate, 0, 1), np.clip(churn_rate, 0, 1)
        return pd.DataFrame(
            {"pass_rate": pass_rate, "churn_rate": churn_rate},
            index=pd.Index(features.index, name="level"),
        )
