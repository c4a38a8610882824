"""Levels to review: which new levels a designer should look at before they ship, and why.

The paper's stated use is to flag new levels that will be too hard or will lose too many
players. :func:`levels_to_review` turns a fitted Bayesian predictor's predictive draws into that
decision, one row per new level:

* ``p_churn_high`` = P(churn > ``thresholds.churn``) and ``p_pass_low`` =
  P(pass rate < ``thresholds.pass_rate``), the share of predictive draws (observed scale, so
  the likelihood's noise is in) beyond each threshold. The default thresholds
  (:func:`review_thresholds`) are the released levels' 90th percentile churn and 10th percentile
  pass rate: a new level is flagged when it is likely to be among the worst tenth of what
  already shipped.
* ``players_reaching`` = N x R_{l-1} and ``players_lost`` = N x R_{l-1} x churn_l per draw, with
  R_l = prod_{j<=l} (1 - churn_j) the retention after level l and N the players who start level
  1 (:func:`starting_players`); mean and central ``interval`` band.
* ``last_level_change``: the change in players reaching the end of the sequence (still playing
  after its last level) that this level causes, against leaving it out: N x (R_L with the level
  - R_L without it), from the predictor's ``what_if`` with paired draws, so the population
  shift a level causes downstream (who survives it) is in, not just its own churn. Negative:
  the level costs players.
* For each point predictor (the paper's baseline and extended), ``<name>_churn_high`` and
  ``<name>_pass_low``: the same thresholds applied to its point prediction.

Rows are ranked by the larger of the two probabilities, then by expected players lost;
``flagged`` marks a level where either probability exceeds ``flag_probability`` (default 0.5:
more likely than not), and ``reasons`` says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from ..tables.errors import SbiChurnError

__all__ = [
    "NOMINAL_PLAYERS",
    "ReviewThresholds",
    "changed_levels",
    "levels_to_review",
    "new_levels",
    "observed_retention",
    "review_thresholds",
    "starting_players",
]

#: The Bayesian columns of the table, in order (the point predictors' flags follow).
COLUMNS = [
    "rank",
    "pass_rate",
    "churn_rate",
    "p_churn_high",
    "p_pass_low",
    "players_reaching",
    "players_lost",
    "players_lost_lo",
    "players_lost_hi",
    "last_level_change",
    "last_level_change_lo",
    "last_level_change_hi",
    "flagged",
    "reasons",
]
#: Players assumed to start level 1 when the Human table has no ``players`` count: the player
#: figures then read "per 1000 starting players".
NOMINAL_PLAYERS = 1000


@dataclass(frozen=True)
class ReviewThresholds:
    """Where a new level counts as too hard or too costly.

    Attributes
    ----------
    churn:
        A churn rate above this is high.
    pass_rate:
        A pass rate below this is low.
    source:
        How they were chosen, in words for a report.
    """

    churn: float
    pass_rate: float
    source: str = "given"


def review_thresholds(
    human: pd.DataFrame,
    *,
    churn: float | None = None,
    pass_rate: float | None = None,
    churn_quantile: float = 0.9,
    pass_quantile: float = 0.1,
) -> ReviewThresholds:
    """Thresholds from the released levels' telemetry, unless given.

    ``human`` is the Human table of the released levels (those the predictor was fitted on);
    the default churn threshold is its ``churn_quantile`` quantile of ``churn_rate``, the pass
    threshold its ``pass_quantile`` quantile of ``pass_rate``.
    """
    for name, value in (("churn", churn), ("pass rate", pass_rate)):
        if value is not None and not 0 < value < 1:
            raise SbiChurnError(f"the {name} threshold must be in (0, 1), not {value!r}")
    if human.empty and (churn is None or pass_rate is None):
        raise SbiChurnError(
            "no released levels to derive the review thresholds from; give both thresholds"
        )
    parts = []
    if churn is None:
        churn = float(np.quantile(human["churn_rate"], churn_quantile))
        parts.append(f"churn: the released levels' {churn_quantile:.0%} quantile")
    if pass_rate is None:
        pass_rate = float(np.quantile(human["pass_rate"], pass_quantile))
        parts.append(f"pass rate: their {pass_quantile:.0%} quantile")
    source = "; ".join(parts) if parts else "given"
    return ReviewThresholds(churn=churn, pass_rate=pass_rate, source=source)


def starting_players(human: pd.DataFrame) -> tuple[int, bool]:
    """Players who start level 1, and whether that is :data:`NOMINAL_PLAYERS` (no count).

    From the Human table's ``players`` at level 1 where it has them.
    """
    if "players" in human.columns and (human["level"] == 1).any():
        return int(human.loc[human["level"] == 1, "players"].iloc[0]), False
    return NOMINAL_PLAYERS, True


def changed_levels(predictor: Any, features: pd.DataFrame) -> list[int]:
    """Levels of ``features`` that are not the fitted sequence's level at the same position
    with the same features (appended, inserted, moved or changed levels)."""
    names = [str(f) for f in predictor.feature_names_in_]
    table = features.sort_values("level")
    raw = table[names].to_numpy(dtype=float)
    fit = np.asarray(predictor.features_fit_, dtype=float)
    same = np.zeros(len(raw), dtype=bool)
    n = min(len(raw), len(fit))
    same[:n] = np.all(np.isclose(raw[:n], fit[:n], rtol=1e-9, atol=1e-12), axis=1)
    return [int(level) for level in table["level"].to_numpy()[~same]]


def new_levels(predictor: Any, features: pd.DataFrame, human: pd.DataFrame) -> list[int]:
    """Levels of ``features`` a fitted predictor has seen no telemetry for: the
    :func:`changed_levels` and the fitted levels without telemetry in ``human`` (the Human
    table it was fitted on), in level order."""
    changed = set(changed_levels(predictor, features))
    observed = set(human["level"].astype(int))
    return [int(v) for v in sorted(features["level"]) if v in changed or v not in observed]


def levels_to_review(
    bayesian: Any,
    features: pd.DataFrame,
    levels: list[int],
    *,
    thresholds: ReviewThresholds,
    players: int = NOMINAL_PLAYERS,
    interval: float = 0.9,
    point_predictions: dict[str, pd.DataFrame] | None = None,
    flag_probability: float = 0.5,
) -> pd.DataFrame:
    """The ranked levels-to-review table of ``levels`` (see the module docstring).

    Parameters
    ----------
    bayesian:
        A fitted Bayesian predictor (``predict_draws`` and ``removal_retention_changes``).
    features:
        Features table of the whole sequence (levels ``1..L``): who reaches a level depends on
        every level before it.
    levels:
        The new levels to review (levels of ``features``).
    thresholds:
        From :func:`review_thresholds`.
    players:
        Players who start level 1 (:func:`starting_players`).
    point_predictions:
        ``name -> predict()`` table (indexed by level) of each point predictor.

    Returns
    -------
    DataFrame indexed by ``level``, ranked (``rank`` 1 = review first). ``attrs`` holds the
    ``thresholds``, ``players``, ``interval``, ``flag_probability`` and ``point_predictors``
    (their names).
    """
    if not 0 < interval < 1:
        raise SbiChurnError(f"interval must be in (0, 1); got {interval}.")
    table = features.set_index("level") if "level" in features.columns else features
    table = table.sort_index()
    unknown = sorted(set(levels) - set(table.index))
    if unknown:
        raise SbiChurnError(f"level {unknown[0]} to review is not in the features table")
    if levels:
        out = _ranked(bayesian, table, levels, thresholds, players, interval, flag_probability)
    else:
        out = pd.DataFrame(columns=COLUMNS, index=pd.Index([], name="level"))
    for name, prediction in (point_predictions or {}).items():
        point = prediction.reindex(out.index)
        out[f"{name}_churn_high"] = point["churn_rate"] > thresholds.churn
        out[f"{name}_pass_low"] = point["pass_rate"] < thresholds.pass_rate
    out.attrs.update(
        thresholds=thresholds,
        players=players,
        interval=interval,
        flag_probability=flag_probability,
        point_predictors=list(point_predictions or {}),
    )
    return out


def _ranked(bayesian, table, levels, thresholds, players, interval, flag_probability):
    """The Bayesian columns of :func:`levels_to_review`, ranked."""
    at = table.index.get_indexer(levels)
    draws = bayesian.predict_draws(table.reset_index())
    churn, passed = draws["churn_rate"], draws["pass_rate"]  # (n_draws, n_levels)
    retention = np.cumprod(1 - churn, axis=1)
    before = np.column_stack([np.ones(len(churn)), retention[:, :-1]])  # R_{l-1}
    reaching = players * before
    lost = reaching * churn
    tail = [(1 - interval) / 2, 1 - (1 - interval) / 2]
    lost_lo, lost_hi = np.quantile(lost[:, at], tail, axis=0)
    out = pd.DataFrame(
        {
            "pass_rate": passed[:, at].mean(axis=0),
            "churn_rate": churn[:, at].mean(axis=0),
            "p_churn_high": (churn[:, at] > thresholds.churn).mean(axis=0),
            "p_pass_low": (passed[:, at] < thresholds.pass_rate).mean(axis=0),
            "players_reaching": reaching[:, at].mean(axis=0),
            "players_lost": lost[:, at].mean(axis=0),
            "players_lost_lo": lost_lo,
            "players_lost_hi": lost_hi,
        },
        index=pd.Index(levels, name="level"),
    )
    change = _last_level_changes(bayesian, table, levels, players, interval)
    out["last_level_change"], out["last_level_change_lo"], out["last_level_change_hi"] = zip(
        *change, strict=True
    )
    high = out["p_churn_high"] > flag_probability
    low = out["p_pass_low"] > flag_probability
    out["flagged"] = high | low
    out["reasons"] = [
        ", ".join(r for r, on in (("churn high", h), ("pass rate low", lo)) if on)
        for h, lo in zip(high, low, strict=True)
    ]
    risk = out[["p_churn_high", "p_pass_low"]].max(axis=1)
    order = np.lexsort((-out["players_lost"].to_numpy(), -risk.to_numpy()))
    out = out.iloc[order]
    out.insert(0, "rank", np.arange(1, len(out) + 1))
    return out


def _last_level_changes(
    bayesian: Any, features: pd.DataFrame, levels: list[int], players: int, interval: float
) -> list[tuple[float, float, float]]:
    """Players reaching the end with each level minus without it: ``(mean, lo, hi)`` each."""
    if len(features) == 1:
        return [(np.nan, np.nan, np.nan)] * len(levels)  # removing the only level leaves none
    changes = bayesian.removal_retention_changes(features.reset_index(), levels, interval)
    # without the level - with it, so the level's effect is minus that
    return [(-players * m, -players * hi, -players * lo) for m, lo, hi in map(changes.get, levels)]


def observed_retention(human: pd.DataFrame) -> pd.Series:
    """Observed retention ``prod_{j<=l} (1 - churn_j)`` by level, over the levels ``1..k`` that
    all have telemetry (a gap breaks the product, so the curve stops before it)."""
    table = human.set_index("level")["churn_rate"].sort_index()
    run = 0
    while run + 1 in table.index:
        run += 1
    curve = (1 - table.loc[1:run]).cumprod()
    curve.name = "retention_observed"
    return curve
