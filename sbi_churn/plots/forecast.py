"""The forecast figure: predicted pass and churn rates with bands, against the telemetry."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from ._common import new_figure, save

__all__ = ["plot_forecast"]


def plot_forecast(
    predictions: pd.DataFrame, path: str | Path | None = None, *, last_fit_level: int | None = None
):
    """Two panels (pass, churn) over levels: the interval band and mean, fitted telemetry as
    grey dots, held-back telemetry as red dots, and the cut as a dashed line.

    ``predictions`` is :attr:`sbi_churn.studies.forecast.ForecastResult.predictions` (indexed
    by level).
    """
    figure = new_figure(figsize=(11, 6.5))
    axes = figure.subplots(2, 1, sharex=True)
    levels = predictions.index.to_numpy()
    for ax, rate, label in zip(
        axes, ("pass_rate", "churn_rate"), ("pass rate", "churn rate"), strict=True
    ):
        ax.fill_between(
            levels,
            predictions[f"{rate}_lo"],
            predictions[f"{rate}_hi"],
            color="tab:blue",
            alpha=0.25,
            linewidth=0,
            label="credible interval",
        )
        ax.plot(levels, predictions[rate], color="tab:blue", linewidth=1.2, label="posterior mean")
        for role, colour, name in (
            ("fit", "0.35", "fitted telemetry"),
            ("held back", "tab:red", "held-back telemetry"),
        ):
            chosen = predictions[predictions["role"] == role]
            ax.scatter(
                chosen.index, chosen[f"{rate}_human"], s=10, color=colour, zorder=3, label=name
            )
        if last_fit_level is not None:
            ax.axvline(last_fit_level + 0.5, color="k", linestyle="--", linewidth=0.8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", fontsize=8, ncols=4)
    axes[1].set_xlabel("level")
    return save(figure, path)
