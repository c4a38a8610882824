"""``sbi-churn predict``: rates with intervals for a level sequence from a stored fit."""

from __future__ import annotations

from pathlib import Path

import click

from ..reports.posterior import design_notes, write_predictions, write_report
from ._inputs import interval_option, posterior_option
from ._options import (
    FILE,
    agent_option,
    compare_option,
    feature_set_option,
    features_option,
    out_option,
    review_options,
)


@click.command()
@posterior_option()
@features_option(
    "Features table of the sequence to predict: the fitted one with levels appended, "
    "inserted, removed or changed."
)
@click.option(
    "--runs",
    "runs_path",
    type=FILE,
    default=None,
    help="Instead of --features: a Runs table of the AI plays of every level of the sequence.",
)
@agent_option("With --runs: whose runs (e.g. ppo).")
@feature_set_option(
    "--set", "feature_set", help="With --runs: the feature set the model was fitted with."
)
@out_option()
@interval_option()
@compare_option(
    "The paper's predictors to fit on the stored fit's tables, whose point predictions "
    "flag levels beside the posterior's, comma-separated (baseline, extended; 'none': none).",
    default="baseline",
)
@review_options()
def predict(
    posterior_dir: str,
    features_path: str | None,
    runs_path: str | None,
    agent: str | None,
    feature_set: str | None,
    out: str,
    interval: float,
    compare: str,
    churn_threshold: float | None,
    pass_threshold: float | None,
) -> None:
    """Predict pass and churn rates, with intervals, for every level of a sequence.

    Reuses the posterior of `sbi-churn fit` without refitting. Levels that are levels of the
    fitted sequence (same position, same features) keep their fitted difficulty; new or
    changed levels get their difficulty residual from its prior, so their intervals are
    wider by what the features cannot explain. Writes predictions.csv, retention.csv, the
    levels to review (levels_to_review.csv: new levels and levels without telemetry), a
    retention plot, report.md and a self-contained report.html to OUT.
    """
    from ..inference.model_store import load_model
    from ..reports.review import review_markdown, write_levels_to_review
    from ..studies.review import changed_levels
    from ._inputs import features_from
    from .forecast import _comparison_predictors

    out_dir = Path(out)
    runs_paths = (runs_path,) if runs_path else ()
    features, source = features_from(
        features_path, runs_paths, agent, feature_set, set_option="--set"
    )
    predictor = load_model(posterior_dir)
    others = _comparison_predictors(compare)
    tables = write_predictions(predictor, features, out_dir, interval)
    review_inputs = _review_inputs(predictor, features, Path(posterior_dir), others)
    review = write_levels_to_review(
        predictor,
        features,
        review_inputs["released"],
        review_inputs["levels"],
        out_dir,
        interval=interval,
        churn_threshold=churn_threshold,
        pass_threshold=pass_threshold,
        point_predictions=review_inputs["point_predictions"],
    )
    plots = write_plots_retention_only(
        tables["retention"], out_dir, observed=review_inputs["observed_retention"]
    )
    n_fit = len(predictor.features_fit_)
    new = len(changed_levels(predictor, features))
    write_report(
        out_dir,
        title="Predictions from a stored Bayesian fit",
        lines=[
            f"Posterior from `{posterior_dir}` (fitted on {n_fit} levels); features from "
            f"{source} ({len(features)} levels, {new} of them new or changed, "
            f"predicted from the prior of their difficulty residual); "
            f"{interval:.0%} intervals.",
            *design_notes(predictor, tables["predictions"]),
            "",
            *review_markdown(review),
        ],
        files={
            "interactive report (one file, opens offline)": "report.html",
            "levels to review": "levels_to_review.csv",
            **{f"{name} table": f"{name}.csv" for name in tables},
            **plots,
        },
    )
    _write_html(predictor, posterior_dir, out_dir, tables, review, review_inputs, interval)
    click.echo(f"Wrote {out_dir / 'predictions.csv'} ({len(features)} levels, {new} new).")
    click.echo(
        f"{int(review['flagged'].sum())} of {len(review)} level(s) without telemetry to review: "
        f"{out_dir / 'levels_to_review.csv'}"
    )


def _review_inputs(predictor, features, posterior_dir: Path, others: dict) -> dict:
    """What the levels to review need beside the predictor: the stored fit's released levels,
    the levels without telemetry, the comparison predictors' point predictions (fitted on the
    stored tables), and the telemetry and observed retention of the levels before the first
    new one (after it, positions may have moved: telemetry no longer belongs to the level)."""
    import numpy as np

    from ..studies.review import new_levels, observed_retention
    from ..tables.io import read_features, read_human

    released = read_human(posterior_dir / "human.csv")
    fitted = read_features(posterior_dir / "features.csv")
    levels = new_levels(predictor, features, released)
    before = min(levels) if levels else np.inf
    observed = observed_retention(released)
    points = {name: p.fit(fitted, released).predict(features) for name, p in others.items()}
    return {
        "released": released,
        "levels": levels,
        "point_predictions": points,
        "telemetry": released[released["level"] < before],
        "observed_retention": observed[observed.index < before],
    }


def _write_html(predictor, posterior_dir, out_dir, tables, review, inputs, interval):
    """report.html, with the stored posterior's diagnostics."""
    from ..inference import arviz_compat as azc
    from ..reports.html import write_html_report
    from ._verdict import model_diagnostics

    posterior = azc.load(Path(posterior_dir) / "posterior.nc")
    write_html_report(
        out_dir,
        title="Predictions from a stored Bayesian fit",
        summary=[
            f"Posterior from {posterior_dir} (fitted on {len(predictor.features_fit_)} levels); "
            f"{len(tables['predictions'])} levels predicted, {len(review)} of them without "
            "telemetry in the fit (new, changed or never observed)."
        ],
        predictions=tables["predictions"],
        retention=tables["retention"],
        review=review,
        diagnostics=model_diagnostics(posterior),
        point_predictions=inputs["point_predictions"],
        observed=inputs["telemetry"],
        observed_retention=inputs["observed_retention"],
        interval=interval,
        files={
            "levels to review": "levels_to_review.csv",
            "predictions with intervals": "predictions.csv",
            "retention curve": "retention.csv",
            "the Markdown report": "report.md",
        },
    )


def write_plots_retention_only(retention, out_dir: Path, observed=None) -> dict[str, str]:
    """Only the retention plot (with the ``observed`` retention curve where given): the stored
    posterior describes the fitted sequence."""
    from ..plots.diagnostics import plot_retention

    plot_retention(retention, observed=observed, path=out_dir / "retention.png")
    return {"retention curve": "retention.png"}


__all__ = ["predict"]
