"""Interactive (Plotly) figures of the HTML report: rate bands over levels, retention funnel.

Each function takes tables only and returns a :class:`plotly.graph_objects.Figure`; the report
(:mod:`sbi_churn.reports.html`) embeds them, with Plotly's JavaScript inlined once, so the page
opens offline. Hovering a level shows its values.
"""

from __future__ import annotations

import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

__all__ = ["levels_figure", "retention_figure"]

BAND = "rgba(31, 119, 180, 0.25)"
MEAN = "rgb(31, 119, 180)"
#: Colours of the point predictors' lines, by name (others get Plotly's defaults).
POINT_COLOURS = {"baseline": "rgb(44, 160, 44)", "extended": "rgb(148, 103, 189)"}
RATES = (("pass_rate", "pass rate"), ("churn_rate", "churn rate"))


def _band(fig: go.Figure, x, lo, hi, name: str, *, row: int | None = None, show: bool) -> None:
    """A filled band between ``lo`` and ``hi``: the upper edge, then the lower filled to it."""
    where = {"row": row, "col": 1} if row else {}
    common = {"x": x, "mode": "lines", "line": {"width": 0}, "legendgroup": name}
    fig.add_trace(go.Scatter(y=hi, showlegend=False, hoverinfo="skip", **common), **where)
    fig.add_trace(
        go.Scatter(y=lo, fill="tonexty", fillcolor=BAND, name=name, showlegend=show, **common),
        **where,
    )


def levels_figure(
    predictions: pd.DataFrame,
    *,
    point_predictions: dict[str, pd.DataFrame] | None = None,
    observed: pd.DataFrame | None = None,
    last_fit_level: int | None = None,
    interval: float = 0.9,
) -> go.Figure:
    """Pass and churn rate over levels: the Bayesian band and mean, observations, point lines.

    ``predictions`` is the Bayesian predictor's ``predict`` table (indexed by level, with
    ``_lo``/``_hi``). Observations come from its ``*_human`` and ``role`` columns where it has
    them (the forecast's table: fitted and held-back telemetry apart), else from ``observed``
    (a Human table). ``point_predictions`` maps a predictor's name to its ``predict`` table.
    """
    fig = make_subplots(rows=2, cols=1, shared_xaxes=True, vertical_spacing=0.06)
    x = predictions.index.to_numpy()
    for row, (rate, label) in enumerate(RATES, start=1):
        first = row == 1
        _band(
            fig,
            x,
            predictions[f"{rate}_lo"],
            predictions[f"{rate}_hi"],
            f"Bayesian {interval:.0%} interval",
            row=row,
            show=first,
        )
        fig.add_trace(
            go.Scatter(
                x=x,
                y=predictions[rate],
                mode="lines",
                line={"color": MEAN},
                name="Bayesian mean",
                legendgroup="mean",
                showlegend=first,
            ),
            row=row,
            col=1,
        )
        for name, table in (point_predictions or {}).items():
            fig.add_trace(
                go.Scatter(
                    x=table.index.to_numpy(),
                    y=table[rate],
                    mode="lines",
                    line={"color": POINT_COLOURS.get(name), "dash": "dot", "width": 1.2},
                    name=name,
                    legendgroup=name,
                    showlegend=first,
                ),
                row=row,
                col=1,
            )
        for name, ys, colour in _observations(predictions, observed, rate):
            fig.add_trace(
                go.Scatter(
                    x=ys.index.to_numpy(),
                    y=ys.to_numpy(),
                    mode="markers",
                    marker={"color": colour, "size": 5},
                    name=name,
                    legendgroup=name,
                    showlegend=first,
                ),
                row=row,
                col=1,
            )
        fig.update_yaxes(title_text=label, row=row, col=1)
        if last_fit_level is not None:
            fig.add_vline(x=last_fit_level + 0.5, line_dash="dash", line_width=1, row=row, col=1)
    fig.update_xaxes(title_text="level", row=2, col=1)
    fig.update_layout(height=620, hovermode="x unified", margin={"t": 30, "b": 40})
    return fig


def _observations(predictions: pd.DataFrame, observed: pd.DataFrame | None, rate: str):
    """``(legend name, series by level, colour)`` of the observations to overlay."""
    if f"{rate}_human" in predictions and "role" in predictions:
        for role, colour, name in (
            ("fit", "rgb(90, 90, 90)", "fitted telemetry"),
            ("held back", "rgb(214, 39, 40)", "held-back telemetry"),
        ):
            chosen = predictions.loc[predictions["role"] == role, f"{rate}_human"]
            if len(chosen):
                yield name, chosen, colour
    elif observed is not None and len(observed):
        yield "telemetry", observed.set_index("level")[rate].sort_index(), "rgb(90, 90, 90)"


def retention_figure(
    retention: pd.DataFrame,
    *,
    observed: pd.Series | None = None,
    interval: float = 0.9,
) -> go.Figure:
    """The retention funnel: share of starting players still playing after each level.

    ``retention`` is the predictor's ``retention_curve`` table (``retention`` with ``_lo``/
    ``_hi``, optionally ``retention_latent``); ``observed`` the observed retention per level.
    """
    fig = go.Figure()
    x = retention.index.to_numpy()
    _band(
        fig,
        x,
        retention["retention_lo"],
        retention["retention_hi"],
        f"{interval:.0%} interval",
        show=True,
    )
    fig.add_trace(
        go.Scatter(x=x, y=retention["retention"], mode="lines", line={"color": MEAN}, name="mean")
    )
    if "retention_latent" in retention:
        fig.add_trace(
            go.Scatter(
                x=x,
                y=retention["retention_latent"],
                mode="lines",
                line={"color": "rgb(255, 127, 14)", "dash": "dash", "width": 1},
                name="mean field",
            )
        )
    if observed is not None and len(observed):
        fig.add_trace(
            go.Scatter(
                x=observed.index.to_numpy(),
                y=observed.to_numpy(),
                mode="lines+markers",
                marker={"size": 4, "color": "black"},
                line={"color": "black", "width": 1},
                name="observed",
            )
        )
    fig.update_layout(
        height=380,
        hovermode="x unified",
        xaxis_title="level",
        yaxis_title="share of starting players still playing",
        yaxis_range=[0, 1.02],
        margin={"t": 30, "b": 40},
    )
    return fig
