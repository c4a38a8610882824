"""The paper's baseline predictor: linear regression from AI features to human rates.

Roohi et al. (2020), Section "Pass and Churn Rate Prediction": two ordinary least-squares
regressions on the standardised features of a level,

    pass_rate_l  = a_p + sum_j w_pj * (x_lj - mean_j) / sd_j
    churn_rate_l = a_c + sum_j w_cj * (x_lj - mean_j) / sd_j,

fitted on the levels with telemetry (mean and sd over those levels too: the shared
:class:`~sbi_churn.predictors.design.ReleasedDesign`, which also leaves out features that barely
vary on those levels). scikit-learn's ``LinearRegression`` (or ``Ridge`` when ``alpha > 0``)
does the regression.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from sklearn.linear_model import LinearRegression, Ridge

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
        The fitted scikit-learn regressions on ``design_.transform`` of the features.
    """

    def __init__(self, alpha: float = 0.0, clip: bool = True) -> None:
        self.alpha = alpha
        self.clip = clip

    def _make_model(self) -> LinearRegression | Ridge:
        return LinearRegression() if self.alpha == 0 else Ridge(alpha=self.alpha)

    def _fit(self, features: pd.DataFrame, human: pd.DataFrame) -> None:
        x = self.design_.transform(features.loc[human.index].to_numpy(dtype=float))
        self.pass_model_ = self._make_model().fit(x, human["pass_rate"].to_numpy())
        self.churn_model_ = self._make_model().fit(x, human["churn_rate"].to_numpy())

    def predict_pass_rate(self, features: pd.DataFrame, clip: bool | None = None) -> np.ndarray:
        """Raw pass-rate predictions ``(n_levels,)`` for validated features indexed by level."""
        values = self.pass_model_.predict(self.design_.transform(features.to_numpy(dtype=float)))
        return np.clip(values, 0, 1) if (self.clip if clip is None else clip) else values

    def _predict(self, features: pd.DataFrame, interval: float) -> pd.DataFrame:
        # Point predictions: no band, so ``interval`` has nothing to set.
        x = self.design_.transform(features.to_numpy(dtype=float))
        pass_rate = self.pass_model_.predict(x)
        churn_rate = self.churn_model_.predict(x)
        if self.clip:
            pass_rate, churn_rate = np.clip(pass_rate, 0, 1), np.clip(churn_rate, 0, 1)
        return pd.DataFrame(
            {"pass_rate": pass_rate, "churn_rate": churn_rate},
            index=pd.Index(features.index, name="level"),
        )
