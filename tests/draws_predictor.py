"""A stand-in for the Bayesian predictor's public API, with predictive draws given up front.

The levels-to-review and HTML-report tests use it to check their arithmetic by hand, without a
fit.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


class DrawsPredictor:
    """The public API the review uses (``predict_draws``, ``removal_retention_changes``),
    from fixed draws."""

    def __init__(self, pass_draws: np.ndarray, churn_draws: np.ndarray) -> None:
        self.pass_draws, self.churn_draws = pass_draws, churn_draws

    def predict_draws(self, features):
        return {"pass_rate": self.pass_draws, "churn_rate": self.churn_draws}

    def removal_retention_changes(self, features, levels, interval=0.9):
        full = np.prod(1 - self.churn_draws, axis=1)
        tail = (1 - interval) / 2
        out = {}
        for removed in levels:
            keep = [i for i, level in enumerate(features["level"]) if level != removed]
            change = np.prod(1 - self.churn_draws[:, keep], axis=1) - full
            lo, hi = np.quantile(change, [tail, 1 - tail])
            out[removed] = (change.mean(), lo, hi)
        return out


def small_world(seed: int = 0, n_draws: int = 4000):
    """Six levels: level 4 is hard (pass 0.2), level 5 loses many players (churn 0.08)."""
    rng = np.random.default_rng(seed)
    churn_mean = np.array([0.01, 0.01, 0.01, 0.01, 0.08, 0.01])
    pass_mean = np.array([0.9, 0.9, 0.9, 0.2, 0.9, 0.9])
    shape = (n_draws, len(churn_mean))
    churn = rng.beta(churn_mean * 400, (1 - churn_mean) * 400, size=shape)
    passed = rng.beta(pass_mean * 60, (1 - pass_mean) * 60, size=shape)
    features = pd.DataFrame({"level": np.arange(1, 7), "x": np.zeros(6)})
    return DrawsPredictor(passed, churn), features
