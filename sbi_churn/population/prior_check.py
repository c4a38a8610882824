"""Prior predictive check of the population model: the rates it expects before any telemetry.

Draws ``theta ~ p(theta)`` and the observed rates ``y ~ p(y | theta)`` of every level of a
sequence with NumPyro's :class:`~numpyro.infer.Predictive` on
:func:`~sbi_churn.population.bayes_model.population_model` itself (no second copy of the
model), and compares them with the range a casual puzzle game's telemetry lies in
(:data:`PLAUSIBLE`): pass rates 5-99 %, churn 0-30 % a level. A prior that puts much of its
mass outside asks the data to undo it, and on a level the data say little about (a new one)
the prior is what the forecast shows. Two shares are reported per rate: of all (draw, level)
pairs, and of the draws whose *every* level is in range (a plausible game as a whole).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ..tables.errors import SbiChurnError
from .typegrid import DEFAULT_GRID, TypeGrid

__all__ = ["PLAUSIBLE", "PriorPredictiveCheck", "prior_predictive_check"]

#: Where each observed rate of one level of a released casual puzzle game lies: pass rates
#: from 5 % (a wall few get over) to 99 %, churn up to 30 % (the worst spikes seen).
PLAUSIBLE: dict[str, tuple[float, float]] = {"pass_rate": (0.05, 0.99), "churn_rate": (0.0, 0.30)}
QUANTILES = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)


@dataclass(frozen=True)
class PriorPredictiveCheck:
    """Prior predictive draws of the observed rates, ``(n_draws, n_levels)`` each, and the
    plausible ``ranges`` they are checked against."""

    pass_rate: np.ndarray
    churn_rate: np.ndarray
    ranges: dict[str, tuple[float, float]]

    def _inside(self, rate: str) -> np.ndarray:
        lo, hi = self.ranges[rate]
        values = getattr(self, rate)
        return (values >= lo) & (values <= hi)

    def not_finite(self) -> int:
        """Prior draws with a rate that is not a number at some level: the mean field failed
        numerically at extreme parameters (such a draw counts as outside the ranges)."""
        bad = ~(np.isfinite(self.pass_rate) & np.isfinite(self.churn_rate))
        return int(bad.any(axis=1).sum())

    def share_within(self) -> dict[str, float]:
        """Per rate, the share of (draw, level) pairs inside its plausible range."""
        return {rate: float(self._inside(rate).mean()) for rate in self.ranges}

    def share_of_games_within(self) -> dict[str, float]:
        """Per rate, the share of prior draws whose every level is inside the range."""
        return {rate: float(self._inside(rate).all(axis=1).mean()) for rate in self.ranges}

    def quantiles(self) -> pd.DataFrame:
        """Quantiles (:data:`QUANTILES`) of each rate over all (draw, level) pairs, and of
        each draw's largest churn and smallest pass rate over the levels (rates that are not
        a number left out)."""
        rows = {
            "pass_rate": self.pass_rate.ravel(),
            "churn_rate": self.churn_rate.ravel(),
            "lowest pass_rate of a game": np.nanmin(self.pass_rate, axis=1),
            "highest churn_rate of a game": np.nanmax(self.churn_rate, axis=1),
        }
        return pd.DataFrame(
            {name: np.nanquantile(v, QUANTILES) for name, v in rows.items()},
            index=pd.Index([f"q{round(q * 100):02d}" for q in QUANTILES], name="quantile"),
        ).T

    def to_text(self) -> str:
        """The shares and quantiles as a few lines of plain text."""
        within, games = self.share_within(), self.share_of_games_within()
        n_draws, n_levels = self.pass_rate.shape
        lines = [
            f"prior predictive: {n_draws} draws x {n_levels} levels; {self.not_finite()} "
            "draw(s) with a rate that is not a number"
        ]
        for rate, (lo, hi) in self.ranges.items():
            lines.append(
                f"{rate} in [{lo:g}, {hi:g}]: {within[rate]:.1%} of (draw, level) pairs, "
                f"{games[rate]:.1%} of draws at every level"
            )
        lines.append(self.quantiles().to_string(float_format=lambda v: f"{v:.4f}"))
        return "\n".join(lines)


def prior_predictive_check(
    covariates: np.ndarray,
    *,
    draws: int = 200,
    grid: TypeGrid = DEFAULT_GRID,
    seed: int = 0,
    ranges: dict[str, tuple[float, float]] = PLAUSIBLE,
    fixed: dict[str, object] | None = None,
) -> PriorPredictiveCheck:
    """Prior predictive rates of a sequence with standardised ``covariates`` ``(L, F)``.

    ``draws`` joint prior draws of the parameters and of every level's observed pass and
    churn rate (no player counts: the mean field's pass rate, a Beta churn rate), with the
    model's own code; the same ``seed`` gives the same draws.
    :meth:`BayesianPopulationPredictor.prior_predictive
    <sbi_churn.predictors.bayesian.BayesianPopulationPredictor.prior_predictive>` passes the
    covariates a fit would see. ``fixed`` holds parameters at given values (site name ->
    value, e.g. ``{"persistence_median": 44.0}``) and draws the rest from the prior: which
    prior drives an implausible draw.
    """
    import jax
    from numpyro import handlers
    from numpyro.infer import Predictive

    from .bayes_model import population_model

    covariates = np.asarray(covariates, dtype=float)
    if covariates.ndim != 2 or not np.isfinite(covariates).all():
        raise SbiChurnError(
            f"covariates must be a finite (levels, features) array; got shape {covariates.shape}"
        )
    if isinstance(draws, bool) or not isinstance(draws, int) or draws < 1:
        raise SbiChurnError(f"draws must be a whole number >= 1; got {draws!r}")
    model = handlers.condition(population_model, data=fixed) if fixed else population_model
    sample = Predictive(model, num_samples=draws)(
        jax.random.PRNGKey(seed), features=covariates, grid=grid
    )
    return PriorPredictiveCheck(
        pass_rate=np.asarray(sample["pass_rate_obs"], dtype=float),
        churn_rate=np.asarray(sample["churn_rate_obs"], dtype=float),
        ranges=dict(ranges),
    )
