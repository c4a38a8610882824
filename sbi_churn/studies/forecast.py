"""The studio's job: fit on released levels, forecast the new ones, check against what happened.

:func:`forecast_new_levels` fits the Bayesian population model on the Human rows of the levels
``<= last_fit_level`` (features for the whole sequence, so who reaches a level is modelled
from every level before it), predicts every level with credible intervals, and scores the
levels after the cut against their held-back telemetry. The paper's baseline and extended
predictors are fitted on the same split and scored the same way, so the figures sit side by
side:

* ``pass_mse``, ``churn_mse``: mean squared error of the point prediction (posterior mean);
* ``pass_coverage``, ``churn_coverage``: share of held-back levels whose rate lies inside the
  central ``interval`` credible interval (Bayesian model only);
* ``fit_s``: wall-clock seconds of the predictor's fit and prediction.

With a binomial standard error, ``n`` held-back levels estimate a coverage of 0.9 to within
about ``sqrt(0.9 * 0.1 / n)`` (0.05 for 34 levels).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from ..predictors.base import check_fit_inputs
from ..tables.errors import SbiChurnError

__all__ = ["ForecastResult", "forecast_new_levels"]

RATES = ("pass_rate", "churn_rate")


@dataclass
class ForecastResult:
    """What :func:`forecast_new_levels` found.

    Attributes
    ----------
    predictions:
        One row per level: the Bayesian model's ``pass_rate``/``churn_rate`` with ``_lo``/``_hi``,
        the held-back or fitted truth (``*_human``, NaN without telemetry) and ``role``
        (``"fit"``, ``"held back"``, ``"no telemetry"``).
    scores:
        One row per predictor, on the held-back levels.
    bayesian:
        The fitted :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor`.
    others:
        The fitted comparison predictors, by name.
    """

    predictions: pd.DataFrame
    scores: pd.DataFrame
    bayesian: Any
    others: dict[str, Any] = field(default_factory=dict)
    last_fit_level: int = 134
    interval: float = 0.9


def _score(name: str, predicted: pd.DataFrame, truth: pd.DataFrame, interval: float) -> dict:
    row: dict[str, Any] = {"predictor": name, "levels": len(truth)}
    for rate in RATES:
        short = rate.split("_")[0]
        error = predicted.loc[truth.index, rate] - truth[rate]
        row[f"{short}_mse"] = float(np.mean(error**2))
        if f"{rate}_lo" in predicted:
            lo = predicted.loc[truth.index, f"{rate}_lo"]
            hi = predicted.loc[truth.index, f"{rate}_hi"]
            row[f"{short}_coverage"] = float(np.mean((truth[rate] >= lo) & (truth[rate] <= hi)))
        else:
            row[f"{short}_coverage"] = np.nan
    return row


def forecast_new_levels(
    features: pd.DataFrame,
    human: pd.DataFrame,
    *,
    last_fit_level: int = 134,
    interval: float = 0.9,
    bayesian: Any = None,
    compare: dict[str, Any] | None = None,
) -> ForecastResult:
    """Fit on levels ``<= last_fit_level``, predict all, score the later ones.

    Parameters
    ----------
    features:
        Features table of the whole sequence (levels ``1..L``).
    human:
        Human table; rows after ``last_fit_level`` are held back from every fit.
    interval:
        Central credible-interval probability.
    bayesian:
        An unfitted Bayesian predictor (default: ``BayesianPopulationPredictor()``).
    compare:
        ``name -> unfitted predictor`` to fit on the same split (default: the paper's
        baseline and extended predictors). ``{}`` compares nothing.
    """
    from ..predictors.baseline import BaselinePredictor
    from ..predictors.bayesian import BayesianPopulationPredictor
    from ..predictors.extended import ExtendedPredictor

    if not 0 < interval < 1:
        raise SbiChurnError(f"interval must be in (0, 1); got {interval}.")
    _, human_by_level = check_fit_inputs(features, human)
    fit_rows = human_by_level[human_by_level.index <= last_fit_level]
    held_back = human_by_level[human_by_level.index > last_fit_level]
    if fit_rows.empty or held_back.empty:
        raise SbiChurnError(
            f"splitting at level {last_fit_level} leaves {len(fit_rows)} levels to fit and "
            f"{len(held_back)} to check; choose a cut inside the telemetry levels "
            f"{int(human_by_level.index.min())}..{int(human_by_level.index.max())}."
        )
    fit_human = fit_rows.reset_index()
    bayesian = BayesianPopulationPredictor() if bayesian is None else bayesian
    if compare is None:
        compare = {"baseline": BaselinePredictor(), "extended": ExtendedPredictor()}

    start = time.perf_counter()
    bayesian.fit(features, fit_human)
    predicted = bayesian.predict(features, interval=interval)
    scores = [_score("bayesian", predicted, held_back, interval)]
    scores[-1]["fit_s"] = time.perf_counter() - start
    for name, predictor in compare.items():
        start = time.perf_counter()
        predictor.fit(features, fit_human)
        scores.append(_score(name, predictor.predict(features), held_back, interval))
        scores[-1]["fit_s"] = time.perf_counter() - start

    table = predicted.copy()
    for rate in RATES:
        table[f"{rate}_human"] = human_by_level[rate].reindex(table.index)
    table["role"] = np.where(
        table.index.isin(held_back.index),
        "held back",
        np.where(table.index.isin(fit_rows.index), "fit", "no telemetry"),
    )
    return ForecastResult(
        predictions=table,
        scores=pd.DataFrame(scores).set_index("predictor"),
        bayesian=bayesian,
        others=dict(compare),
        last_fit_level=last_fit_level,
        interval=interval,
    )
