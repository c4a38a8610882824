"""The what-if figure: churn change per level and the retention of an edited level sequence."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from ._common import new_figure, save

__all__ = ["plot_what_if"]


def plot_what_if(
    edited: pd.DataFrame,
    base_retention: pd.Series,
    path: str | Path | None = None,
    *,
    interval: float = 0.9,
):
    """Two panels over the edited sequence's levels.

    Top: ``churn_change`` (edited minus base churn of the same level, mean field) with its
    band; edited or inserted levels in red. Bottom: the edited sequence's ``retention`` with
    its band against ``base_retention`` (the base sequence's mean-field retention by level,
    drawn at the base positions).

    ``edited`` is the Bayesian predictor's ``what_if`` table.
    """
    figure = new_figure(figsize=(11, 6.5))
    top, bottom = figure.subplots(2, 1, sharex=True)
    x = edited.index.to_numpy(dtype=float)
    change = edited["churn_change"].to_numpy()
    error = np.vstack(
        [change - edited["churn_change_lo"].to_numpy(), edited["churn_change_hi"] - change]
    )
    marked = edited["edited"].to_numpy(dtype=bool)
    for chosen, colour, label in (
        (~marked, "tab:blue", "same features"),
        (marked, "tab:red", "edited"),
    ):
        top.errorbar(
            x[chosen],
            change[chosen],
            yerr=error[:, chosen],
            fmt="o",
            ms=3,
            lw=0.8,
            color=colour,
            label=label,
        )
    inserted = edited.index[edited["source_level"] == 0]
    for level in inserted:
        top.axvline(level, color="tab:red", lw=0.8, ls=":")
    top.axhline(0, color="k", lw=0.6)
    top.set_ylabel("churn change")
    top.set_title(f"what if: churn change per level ({interval:.0%} interval; dotted: inserted)")
    top.legend(fontsize=8)
    bottom.fill_between(
        x,
        edited["retention_lo"],
        edited["retention_hi"],
        color="tab:red",
        alpha=0.25,
        linewidth=0,
        label=f"edited, {interval:.0%} interval",
    )
    bottom.plot(x, edited["retention"], color="tab:red", label="edited sequence")
    bottom.plot(
        base_retention.index.to_numpy(dtype=float),
        base_retention.to_numpy(),
        color="k",
        ls="--",
        lw=1,
        label="base sequence",
    )
    bottom.set_xlabel("level (position in the edited sequence)")
    bottom.set_ylabel("share still playing")
    bottom.legend(fontsize=8)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    return save(figure, path)
