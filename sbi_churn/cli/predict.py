"""``sbi-churn predict``: rates with intervals for a level sequence from a stored fit."""

from __future__ import annotations

from pathlib import Path

import click

from ..reports.posterior import design_notes, write_predictions, write_report


@click.command()
@click.option(
    "--posterior",
    "posterior_dir",
    type=click.Path(file_okay=False),
    required=True,
    help="Output folder of `sbi-churn fit` (holds model.json and posterior.nc).",
)
@click.option(
    "--features",
    "features_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Features table of the sequence to predict: the fitted one with levels appended, "
    "inserted, removed or changed.",
)
@click.option(
    "--runs",
    "runs_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Instead of --features: a Runs table of the AI plays of every level of the sequence.",
)
@click.option("--agent", default=None, help="With --runs: whose runs (e.g. ppo).")
@click.option(
    "--set",
    "feature_set",
    type=click.Choice(["F16", "F20", "F3", "F3P"]),
    default=None,
    help="With --runs: the feature set the model was fitted with.",
)
@click.option("--out", type=click.Path(file_okay=False), required=True, help="Output folder.")
@click.option(
    "--interval",
    type=click.FloatRange(0, 1, min_open=True, max_open=True),
    default=0.9,
    show_default=True,
    help="Probability of the predictive intervals.",
)
def predict(
    posterior_dir: str,
    features_path: str | None,
    runs_path: str | None,
    agent: str | None,
    feature_set: str | None,
    out: str,
    interval: float,
) -> None:
    """Predict pass and churn rates, with intervals, for every level of a sequence.

    Reuses the posterior of `sbi-churn fit` without refitting. Levels that are levels of the
    fitted sequence (same position, same features) keep their fitted difficulty; new or
    changed levels get their difficulty residual from its prior, so their intervals are
    wider by what the features cannot explain. Writes predictions.csv, retention.csv, a
    retention plot and report.md to OUT.
    """
    from ..inference.model_store import load_model

    out_dir = Path(out)
    features, source = _features(features_path, runs_path, agent, feature_set)
    predictor = load_model(posterior_dir)
    tables = write_predictions(predictor, features, out_dir, interval)
    plots = write_plots_retention_only(tables["retention"], out_dir)
    n_fit = len(predictor.features_fit_)
    new = _new_levels(predictor, features)
    write_report(
        out_dir,
        title="Predictions from a stored Bayesian fit",
        lines=[
            f"Posterior from `{posterior_dir}` (fitted on {n_fit} levels); features from "
            f"{source} ({len(features)} levels, {new} of them new or changed, "
            f"predicted from the prior of their difficulty residual); "
            f"{interval:.0%} intervals.",
            *design_notes(predictor, tables["predictions"]),
        ],
        files={**{f"{name} table": f"{name}.csv" for name in tables}, **plots},
    )
    click.echo(f"Wrote {out_dir / 'predictions.csv'} ({len(features)} levels, {new} new).")


def _features(features_path, runs_path, agent, feature_set):
    """The Features table to predict, read or computed from Runs; and where it came from."""
    from ..tables.errors import SbiChurnError

    if (features_path is None) == (runs_path is None):
        raise SbiChurnError("give exactly one of --features and --runs")
    if features_path is not None:
        from ..tables.io import read_features

        return read_features(features_path), f"`{features_path}`"
    if agent is None or feature_set is None:
        raise SbiChurnError("--runs needs --agent and --set (those the model was fitted with)")
    from ..features import compute_features
    from ..tables.io import read_runs

    table = compute_features(read_runs(runs_path), agent, feature_set)
    return table, f"{feature_set} of {agent} from `{runs_path}`"


def _new_levels(predictor, features) -> int:
    """Levels not in the fitted sequence at the same position with the same features."""
    import numpy as np

    names = [str(f) for f in predictor.feature_names_in_]
    raw = features.sort_values("level")[names].to_numpy(dtype=float)
    fit = np.asarray(predictor.features_fit_, dtype=float)
    n = min(len(raw), len(fit))
    same = np.all(np.isclose(raw[:n], fit[:n], rtol=1e-9, atol=1e-12), axis=1)
    return len(raw) - int(same.sum())


def write_plots_retention_only(retention, out_dir: Path) -> dict[str, str]:
    """Only the retention plot: the stored posterior describes the fitted sequence."""
    from ..plots.diagnostics import plot_retention

    plot_retention(retention, path=out_dir / "retention.png")
    return {"retention curve": "retention.png"}


__all__ = ["predict"]
