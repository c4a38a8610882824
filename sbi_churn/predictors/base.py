"""The one estimator interface every pass/churn predictor shares.

A level sequence is the unit of prediction: a population model's churn at level ``l`` depends
on every level before it (who is still playing), so

* ``fit(features, human)`` takes features for the *whole* sequence (levels ``1..L``, with or
  without telemetry) and the Human table for the levels that have telemetry;
* ``predict(features)`` takes features for a whole sequence (the same one, or one with levels
  inserted, removed, reordered or appended) and returns one row per level of it.

Predictors follow scikit-learn's contract (subclasses of :class:`sklearn.base.BaseEstimator`, so
``get_params``, ``set_params`` and ``sklearn.base.clone`` work): ``__init__`` only stores
parameters, ``fit`` returns ``self``, learned state ends in ``_``, inputs are validated once here
at the boundary, and ``predict`` before ``fit`` raises
:class:`~sbi_churn.tables.errors.NotFittedError`. Every ``predict`` returns the same table shape
(:class:`RatePredictor`); a predictor that has predictive draws declares it
(:attr:`RatePredictor.supports_draws`) and gives them from ``predict_draws``.

Every predictor sees the same design matrix: ``fit`` fits a
:class:`~sbi_churn.predictors.design.ReleasedDesign` on the released levels (``design_``: which
features are kept, their standardisation), and ``predict`` adds an ``extrapolated`` column that
names, per level, the kept features outside the released levels' range.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pandas as pd
from sklearn.base import BaseEstimator

from ..tables import validate_features, validate_human
from ..tables.errors import NotFittedError, SbiChurnError, TableError
from .design import ReleasedDesign

__all__ = [
    "PREDICTION_COLUMNS",
    "RatePredictor",
    "beta_scorable_telemetry",
    "check_fit_inputs",
    "check_predict_inputs",
]

#: The columns of ``predict`` every predictor shares, in order (the band ones where it has
#: intervals); predictor-specific columns follow them, ``extrapolated`` comes last.
PREDICTION_COLUMNS = (
    "pass_rate",
    "churn_rate",
    "pass_rate_lo",
    "pass_rate_hi",
    "churn_rate_lo",
    "churn_rate_hi",
)


def check_fit_inputs(
    features: pd.DataFrame, human: pd.DataFrame
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Validate and align the inputs of ``fit``.

    Returns ``(features, human)`` indexed by level and sorted. Features must cover the
    sequence ``1..L`` without gaps; every Human level must have features.
    """
    features = check_predict_inputs(features)
    human = validate_human(human).set_index("level").sort_index()
    unknown = human.index.difference(features.index)
    if len(unknown):
        raise TableError(
            f"level {int(unknown[0])} has telemetry but no features "
            f"({len(unknown)} such level{'s' if len(unknown) > 1 else ''})",
            source="human",
            level=int(unknown[0]),
            column="level",
            expected=f"Human levels within the feature sequence 1..{features.index.max()}",
        )
    return features, human


def check_predict_inputs(features: pd.DataFrame) -> pd.DataFrame:
    """Validate a Features table for a level sequence; return it indexed by level, sorted."""
    if isinstance(features, pd.DataFrame) and "level" not in features.columns:
        if features.index.name == "level":
            features = features.reset_index()
    table = validate_features(features, source="features").set_index("level").sort_index()
    expected = np.arange(1, len(table) + 1)
    if not np.array_equal(table.index.to_numpy(), expected):
        missing = np.setdiff1d(expected, table.index.to_numpy())
        first = int(missing[0]) if missing.size else int(table.index.max())
        raise TableError(
            f"the feature sequence has a gap: level {first} is missing",
            source="features",
            level=first,
            column="level",
            expected="features for every level 1..L of the sequence",
        )
    return table


