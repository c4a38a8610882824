"""The one estimator interface every pass/churn predictor shares.

A level sequence is the unit of prediction: a population model's churn at level ``l`` depends
on every level before it (who is still playing), so

* ``fit(features, human)`` takes features for the *whole* sequence (levels ``1..L``, with or
  without telemetry) and the Human table for the levels that have telemetry;
* ``predict(features)`` takes features for a whole sequence (the same one, or one with levels
  inserted, removed, reordered or appended) and returns one row per level of it.

Predictors follow scikit-learn's contract: ``__init__`` only stores parameters, ``fit`` returns
``self``, learned state ends in ``_``, inputs are validated once here at the boundary, and
``predict`` before ``fit`` raises :class:`~sbi_churn.tables.errors.NotFittedError`.

Every predictor sees the same design matrix: ``fit`` fits a
:class:`~sbi_churn.predictors.design.ReleasedDesign` on the released levels (``design_``: which
features are kept, their standardisation), and ``predict`` adds an ``extrapolated`` column that
names, per level, the kept features outside the released levels' range.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ..tables import validate_features, validate_human
from ..tables.errors import NotFittedError, TableError
from .design import ReleasedDesign

__all__ = ["RatePredictor", "check_fit_inputs", "check_predict_inputs"]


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


class RatePredictor:
    """Base class: predicts per-level ``pass_rate`` and ``churn_rate`` from features.

    Subclasses implement ``_fit(features, human)`` and ``_predict(features)``; both receive
    validated tables indexed by level (every input column: covariates come from
    ``self.design_.transform``). ``_predict`` returns a DataFrame indexed by level with at least
    ``pass_rate`` and ``churn_rate``.
    """

    def fit(self, features: pd.DataFrame, human: pd.DataFrame) -> RatePredictor:
        """Fit on a level sequence's features and the Human table of its released levels."""
        features, human = check_fit_inputs(features, human)
        self.feature_names_in_ = np.asarray(features.columns, dtype=object)
        self.design_ = ReleasedDesign().fit(features, human.index)
        self._fit(features, human)
        return self

    def predict(self, features: pd.DataFrame, **kwargs: Any) -> pd.DataFrame:
        """Predict every level of a sequence; returns a DataFrame indexed by ``level``."""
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
        features = features[list(self.feature_names_in_)]
        out = self._predict(features, **kwargs)
        table = out[0] if isinstance(out, tuple) else out
        table["extrapolated"] = self.design_.extrapolated(features.to_numpy(dtype=float))
        return out

    def _check_fitted(self) -> None:
        if not hasattr(self, "feature_names_in_"):
            raise NotFittedError(self)

    def get_params(self) -> dict[str, Any]:
        """Constructor parameters (scikit-learn style)."""
        import inspect

        names = [p for p in inspect.signature(type(self).__init__).parameters if p != "self"]
        return {name: getattr(self, name) for name in names}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({params})"

    def _fit(self, features: pd.DataFrame, human: pd.DataFrame) -> None:  # pragma: no cover
        raise NotImplementedError

    def _predict(self, features: pd.DataFrame, **kwargs: Any) -> pd.DataFrame:  # pragma: no cover
        raise NotImplementedError
