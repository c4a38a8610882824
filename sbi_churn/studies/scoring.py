"""The one scorer of held-out predictions, shared by cross-validation and the future split.

:func:`score_predictions` takes what any predictor gives (the table of ``predict`` and, for a
predictor with ``supports_draws``, the draws of ``predict_draws``) and the human rates of the
held-out levels, and returns, for ``pass`` and ``churn``:

* ``pass_mse``, ``churn_mse``: mean squared error of the point prediction (``pass_rate``,
  ``churn_rate``) over the held-out levels;
* ``pass_cov90`` and the like: coverage of the central 90 % interval, the share of held-out
  levels whose human rate lies inside it. With draws, from the draws' quantiles at each of
  ``levels`` and at ``interval``; without, from the table's ``*_lo``/``*_hi`` band (the central
  ``interval`` one the predictor was asked for); none for a point predictor. With a binomial
  standard error, ``n`` held-out levels estimate a coverage of 0.9 to within about
  ``sqrt(0.9 * 0.1 / n)``;
* ``pass_crps``, ``churn_crps`` (with draws): the continuous ranked probability score of the
  draws, ``CRPS(F, y) = E|X - y| - E|X - X'| / 2`` with ``X, X' ~ F`` independent
  (:func:`crps_from_draws`); lower is better, and for a point forecast it is the absolute error.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

__all__ = ["RATES", "coverage_name", "crps_from_draws", "score_predictions"]

RATES = ("pass_rate", "churn_rate")
_SHORT = {"pass_rate": "pass", "churn_rate": "churn"}


def coverage_name(probability: float) -> str:
    """The score name's suffix for the central ``probability`` interval: 0.9 -> ``cov90``."""
    return f"cov{round(probability * 100)}"


def crps_from_draws(draws: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """CRPS of each column's draws ``(n_draws, n_levels)`` against ``observed`` ``(n_levels,)``.

    ``mean_i |x_i - y| - (1 / n^2) sum_i (2 i - n - 1) x_(i)`` with ``x_(i)`` sorted, which is
    the energy form ``E|X - y| - E|X - X'| / 2`` of the empirical distribution of the draws.
    Lower is better; for a point forecast it reduces to the absolute error.
    """
    draws = np.asarray(draws, dtype=float)
    n = draws.shape[0]
    first = np.abs(draws - observed[None, :]).mean(axis=0)
    weights = (2 * np.arange(1, n + 1) - n - 1)[:, None]
    spread = (weights * np.sort(draws, axis=0)).sum(axis=0) / n**2
    return first - spread


def _inside(y: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    return float(np.mean((y >= lo) & (y <= hi)))


def score_predictions(
    table: pd.DataFrame,
    truth: pd.DataFrame,
    draws: Mapping[str, np.ndarray] | None = None,
    *,
    interval: float = 0.9,
    levels: Sequence[float] = (0.5, 0.9),
) -> dict[str, float]:
    """Scores of one predictor's predictions on the held-out levels (module docstring).

    Parameters
    ----------
    table:
        ``predict``'s table, indexed by level; it may hold more levels than ``truth``.
    truth:
        Human rates (``pass_rate``, ``churn_rate``) of the held-out levels, indexed by level.
    draws:
        ``predict_draws``'s ``rate -> (n_draws, n_levels)``, columns in the rows' order of
        ``table``; ``None`` for a predictor without draws.
    interval:
        Probability of the band in the table's ``*_lo``/``*_hi`` columns.
    levels:
        Further central-interval probabilities whose coverage the draws are scored at.
    """
    at = table.index.get_indexer(truth.index)
    scores = {
        f"{_SHORT[rate]}_mse": float(np.mean((table[rate].to_numpy()[at] - truth[rate]) ** 2))
        for rate in RATES
    }
    for rate in RATES:
        y = truth[rate].to_numpy()
        short = _SHORT[rate]
        if draws is not None:
            d = np.asarray(draws[rate])[:, at]
            for prob in sorted({*levels, interval}):
                lo, hi = np.quantile(d, [(1 - prob) / 2, (1 + prob) / 2], axis=0)
                scores[f"{short}_{coverage_name(prob)}"] = _inside(y, lo, hi)
            scores[f"{short}_crps"] = float(crps_from_draws(d, y).mean())
        elif f"{rate}_lo" in table:
            lo, hi = (table[f"{rate}_{end}"].to_numpy()[at] for end in ("lo", "hi"))
            scores[f"{short}_{coverage_name(interval)}"] = _inside(y, lo, hi)
    return scores
