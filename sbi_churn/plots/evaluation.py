"""Figures of the evaluation: the paper's Figure 3 (MSE box plots) and Figures 4-5 (scatters).

All take the tables of :func:`sbi_churn.studies.evaluation.evaluate` (``folds``, ``predictions``)
or a Human table, return a matplotlib Figure and save it when given a path.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from ._common import new_figure, save

__all__ = ["plot_human_vs_predicted", "plot_mse_boxplots", "plot_pass_churn_scatter"]

_RATE_LABEL = {"pass_rate": "pass rate", "churn_rate": "churn rate"}


def _label(row) -> str:
    return f"{str(row['predictor']).capitalize()}-{row['agent']}-{row['feature_set']}"


def plot_mse_boxplots(
    folds: pd.DataFrame,
    path: str | Path | None = None,
    *,
    originals: tuple[str, ...] = ("Baseline-ppo-F16", "Extended-ppo-F16"),
):
    """Figure 3: box plots of the per-fold MSE of pass rate (top) and churn rate (bottom).

    One box per configuration, in the order of ``folds``; the paper's original configurations
    (``originals``, by label) are drawn in blue, the others in orange.
    """
    labels = folds.apply(_label, axis=1)
    order = list(dict.fromkeys(labels))
    figure = new_figure(figsize=(max(6, 0.7 * len(order) + 2), 7))
    axes = figure.subplots(2, 1, sharex=True)
    for ax, score in zip(axes, ("pass_mse", "churn_mse"), strict=True):
        data = [folds.loc[labels == name, score].to_numpy() for name in order]
        boxes = ax.boxplot(data, patch_artist=True, widths=0.6)
        for patch, name in zip(boxes["boxes"], order, strict=True):
            patch.set_facecolor("tab:blue" if name in originals else "tab:orange")
            patch.set_alpha(0.6)
        ax.set_ylabel(f"{score.split('_')[0]} rate MSE")
        ax.grid(axis="y", alpha=0.3)
    axes[1].set_xticks(range(1, len(order) + 1), order, rotation=60, ha="right")
    axes[0].set_title("Cross-validation MSE per configuration (blue: the paper's originals)")
    return save(figure, path)


def plot_pass_churn_scatter(
    tables: Mapping[str, pd.DataFrame],
    path: str | Path | None = None,
    *,
    n_groups: int = 4,
):
    """Figures 4-5: churn rate against pass rate, one row per source, one column per level group.

    ``tables`` maps a name (``"Human"``, ``"Extended-ppo-F16"``, ...) to a table with ``level``
    (column or index), ``pass_rate`` and ``churn_rate``. Points are coloured by level; the
    level range is split into ``n_groups`` consecutive groups, as in the paper.
    """
    frames = {name: _with_level(t) for name, t in tables.items()}
    all_levels = np.concatenate([f["level"].to_numpy() for f in frames.values()])
    lo, hi = all_levels.min(), all_levels.max()
    figure = new_figure(figsize=(3.2 * n_groups, 2.8 * len(frames) + 0.4))
    axes = np.atleast_2d(figure.subplots(len(frames), n_groups, sharex=True, sharey=True))
    scatter = None
    for r, (name, frame) in enumerate(frames.items()):
        levels = frame["level"].to_numpy()
        for c, span in enumerate(np.array_split(np.arange(lo, hi + 1), n_groups)):
            ax = axes[r, c]
            chosen = frame[(levels >= span.min()) & (levels <= span.max())]
            scatter = ax.scatter(
                chosen["pass_rate"],
                chosen["churn_rate"],
                c=chosen["level"],
                cmap="viridis",
                vmin=lo,
                vmax=hi,
                s=14,
            )
            if r == 0:
                ax.set_title(f"levels {span.min()}–{span.max()}")
            if c == 0:
                ax.set_ylabel(f"{name}\nchurn rate")
            if r == len(frames) - 1:
                ax.set_xlabel("pass rate")
            ax.grid(alpha=0.3)
    if scatter is not None:
        figure.colorbar(scatter, ax=axes.ravel().tolist(), label="level", shrink=0.8)
    return save(figure, path)


def plot_human_vs_predicted(
    predictions: pd.DataFrame,
    path: str | Path | None = None,
    *,
    title: str | None = None,
):
    """Predicted against human rates for one configuration, coloured by level.

    ``predictions`` has ``level``, ``pass_rate``, ``churn_rate``, ``human_pass_rate``,
    ``human_churn_rate`` (the held-out rows of :func:`sbi_churn.studies.evaluation.evaluate`) and,
    when present, ``*_lo`` / ``*_hi`` drawn as vertical interval bars.
    """
    figure = new_figure(figsize=(10, 4.4))
    axes = figure.subplots(1, 2)
    scatter = None
    for ax, rate in zip(axes, ("pass_rate", "churn_rate"), strict=True):
        x, y = predictions[f"human_{rate}"], predictions[rate]
        if f"{rate}_lo" in predictions:
            ax.vlines(x, predictions[f"{rate}_lo"], predictions[f"{rate}_hi"], color="0.7", lw=0.8)
        scatter = ax.scatter(x, y, c=predictions["level"], cmap="viridis", s=14)
        top = float(np.nanmax([x.max(), y.max()])) * 1.05
        ax.plot([0, top], [0, top], "k--", lw=0.8)
        ax.set_xlabel(f"human {_RATE_LABEL[rate]}")
        ax.set_ylabel(f"predicted {_RATE_LABEL[rate]}")
        ax.grid(alpha=0.3)
    figure.colorbar(scatter, ax=list(axes), label="level", shrink=0.9)
    if title:
        figure.suptitle(title)
    return save(figure, path)


def _with_level(table: pd.DataFrame) -> pd.DataFrame:
    if "level" not in table.columns:
        table = table.reset_index()
    return table.sort_values("level")
