"""The design matrix every predictor sees: features screened and standardised on released levels.

A predictor learns from the *released* levels (those with telemetry) and is then applied to new
ones. So the transformation from raw features to covariates is fitted on the released levels
alone, like any scikit-learn transformer, and stored:

    z_lf = (x_lf - mean_f) / sd_f,     mean_f, sd_f over the released levels l in R.

Standardising over the whole sequence instead lets the new levels set the scale: a feature that
is constant on the released levels and varies on the new ones (a best-run feature saturates on
easy levels, and new content is harder) gets a tiny sd, so a new level's covariate is several
"standard deviations" away from anything the fit saw, with a coefficient the data cannot pin.

**Screening.** A feature that takes (nearly) one value on the released levels carries no
information about them: its coefficient is its prior, and any new level where it moves gets an
arbitrary difficulty shift. Such a feature is dropped from the design, with one warning naming
it. The rule: a feature is kept when at least ``MIN_VARYING_LEVELS`` (3) released levels differ
from its most common released value. With one or two such levels its coefficient rests on
one or two leverage points; a few more can carry real signal, e.g. a best-run feature below 1
only on the released spike levels, which then marks the new spikes.

**Extrapolation.** A level whose covariate lies outside the released range widened by
``EXTRAPOLATION_MARGIN`` of its width on each side,

    x_lf < min_R x_f - m (max_R x_f - min_R x_f)   or   x_lf > max_R x_f + m (...),

is outside what the fit saw; :meth:`ReleasedDesign.extrapolated` names the features per level,
and the predictors put them in an ``extrapolated`` column of their predictions.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from ..tables.errors import SbiChurnError, SbiChurnWarning

__all__ = [
    "EXTRAPOLATION_MARGIN",
    "MIN_VARYING_LEVELS",
    "ReleasedDesign",
    "UninformativeFeatureWarning",
]

MIN_VARYING_LEVELS = 3
EXTRAPOLATION_MARGIN = 0.1


class UninformativeFeatureWarning(SbiChurnWarning):
    """A feature was left out of a fit because it barely varies on the released levels."""


class ReleasedDesign:
    """Screen and standardise features on the released levels (see the module docstring).

    Fitted state: ``feature_names_`` (all input columns), ``kept_`` (bool mask), ``dropped_``
    (names left out), ``mean_``, ``scale_`` (over released levels, kept columns), ``low_``,
    ``high_`` (released range, kept columns).
    """

    def fit(self, features: pd.DataFrame, released: pd.Index) -> ReleasedDesign:
        """Fit on a Features table indexed by level and the released levels' index."""
        names = [str(c) for c in features.columns]
        x = features.loc[released].to_numpy(dtype=float)
        need = MIN_VARYING_LEVELS
        varying = np.array([_off_mode_count(x[:, j]) for j in range(x.shape[1])], dtype=int)
        self.feature_names_ = names
        self.kept_ = varying >= need
        self.dropped_ = [n for n, keep in zip(names, self.kept_, strict=True) if not keep]
        if not self.kept_.any():
            raise SbiChurnError(
                f"no feature varies on the {len(x)} released levels (each needs at least {need} "
                "levels off its most common value): the features cannot tell these levels "
                "apart; use another feature set or agent"
            )
        for name, count in zip(names, varying, strict=True):
            if name in self.dropped_:
                warnings.warn(
                    f"feature {name!r} is left out of the fit: only {count} of the {len(x)} "
                    f"released levels differ from its most common value (at least {need} must), "
                    "so the released levels cannot say what it does",
                    UninformativeFeatureWarning,
                    stacklevel=4,  # at the caller of RatePredictor.fit (through _start_fit)
                )
        kept = x[:, self.kept_]
        self.mean_ = kept.mean(axis=0)
        self.scale_ = kept.std(axis=0)  # > 0: a kept feature takes at least two values
        self.low_, self.high_ = kept.min(axis=0), kept.max(axis=0)
        return self

    @property
    def kept_names_(self) -> list[str]:
        """Names of the kept features, in input order."""
        return [n for n, keep in zip(self.feature_names_, self.kept_, strict=True) if keep]

    def transform(self, raw: np.ndarray) -> np.ndarray:
        """Standardised covariates ``(L, F_kept)`` of raw features ``(L, F)`` (all columns)."""
        return (np.asarray(raw, dtype=float)[:, self.kept_] - self.mean_) / self.scale_

    def extrapolated(self, raw: np.ndarray) -> list[str]:
        """Per row of ``raw`` ``(L, F)``: the kept features outside the released range widened
        by ``EXTRAPOLATION_MARGIN`` of its width, comma-separated ("" when none)."""
        x = np.asarray(raw, dtype=float)[:, self.kept_]
        width = self.high_ - self.low_
        outside = (x < self.low_ - EXTRAPOLATION_MARGIN * width) | (
            x > self.high_ + EXTRAPOLATION_MARGIN * width
        )
        names = np.asarray(self.kept_names_, dtype=object)
        return [", ".join(names[row]) for row in outside]


def _off_mode_count(values: np.ndarray) -> int:
    """How many entries differ from the most common value (compared to 12 significant digits,
    so a value written to CSV and read back counts as the same)."""
    rounded = np.array([float(f"{v:.12g}") for v in values])
    _, counts = np.unique(rounded, return_counts=True)
    return int(len(values) - counts.max()) if len(values) else 0
