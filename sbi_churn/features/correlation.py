"""Spearman correlation of best-run AI features with human pass rates (paper Figure 2).

For a percentage ``q`` of best runs, each level's runs are ranked best first (passed, then moves
left, then goals cleared: :func:`sbi_churn.features.rank_best_runs`) and the F3 metrics are
averaged over the best ``ceil(q / 100 * n_runs)`` runs. The Spearman rank correlation of each
such per-level mean with the human pass rate, over the levels with telemetry, is one point of
the curve. The paper reads the curve to choose F3P's fractions: all runs for the pass rate, the
best 15 % for moves left and the best 5 % for goals cleared.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
import pandas as pd
from scipy import stats

from ..tables import add_run_metrics, validate_human, validate_runs
from .compute import agent_runs, check_run_levels, n_best_runs, rank_best_runs

__all__ = ["DEFAULT_BEST_RUN_PERCENTAGES", "F3_METRICS", "best_run_correlation"]

#: Percentages of best runs on the curve's x axis.
DEFAULT_BEST_RUN_PERCENTAGES: tuple[float, ...] = (
    1,
    2,
    3,
    5,
    7.5,
    10,
    15,
    20,
    25,
    30,
    40,
    50,
    60,
    70,
    80,
    90,
    100,
)
#: F3 feature name -> the run metric it averages.
F3_METRICS: dict[str, str] = {
    "pass_mean": "pass_value",
    "moves_left_ratio_mean": "moves_left_ratio",
    "goals_cleared_pct_mean": "goals_cleared_pct",
}


def best_run_correlation(
    runs: pd.DataFrame,
    human: pd.DataFrame,
    agent: str = "ppo",
    percentages: Sequence[float] = DEFAULT_BEST_RUN_PERCENTAGES,
    target: str = "pass_rate",
) -> pd.DataFrame:
    """Spearman correlation between best-run F3 means and a human rate, per best-run percentage.

    Parameters
    ----------
    runs, human:
        A Runs table and the Human table (levels with telemetry).
    agent:
        Whose runs (the paper uses the DRL agent, ``"ppo"``).
    percentages:
        Best-run percentages in (0, 100].
    target:
        The human column to correlate with, ``"pass_rate"`` (the paper's) or ``"churn_rate"``.

    Returns
    -------
    A long table, one row per (percentage, feature): ``best_run_pct``, ``feature`` (an F3 column
    name), ``spearman_rho``, ``p_value``, ``n_levels`` (levels with telemetry used) and
    ``runs_used_median`` (median over levels of the best runs averaged). ``spearman_rho`` is NaN
    where a feature is constant over the levels (e.g. every level's best run passed), since
    a rank correlation is then undefined.
    """
    runs = add_run_metrics(validate_runs(runs, source="runs"))
    human = validate_human(human, source="human")
    own = agent_runs(runs, agent)
    check_run_levels(own["level"].unique(), agent, None, human)
    own = own.assign(pass_value=own["passed"].astype(float))
    ranked = rank_best_runs(own[own["level"].isin(human["level"])])
    position = ranked.groupby("level").cumcount().to_numpy()
    n_runs = ranked.groupby("level")["run"].transform("size").to_numpy()
    truth = human.set_index("level")[target]

    rows = []
    for pct in percentages:
        if not (0 < pct <= 100):
            raise ValueError(f"best-run percentage {pct!r} is outside (0, 100]")
        n_best = n_best_runs(n_runs, pct / 100)
        kept = ranked.loc[position < n_best]
        means = kept.groupby("level")[list(F3_METRICS.values())].mean()
        y = truth.loc[means.index].to_numpy()
        runs_used = float(np.median(pd.Series(n_best).groupby(ranked["level"].to_numpy()).first()))
        for feature, metric in F3_METRICS.items():
            x = means[metric].to_numpy()
            if np.ptp(x) == 0 or np.ptp(y) == 0:
                rho, p_value = np.nan, np.nan
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", stats.ConstantInputWarning)
                    result = stats.spearmanr(x, y)
                rho, p_value = float(result.statistic), float(result.pvalue)
            rows.append(
                {
                    "best_run_pct": float(pct),
                    "feature": feature,
                    "spearman_rho": rho,
                    "p_value": p_value,
                    "n_levels": len(y),
                    "runs_used_median": runs_used,
                }
            )
    return pd.DataFrame(rows)