class RatePredictor(BaseEstimator):
    """Base class: predicts per-level ``pass_rate`` and ``churn_rate`` from features.

    The contract every predictor keeps (scikit-learn's; :mod:`sklearn.base`'s ``clone``,
    ``get_params`` and ``set_params`` work on each, reading ``__init__``'s parameters):

    ``fit(features, human) -> self``
        learns from a sequence's features and the Human table of its released levels.
    ``predict(features, *, interval=0.9) -> DataFrame``
        one row per level of the sequence, indexed by ``level``; columns ``pass_rate``,
        ``churn_rate``, then, for a predictor with intervals, ``pass_rate_lo``,
        ``pass_rate_hi``, ``churn_rate_lo``, ``churn_rate_hi`` (the central ``interval``
        band); then any columns the predictor documents as its own; last ``extrapolated``.
        A predictor without intervals ignores ``interval`` and has no band columns.
    ``predict_draws(features) -> {"pass_rate": ..., "churn_rate": ...}``
        only where the class declares :attr:`supports_draws`: predictive draws
        ``(n_draws, n_levels)`` per rate, the draws ``predict`` summarises.

    Subclasses implement ``_fit(features, human)``, ``_predict(features, interval)`` and,
    with ``supports_draws = True``, ``_predict_draws(features)``; each receives validated
    tables indexed by level (every input column: covariates come from
    ``self.design_.transform``).
    """

    #: Whether :meth:`predict_draws` is available (the harness scores draws where it is).
    supports_draws: ClassVar[bool] = False

    def fit(self, features: pd.DataFrame, human: pd.DataFrame) -> RatePredictor:
        """Fit on a level sequence's features and the Human table of its released levels."""
        features, human = self._start_fit(features, human)
        self._fit(features, human)
        return self

    def predict(self, features: pd.DataFrame, *, interval: float = 0.9) -> pd.DataFrame:
        """Predict every level of a sequence; a DataFrame indexed by ``level`` (class docstring).

        ``interval`` is the probability of the central band in ``*_lo``/``*_hi``, in (0, 1).
        """
        features = self._predict_inputs(features)
        if not 0 < interval < 1:
            raise SbiChurnError(f"interval must be a probability in (0, 1), not {interval!r}")
        table = self._predict(features, interval=interval)
        first = [c for c in PREDICTION_COLUMNS if c in table.columns]
        table = table[first + [c for c in table.columns if c not in first]]
        table["extrapolated"] = self.design_.extrapolated(features.to_numpy(dtype=float))
        return table

    def predict_draws(self, features: pd.DataFrame) -> dict[str, np.ndarray]:
        """Predictive draws per rate, ``{"pass_rate", "churn_rate"} -> (n_draws, n_levels)``.

        Only for a class with ``supports_draws = True``; columns follow the levels of
        ``features`` in order, as the rows of :meth:`predict`.
        """
        if not self.supports_draws:
            raise NotImplementedError(
                f"{type(self).__name__} gives point predictions only, no draws "
                "(its supports_draws is False); use predict()"
            )
        return self._predict_draws(self._predict_inputs(features))

    def _start_fit(
        self, features: pd.DataFrame, human: pd.DataFrame
    ) -> tuple[pd.DataFrame, pd.DataFrame]:
        """The boundary of every fit: validate the inputs, record the features and fit the
        released-level design; returns ``(features, human)`` indexed by level."""
        features, human = check_fit_inputs(features, human)
        self.feature_names_in_ = np.asarray(features.columns, dtype=object)
        self.design_ = ReleasedDesign().fit(features, human.index)
        return features, human

    def _predict_inputs(self, features: pd.DataFrame) -> pd.DataFrame:
        """Validated features of a fitted predictor, in the columns it was fitted with."""
        self._check_fitted()
        features = check_predict_inputs(features)
        missing = [c for c in self.feature_names_in_ if c not in features.columns]
        if missing:
            raise TableError(
                f"missing feature column {missing[0]!r} that the predictor was fitted with",
                source="features",
                column=missing[0],
                expected="the feature columns " + ", ".join(map(str, self.feature_names_in_)),
            )
        return features[list(self.feature_names_in_)]

    def __sklearn_is_fitted__(self) -> bool:
        return hasattr(self, "feature_names_in_")

    def _check_fitted(self) -> None:
        if not self.__sklearn_is_fitted__():
            raise NotFittedError(self)

    def _fit(self, features: pd.DataFrame, human: pd.DataFrame) -> None:  # pragma: no cover
        raise NotImplementedError

    def _predict(self, features: pd.DataFrame, interval: float) -> pd.DataFrame:  # pragma: no cover
        raise NotImplementedError

    def _predict_draws(self, features: pd.DataFrame) -> dict[str, np.ndarray]:  # pragma: no cover
        raise NotImplementedError


def beta_scorable_telemetry(human: pd.DataFrame) -> pd.DataFrame:
    """The Human columns a Beta / Beta-binomial likelihood scores, checked: rates of exactly 0
    or 1 need ``players`` (then churn is a count), and players are given for every level or
    none."""
    columns = ["pass_rate", "churn_rate"]
    has_players = "players" in human and human["players"].notna().all()
    if "players" in human and not has_players:
        level = int(human.index[human["players"].isna()][0])
        raise TableError(
            "players is missing for some levels",
            source="human",
            level=level,
            column="players",
            expected="a player count for every level, or no players column",
        )
    if has_players:
        columns.append("players")
        bad = human["players"] < 1
        if bad.any():
            raise TableError(
                f"players is {human.loc[bad, 'players'].iloc[0]}",
                source="human",
                level=int(human.index[bad][0]),
                column="players",
                expected="at least one player per level with telemetry",
            )
    for column in ("pass_rate",) if has_players else ("pass_rate", "churn_rate"):
        edge = (human[column] <= 0) | (human[column] >= 1)
        if edge.any():
            level = int(human.index[edge][0])
            raise TableError(
                f"{column} is exactly {human.loc[level, column]:g}, which a Beta likelihood "
                "cannot score",
                source="human",
                level=level,
                column=column,
                expected="rates strictly inside (0, 1); give a players column to use a "
                "Beta-binomial churn likelihood",
            )
    if len(human) < 2:
        raise SbiChurnError("the Bayesian model needs telemetry for at least two levels")
    return human[columns].astype(float)
