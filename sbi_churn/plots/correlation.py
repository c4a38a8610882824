"""The paper's Figure 2: Spearman correlation against the percentage of best runs."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ._common import new_figure, save

__all__ = ["plot_best_run_correlation"]

_LABELS = {
    "pass_mean": "pass rate",
    "moves_left_ratio_mean": "moves-left ratio",
    "goals_cleared_pct_mean": "cleared goals %",
}


def plot_best_run_correlation(
    table: pd.DataFrame, path: str | Path | None = None, *, title: str | None = None
):
    """One line per F3 feature: Spearman rho with the human pass rate vs best-run percentage.

    ``table`` is :func:`sbi_churn.features.correlation.best_run_correlation`'s output. The
    maximum of each curve is marked.
    """
    figure = new_figure(figsize=(6, 4))
    ax = figure.add_subplot()
    for feature, rows in table.groupby("feature", sort=False):
        rows = rows.sort_values("best_run_pct")
        (line,) = ax.plot(
            rows["best_run_pct"],
            rows["spearman_rho"],
            marker="o",
            ms=3,
            label=_LABELS.get(feature, feature),
        )
        if rows["spearman_rho"].notna().any():
            best = rows.loc[rows["spearman_rho"].idxmax()]
            ax.plot(best["best_run_pct"], best["spearman_rho"], "*", ms=12, color=line.get_color())
    ax.set_xlabel("best runs used (%)")
    ax.set_ylabel("Spearman ρ with human pass rate")
    ax.set_xlim(0, 103)  # room for a marker at 100 %
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title or "Correlation of best-run AI features with human pass rate")
    return save(figure, path)
