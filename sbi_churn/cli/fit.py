"""``sbi-churn fit``: fit the Bayesian population model and write posterior, tables, report."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import click

from ..reports.posterior import (
    REPORT_FILES,
    design_notes,
    write_diagnostics,
    write_plots,
    write_predictions,
    write_report,
)
from ._inputs import features_from, interval_option
from ._options import (
    agent_option,
    feature_set_option,
    features_option,
    grid_options,
    human_option,
    out_option,
    position_trend_option,
    runs_tables_option,
    sampler_options,
)
from ._progress import progress_bar
from ._verdict import echo_verdict, model_diagnostics

if TYPE_CHECKING:
    from ..population.typegrid import TypeGrid
    from ..predictors.settings import SamplerSettings

#: What fit writes besides the stored model. An old copy of one of these that a refit does not
#: write again (a plot it skipped) is from an older run, so it is not carried over.
FIT_OUTPUTS = REPORT_FILES


@click.command()
@features_option("Features table of the whole level sequence (CSV or Parquet).")
@runs_tables_option(
    "Instead of --features: Runs table(s) of the AI plays of every level, features "
    "computed from them as `forecast` does (with --agent and --feature-set; stored in OUT's "
    "features.csv)."
)
@agent_option("With --runs: whose runs give the features.")
@feature_set_option(
    help="With --runs: the feature set (MCTS agents take F3P's best-run features from ppo runs)."
)
@human_option("Human table of the levels with telemetry.", required=True)
@out_option()
@sampler_options(warmup=1000, draws=1000)
@interval_option()
@position_trend_option(
    "Also give the difficulty a linear trend in the level's position (see "
    "BayesianPopulationPredictor); sbi-churn forecast uses it by default.",
    default=False,
)
@grid_options()
def fit(
    features_path: str | None,
    runs_paths: tuple[str, ...],
    agent: str | None,
    feature_set: str | None,
    human_path: str,
    out: str,
    sampler: SamplerSettings,
    interval: float,
    position_trend: bool,
    grid: TypeGrid,
) -> None:
    """Fit the Bayesian population model to a level sequence and its telemetry.

    Writes to OUT: the posterior (posterior.nc, netCDF, readable by ArviZ), the stored model
    that `sbi-churn predict` reuses (model.json, features.csv, human.csv), predictions.csv and
    retention.csv with intervals, diagnostics.md, plots (PNG) and report.md linking them.
    Warns in plain words when a diagnostic is off.
    """
    from ..inference.model_store import (
        MODEL_FILES,
        predictor_to_arviz,
        write_model_files,
    )
    from ..predictors.bayesian import BayesianPopulationPredictor
    from ..tables.io import read_human
    from ..tables.output_folder import atomic_folder

    out_dir = Path(out)
    # The whole output folder is written as one: every file goes into a temporary sibling
    # folder that replaces OUT in one rename at the end, under a lock taken here, before the
    # minutes of sampling, so a second fit into the same OUT is refused at once. A lock alone
    # would still leave a half-written folder after a crash, and swapping in only the stored
    # model would leave predictions and plots of another run beside it; replacing the folder
    # keeps every file in it from one run, and a fit that fails or is killed leaves the
    # previous one as it was. Files in OUT that fit does not write are carried over.
    with atomic_folder(out_dir, owned=(*MODEL_FILES, *FIT_OUTPUTS)) as work:
        steps = progress_bar(total=5, desc="fit", unit="step", disable=None)
        steps.set_postfix_str("reading tables")
        features, source = features_from(features_path, runs_paths, agent, feature_set)
        human = read_human(human_path, n_levels=len(features))
        steps.update()
        steps.set_postfix_str(
            f"NUTS, {sampler.chains} chains x ({sampler.warmup} warm-up + {sampler.draws} draws)"
        )
        predictor = BayesianPopulationPredictor.from_settings(
            sampler, grid, position_trend=position_trend
        )
        predictor.fit(features, human)
        steps.update()
        steps.set_postfix_str("posterior predictive and ArviZ export")
        posterior = predictor_to_arviz(predictor)
        write_model_files(predictor, work, arviz_obj=posterior)
        steps.update()
        steps.set_postfix_str("predictions and diagnostics")
        tables = write_predictions(predictor, features, work, interval)
        report = model_diagnostics(posterior)
        write_diagnostics(report, work)
        steps.update()
        steps.set_postfix_str("plots")
        plots = write_plots(posterior, tables["retention"], work, observed_human=human)
        steps.update()
        steps.close()
        settings = f"{sampler.describe()}, type grid {grid.describe()}, {interval:.0%} intervals"
        write_report(
            work,
            title="Bayesian population model fit",
            lines=[
                f"Fitted on features {source} ({len(features)} levels) and `{human_path}` "
                f"({len(human)} levels with telemetry); {settings}.",
                *design_notes(predictor, tables["predictions"]),
            ],
            files={
                "posterior (netCDF, ArviZ)": "posterior.nc",
                "stored model for `sbi-churn predict`": "model.json",
                **{f"{name} table": f"{name}.csv" for name in tables},
                "diagnostics": "diagnostics.md",
                **plots,
            },
            report=report,
        )
    for warning in report.warnings:
        click.secho(f"Warning: {warning}", fg="yellow", err=True)
    for note in report.notes:
        click.echo(f"Note: not checked: {note}", err=True)
    verdict = echo_verdict(report)
    click.echo(f"Wrote {out_dir / 'report.md'} ({verdict}).")
