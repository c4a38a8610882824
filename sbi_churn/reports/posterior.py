"""Writers shared by ``sbi-churn fit``, ``predict`` and ``diagnose``: tables, plots, report.md."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from ..tables.io import write_table

__all__ = [
    "REPORT_FILES",
    "design_notes",
    "model_parameters",
    "write_diagnostics",
    "write_plots",
    "write_predictions",
    "write_report",
]

#: The files this module's writers make (write_predictions, write_diagnostics, write_plots,
#: write_report): the output of a command that uses them all, besides the stored model.
REPORT_FILES = (
    "predictions.csv",
    "retention.csv",
    "diagnostics.md",
    "report.md",
    "trace_rank.png",
    "ppc_levels.png",
    "retention.png",
)


def model_parameters(posterior: Any) -> list[str] | None:
    """The population model's parameters present in a posterior (global sites and difficulty
    residuals, not derived sites), or ``None`` (check everything) for another model."""
    from ..inference import arviz_compat as azc
    from ..population.bayes_model import GLOBAL_SITES

    present = set(azc.group(posterior, "posterior").data_vars)
    names = [n for n in (*GLOBAL_SITES, "difficulty_eps") if n in present]
    return names or None


def design_notes(predictor: Any, predictions: pd.DataFrame) -> list[str]:
    """Report lines naming the features left out of the fit and the levels extrapolated.

    ``predictions`` is the predictor's ``predict`` output (its ``extrapolated`` column names,
    per level, the features outside the released levels' range); no lines when neither.
    """
    from ..predictors.design import EXTRAPOLATION_MARGIN

    lines = []
    dropped = predictor.design_.dropped_
    if dropped:
        names = ", ".join(f"`{name}`" for name in dropped)
        lines.append(
            f"Left out of the fit: {names}: too few released levels differ from the most "
            "common value for the data to say what the feature does."
        )
    flagged = predictions.loc[predictions["extrapolated"] != "", "extrapolated"]
    if len(flagged):
        listed = "; ".join(f"{level} ({names})" for level, names in flagged.items())
        lines.append(
            f"Extrapolated: {len(flagged)} level(s) have a feature outside the released levels' "
            f"range (widened by {EXTRAPOLATION_MARGIN:.0%} of its width on each side), so their "
            f"predictions rest on the model beyond what the fit saw: {listed}."
        )
    return [line for item in lines for line in ("", item)]


def write_predictions(
    predictor: Any, features: pd.DataFrame, out_dir: Path, interval: float
) -> dict[str, pd.DataFrame]:
    """``predictions.csv`` (per level: rates with ``_lo``/``_hi``) and ``retention.csv``."""
    predictions = predictor.predict(features, interval=interval)
    retention = predictor.retention_curve(features, interval=interval)
    tables = {"predictions": predictions, "retention": retention}
    for name, table in tables.items():
        write_table(table.reset_index(), out_dir / f"{name}.csv")
    return tables


def write_diagnostics(report: Any, out_dir: Path) -> Path:
    """``diagnostics.md`` from a :class:`~sbi_churn.inference.diagnostics.DiagnosticsReport`."""
    path = out_dir / "diagnostics.md"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(report.to_markdown())
    return path


def write_plots(
    posterior: Any,
    retention: pd.DataFrame | None,
    out_dir: Path,
    *,
    observed_human: pd.DataFrame | None = None,
    var_names: list[str] | None = None,
) -> dict[str, str]:
    """PNG plots; returns ``{description: file name}`` of those written."""
    from ..inference import arviz_compat as azc
    from ..plots.diagnostics import plot_ppc_levels, plot_retention, plot_trace_rank

    files = {}
    plot_trace_rank(posterior, var_names, path=out_dir / "trace_rank.png")
    files["trace and rank plots"] = "trace_rank.png"
    if "posterior_predictive" in azc.groups(posterior):
        plot_ppc_levels(posterior, path=out_dir / "ppc_levels.png")
        files["posterior predictive over levels"] = "ppc_levels.png"
    if retention is not None:
        observed = None
        if observed_human is not None and len(observed_human) == len(retention):
            # Observed retention only when every level has telemetry (a full cohort path).
            table = observed_human.set_index("level").sort_index()
            observed = (1 - table["churn_rate"]).cumprod()
        plot_retention(retention, observed=observed, path=out_dir / "retention.png")
        files["retention curve"] = "retention.png"
    return files


def write_report(
    out_dir: Path,
    *,
    title: str,
    lines: list[str],
    files: dict[str, str],
    report: Any = None,
) -> Path:
    """A short ``report.md``: what was done, the verdict, warnings, links to every output."""
    text = [f"# {title}", "", *lines, ""]
    if report is not None:
        disagree = report.disagreement()
        if report.ok:
            text += ["**Diagnostics: all checks passed.**", ""]
        elif disagree:
            text += [f"**Diagnostics: {disagree}**", ""]
            text += [f"- {w}" for w in report.warnings]
            text.append("")
        else:
            text += ["**Diagnostics: some checks failed — read before using the results.**", ""]
            text += [f"- {w}" for w in report.warnings]
            text.append("")
        if report.notes:
            text += ["Not checked:", "", *[f"- {n}" for n in report.notes], ""]
    text += ["## Outputs", ""]
    for description, name in files.items():
        if name.endswith(".png"):
            text.append(f"- {description}: [{name}]({name})")
        else:
            text.append(f"- {description}: [`{name}`]({name})")
    pngs = [(d, n) for d, n in files.items() if n.endswith(".png")]
    if pngs:
        text.append("")
        text += [f"![{d}]({n})" for d, n in pngs]
    path = out_dir / "report.md"
    path.write_text("\n".join(text) + "\n")
    return path
