"""Plots of a posterior: trace and rank plots, predictive bands over levels, retention curve.

Plots take ArviZ objects (either stack, read through :mod:`sbi_churn.inference.arviz_compat`) or
tables, never models. They are drawn with matplotlib directly on the Agg canvas rather than with
ArviZ's own plotting, whose functions and return types differ between ArviZ 0.x and 1.x: the
same call gives the same figure on both stacks. Each function returns the ``Figure`` and
writes a PNG when ``path`` is given.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..inference import arviz_compat as azc
from ._common import new_figure, save

__all__ = ["plot_ppc_levels", "plot_retention", "plot_trace_rank"]

SAMPLE_DIMS = ("chain", "draw")


def _entries(obj: Any, var_names: Sequence[str] | None, max_entries: int):
    """(label, draws (n_chains, n_draws)) for each scalar entry of the chosen variables."""
    post = azc.group(obj, "posterior")
    if var_names is None:  # default: the scalar and small-vector parameters
        var_names = [n for n, v in post.data_vars.items() if v.size // _n_samples(v) <= 16]
    out = []
    for name in var_names:
        da = post[name].transpose(*SAMPLE_DIMS, ...)
        values = np.asarray(da.values, dtype=float)
        values = values.reshape(values.shape[0], values.shape[1], -1)
        labels = [label for label, _ in azc.entry_labels(da)]
        out += [(labels[i], values[..., i]) for i in range(values.shape[-1])]
    return out[:max_entries]


def _n_samples(da) -> int:
    return int(np.prod([da.sizes[d] for d in SAMPLE_DIMS]))


def plot_trace_rank(
    obj: Any,
    var_names: Sequence[str] | None = None,
    *,
    max_entries: int = 16,
    n_bins: int = 20,
    path: str | Path | None = None,
):
    """Trace (left) and rank histogram (right) per chain for each scalar parameter entry.

    Rank plot (Vehtari et al. 2021): all draws of an entry are ranked together, and each
    chain's ranks are binned into ``n_bins``; with converged chains every bar is near
    ``n_draws / n_bins`` (dashed line). A chain whose bars slope or bunch has not mixed.
    """
    entries = _entries(obj, var_names, max_entries)
    if not entries:
        raise ValueError("no posterior variables to plot")
    n_chains = entries[0][1].shape[0]
    fig = new_figure(figsize=(10, 1.6 * len(entries) + 0.6), layout="constrained")
    axes = fig.subplots(len(entries), 2, squeeze=False)
    colours = [f"C{c % 10}" for c in range(n_chains)]
    for row, (label, draws) in enumerate(entries):
        trace, rank = axes[row]
        for c in range(n_chains):
            trace.plot(draws[c], color=colours[c], lw=0.5, alpha=0.8)
        trace.set_ylabel(label, fontsize=8)
        ranks = draws.ravel().argsort().argsort().reshape(draws.shape)
        edges = np.linspace(0, ranks.size, n_bins + 1)
        width = edges[1] - edges[0]
        expected = draws.shape[1] / n_bins
        for c in range(n_chains):
            counts, _ = np.histogram(ranks[c], bins=edges)
            # Each chain on its own baseline, bars scaled so the expected count spans 0.8.
            rank.bar(
                edges[:-1],
                0.8 * counts / expected / 2,
                bottom=c,
                width=width,
                align="edge",
                color=colours[c],
                alpha=0.7,
            )
            rank.axhline(c + 0.4, color="k", ls="--", lw=0.6)
        rank.set_yticks(range(n_chains))
        rank.set_yticklabels([f"chain {c}" for c in range(n_chains)], fontsize=7)
    axes[0, 0].set_title("trace")
    axes[0, 1].set_title("rank (bars near the dashed line: chains agree)")
    axes[-1, 0].set_xlabel("draw")
    axes[-1, 1].set_xlabel("rank of draw among all chains")
    return save(fig, path)


def _event_axis(da) -> tuple[str, np.ndarray]:
    event = [d for d in da.dims if d not in SAMPLE_DIMS]
    if len(event) != 1:
        raise ValueError(f"{da.name} must have exactly one event dim (levels), has {event}")
    dim = event[0]
    coord = da.coords[dim].values if dim in da.coords else np.arange(1, da.sizes[dim] + 1)
    return dim, np.asarray(coord)


def plot_ppc_levels(
    obj: Any,
    pairs: Sequence[tuple[str, str]] = (
        ("pass_rate", "pass_rate_obs"),
        ("churn_rate", "churn_rate_obs"),
    ),
    *,
    probs: Sequence[float] = (0.5, 0.9),
    path: str | Path | None = None,
):
    """Posterior predictive bands over levels, with the observations on top.

    ``pairs`` are ``(posterior_predictive variable, observed_data variable)``: the first is
    drawn as its mean and equal-tailed ``probs`` bands over its level coordinate (if it is
    absent, the observed variable's own predictive draws are used), the second as points at
    its own level coordinate. Observations outside the widest band are marked in red.
    """
    pp = azc.group(obj, "posterior_predictive")
    obs = azc.group(obj, "observed_data") if "observed_data" in azc.groups(obj) else None
    fig = new_figure(figsize=(11, 3.2 * len(pairs)), layout="constrained")
    axes = fig.subplots(len(pairs), 1, squeeze=False)[:, 0]
    for ax, (pred_name, obs_name) in zip(axes, pairs, strict=True):
        name = pred_name if pred_name in pp else obs_name
        da = pp[name].transpose(*SAMPLE_DIMS, ...)
        _, x = _event_axis(da)
        draws = np.asarray(da.values, dtype=float).reshape(-1, da.shape[-1])
        for prob, alpha in zip(
            sorted(probs, reverse=True), np.linspace(0.2, 0.45, len(probs)), strict=True
        ):
            lo, hi = azc.interval(draws, prob)
            ax.fill_between(
                x,
                lo,
                hi,
                step="mid",
                color="C0",
                alpha=alpha,
                label=f"{prob:.0%} predictive interval",
            )
        ax.plot(
            x, draws.mean(axis=0), color="C0", lw=1, drawstyle="steps-mid", label="predictive mean"
        )
        if obs is not None and obs_name in obs:
            y = np.asarray(obs[obs_name].values, dtype=float)
            _, xo = _event_axis(obs[obs_name])
            lo, hi = azc.interval(draws, max(probs))
            position = {level: i for i, level in enumerate(x)}
            at = np.array([position.get(level, -1) for level in xo])
            outside = np.zeros(len(y), dtype=bool)
            inside_range = at >= 0
            outside[inside_range] = (y[inside_range] < lo[at[inside_range]]) | (
                y[inside_range] > hi[at[inside_range]]
            )
            ax.scatter(xo[~outside], y[~outside], s=10, color="k", zorder=3, label="observed")
            if outside.any():
                ax.scatter(
                    xo[outside],
                    y[outside],
                    s=14,
                    color="red",
                    zorder=4,
                    label=f"outside {max(probs):.0%} ({outside.sum()} of {len(y)})",
                )
        ax.set_ylabel(pred_name.replace("_", " "))
        ax.legend(fontsize=7, loc="best")
    axes[-1].set_xlabel("level")
    axes[0].set_title("posterior predictive over levels against observations")
    return save(fig, path)


def plot_retention(
    table: pd.DataFrame,
    *,
    column: str = "retention",
    observed: pd.Series | None = None,
    path: str | Path | None = None,
):
    """Retention curve (share of starting players still playing after each level) with band.

    ``table`` is indexed by level with ``column`` and ``{column}_lo`` / ``{column}_hi`` (as
    returned by the Bayesian predictor's ``retention_curve``), optionally
    ``{column}_latent`` (the mean field's curve). ``observed`` is an optional observed
    retention per level to overlay.
    """
    for needed in (column, f"{column}_lo", f"{column}_hi"):
        if needed not in table:
            raise KeyError(f"retention table has no column {needed!r}")
    x = np.asarray(table.index, dtype=float)
    fig = new_figure(figsize=(9, 4), layout="constrained")
    ax = fig.subplots()
    ax.fill_between(
        x,
        table[f"{column}_lo"],
        table[f"{column}_hi"],
        color="C0",
        alpha=0.3,
        label="predictive interval",
    )
    ax.plot(x, table[column], color="C0", label="posterior predictive mean")
    if f"{column}_latent" in table:
        ax.plot(x, table[f"{column}_latent"], color="C1", ls="--", lw=1, label="mean field")
    if observed is not None:
        ax.plot(
            np.asarray(observed.index, dtype=float),
            observed.to_numpy(),
            "k.",
            ms=3,
            label="observed",
        )
    ax.set_xlabel("level")
    ax.set_ylabel("share of starting players still playing")
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8)
    ax.set_title("retention curve")
    return save(fig, path)
