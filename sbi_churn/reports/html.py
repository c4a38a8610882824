"""``report.html``: the forecast as one self-contained page a designer can open and share.

One file that opens offline: Plotly's JavaScript is inlined once (no CDN, no network), the
figures are :mod:`sbi_churn.plots.interactive`'s, and the page is rendered by Jinja2 from
``templates/report.html.j2`` (autoescaped). It holds:

* the rates over levels with the Bayesian bands, the telemetry and the point predictors' lines;
* the retention funnel with its band and the observed curve;
* the levels-to-review table, sortable by any column (a click on its header);
* a convergence verdict in plain words, with the diagnostics behind it;
* links to the CSV files beside it.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd

__all__ = ["HTML_FILE", "convergence_verdict", "review_rows", "write_html_report"]

#: The file name of the page in an output folder.
HTML_FILE = "report.html"


def convergence_verdict(report: Any) -> dict[str, Any]:
    """A plain-words verdict on a :class:`~sbi_churn.inference.diagnostics.DiagnosticsReport`.

    Returns ``ok``, ``verdict`` (one sentence), ``warnings`` (the report's own, one per failed
    check), ``notes`` (checks that could not run), ``facts`` (``(what, value)`` pairs: chains,
    draws, divergences, E-BFMI) and ``rows`` (worst R-hat and ESS per variable).
    """
    from ..inference.diagnostics import THRESHOLDS

    if report is None:
        return {
            "ok": None,
            "verdict": "No diagnostics were run for this report.",
            "warnings": [],
            "notes": [],
            "facts": [],
            "rows": [],
        }
    by_variable = report.by_variable()
    disagree = report.disagreement()
    if disagree:
        verdict = f"Not usable. {disagree}"
    elif report.ok:
        verdict = (
            f"The sampler converged: the {report.n_chains} chain(s) agree (R-hat at most "
            f"{THRESHOLDS['r_hat']}), every parameter has at least {THRESHOLDS['ess_bulk']:.0f} "
            "effectively independent draws, and no transition diverged. The intervals can be "
            "read as the model's uncertainty."
        )
    else:
        verdict = (
            f"Not converged: {len(report.warnings)} check(s) failed, so the intervals may be "
            "too narrow or off centre. Read the warnings below and refit with the settings "
            "they suggest before acting on the numbers."
        )
    facts = [("chains x draws", f"{report.n_chains} x {report.n_draws}")]
    if report.divergences is not None:
        facts.append(("divergent transitions", str(int(report.divergences.sum()))))
    if report.bfmi is not None:
        facts.append(("lowest E-BFMI", f"{float(min(report.bfmi)):.2f}"))
    rows = [
        {
            "variable": name,
            "entries": int(row["entries"]),
            "r_hat_max": _number(row["r_hat_max"], "{:.3f}"),
            "ess_bulk_min": _number(row["ess_bulk_min"], "{:.0f}"),
            "ess_tail_min": _number(row["ess_tail_min"], "{:.0f}"),
            "bad": bool(
                row["r_hat_max"] > THRESHOLDS["r_hat"]
                or row["ess_bulk_min"] < THRESHOLDS["ess_bulk"]
                or row["ess_tail_min"] < THRESHOLDS["ess_tail"]
            ),
        }
        for name, row in by_variable.iterrows()
    ]
    return {
        "ok": report.ok,
        "verdict": verdict,
        "warnings": list(report.warnings),
        "notes": list(report.notes),
        "facts": facts,
        "rows": rows,
    }


def _number(value: float, fmt: str) -> str:
    return "—" if value is None or math.isnan(value) else fmt.format(value)


#: Columns of the levels-to-review table on the page: (column, header, display format); the
#: CSV has the rest (players reaching the level).
REVIEW_COLUMNS = [
    ("rank", "rank", "{:.0f}"),
    ("level", "level", "{:.0f}"),
    ("p_churn_high", "P(churn high)", "{:.0%}"),
    ("p_pass_low", "P(pass low)", "{:.0%}"),
    ("churn_rate", "churn", "{:.2%}"),
    ("pass_rate", "pass rate", "{:.2f}"),
    ("players_lost", "players lost", "{:,.0f}"),
    ("last_level_change", "change at the end", "{:,.0f}"),
]


def review_rows(review: pd.DataFrame) -> tuple[list[str], list[dict[str, Any]]]:
    """Headers and rows of the sortable table: per row ``flagged`` and ``cells``, each cell a
    ``text`` and a ``sort`` key (the number itself where there is one)."""
    from .review import point_flags

    table = review.reset_index()
    points = review.attrs["point_predictors"]
    headers = [header for _, header, _ in REVIEW_COLUMNS] + [f"{name} flags" for name in points]
    headers.append("why")
    rows = []
    for _, row in table.iterrows():
        cells = []
        for column, _, fmt in REVIEW_COLUMNS:
            value = float(row[column])
            text = _number(value, fmt)
            if column in ("players_lost", "last_level_change") and not math.isnan(value):
                lo, hi = row[f"{column}_lo"], row[f"{column}_hi"]
                text += f" [{lo:,.0f}, {hi:,.0f}]"
            cells.append({"text": text, "sort": "" if math.isnan(value) else repr(value)})
        for name in points:
            flags = point_flags(row, name)
            cells.append({"text": flags, "sort": flags})
        cells.append({"text": row["reasons"] or "—", "sort": row["reasons"]})
        rows.append({"cells": cells, "flagged": bool(row["flagged"])})
    return headers, rows


def write_html_report(
    out_dir: Path,
    *,
    title: str,
    summary: list[str],
    predictions: pd.DataFrame,
    retention: pd.DataFrame,
    review: pd.DataFrame,
    diagnostics: Any = None,
    point_predictions: dict[str, pd.DataFrame] | None = None,
    observed: pd.DataFrame | None = None,
    observed_retention: pd.Series | None = None,
    last_fit_level: int | None = None,
    interval: float = 0.9,
    files: dict[str, str] | None = None,
) -> Path:
    """Write ``out_dir/report.html`` and return its path.

    ``predictions``, ``retention`` and ``review`` are the Bayesian predictor's ``predict`` and
    ``retention_curve`` tables and :func:`~sbi_churn.studies.review.levels_to_review`'s;
    ``diagnostics`` a ``DiagnosticsReport`` (or ``None``); ``observed`` a Human table to mark
    (where ``predictions`` has no ``*_human`` columns of its own); ``files`` maps a
    description to a file in ``out_dir`` to link (the CSVs).
    """
    import jinja2
    from plotly.offline import get_plotlyjs

    from ..plots.interactive import levels_figure, retention_figure
    from .review import review_summary

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("sbi_churn.reports", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
    )
    plot = {"full_html": False, "include_plotlyjs": False, "config": {"displaylogo": False}}
    levels = levels_figure(
        predictions,
        point_predictions=point_predictions,
        observed=observed,
        last_fit_level=last_fit_level,
        interval=interval,
    )
    funnel = retention_figure(retention, observed=observed_retention, interval=interval)
    headers, rows = review_rows(review)
    page = env.get_template("report.html.j2").render(
        title=title,
        summary=summary,
        plotly_js=get_plotlyjs(),
        levels_plot=levels.to_html(div_id="levels-plot", **plot),
        retention_plot=funnel.to_html(div_id="retention-plot", **plot),
        review_summary=review_summary(review),
        review_headers=headers,
        review_rows=rows,
        convergence=convergence_verdict(diagnostics),
        files=[(d, n) for d, n in (files or {}).items() if (Path(out_dir) / n).exists()],
        interval=interval,
    )
    path = Path(out_dir) / HTML_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path
