"""The studio's job: fit on released levels, forecast the new ones, check against what happened.

:func:`forecast_new_levels` fits every predictor the same way on the Human rows of the levels
``<= last_fit_level`` (features for the whole sequence, so who reaches a level is modelled from
every level before it): the Bayesian population model and, beside it, the paper's baseline and
extended predictors. Each predicts every level (with its ``interval`` band where it has one) and
is scored on the levels after the cut against their held-back telemetry by
:func:`~sbi_churn.studies.scoring.score_predictions`, the scorer cross-validation uses, so the
figures sit side by side:

* ``pass_mse``, ``churn_mse``: mean squared error of the point prediction (posterior mean);
* ``pass_cov90``, ``churn_cov90`` (for ``interval=0.9``): share of held-back levels whose rate
  lies inside the central ``interval`` interval, for a predictor with intervals; with
  predictive draws (the Bayesian model) also ``*_cov50`` and the CRPS ``*_crps``;
* ``levels``: the held-back levels scored; ``fit_s``: wall-clock seconds of the predictor's fit
  and prediction.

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
from .scoring import RATES, score_predictions

__all__ = ["ForecastResult", "forecast_new_levels"]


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
        One row per predictor (``bayesian`` first, then ``compare``'s names), on the held-back
        levels: ``levels``, the scores of
        :func:`~sbi_churn.studies.scoring.score_predictions` (NaN where a predictor has no
        such score) and ``fit_s``.
    bayesian:
        The fitted :class:`~sbi_churn.predictors.bayesian.BayesianPopulationPredictor`.
    others:
        The fitted comparison predictors, by name.
    point_predictions:
        Each comparison predictor's ``predict`` table of every level, by name.
    """

    predictions: pd.DataFrame
    scores: pd.DataFrame
    bayesian: Any
    others: dict[str, Any] = field(default_factory=dict)
    point_predictions: dict[str, pd.DataFrame] = field(default_factory=dict)
    last_fit_level: int = 134
    interval: float = 0.9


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
    if "bayesian" in compare:
        raise SbiChurnError(
            "compare names a predictor 'bayesian', the name of the Bayesian model's own row; "
            "give it another name"
        )
    predictors = {"bayesian": bayesian, **compare}
    scores, tables = [], {}
    for name, predictor in predictors.items():
        start = time.perf_counter()
        predictor.fit(features, fit_human)
        tables[name] = predictor.predict(features, interval=interval)
        draws = predictor.predict_draws(features) if predictor.supports_draws else None
        row = score_predictions(tables[name], held_back, draws, interval=interval)
        seconds = time.perf_counter() - start
        scores.append({"predictor": name, "levels": len(held_back), **row, "fit_s": seconds})

    table = tables["bayesian"].copy()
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
        point_predictions={name: tables[name] for name in compare},
        last_fit_level=last_fit_level,
        interval=interval,
    )
