"""``sbi-churn forecast``: the main job — fit on released levels, forecast new ones, report."""

from __future__ import annotations

import time
from pathlib import Path

import click

from ..predictors.settings import FORECAST_SAMPLER
from ..virtual_humans import BUNDLED_DIR as BUNDLED
from ._inputs import interval_option
from ._options import (
    agent_option,
    compare_option,
    feature_set_option,
    grid_options,
    human_option,
    last_fit_level_option,
    out_option,
    position_trend_option,
    review_options,
    runs_tables_option,
    sampler_options,
)
from ._progress import progress_bar
from ._verdict import echo_verdict, model_diagnostics

#: What forecast writes besides the stored model and the report writers' files
#: (``REPORT_FILES``): an old copy of one of these that a new forecast did not write (a point
#: predictor dropped) is from an older run, so it is not carried over.
FORECAST_OUTPUTS = (
    "report.html",
    "levels_to_review.csv",
    "point_predictions.csv",
    "forecast.png",
    "scores.csv",
)


@click.command()
@runs_tables_option("Runs table(s) (CSV/Parquet). Default: the bundled benchmark's runs_*.")
@human_option("Human table. Default: the bundled benchmark's human.csv.")
@agent_option(
    "Whose runs give the features (MCTS agents take F3P's best-run features from the ppo runs).",
    default="mcts-drl-myopic",
)
@feature_set_option(default="F3P")
@last_fit_level_option(
    "Fit on telemetry up to this level; forecast and check the later ones.", default=134
)
@interval_option("Credible-interval probability.")
@sampler_options(warmup=FORECAST_SAMPLER.warmup, draws=FORECAST_SAMPLER.draws)
@grid_options()
@position_trend_option(
    "Give the difficulty a linear trend in the level's position, so new levels continue "
    "the drift of the ones before them (see BayesianPopulationPredictor).",
    default=True,
)
@compare_option(
    "The paper's predictors to fit on the same split, comma-separated ('none': none).",
    default="baseline,extended",
)
@review_options()
@out_option(default="forecast-output")
def forecast(
    runs_paths,
    human_path,
    agent,
    feature_set,
    last_fit_level,
    interval,
    sampler,
    grid,
    position_trend,
    compare,
    churn_threshold,
    pass_threshold,
    out,
) -> None:
    """Fit the Bayesian population model on levels up to --last-fit-level and forecast the rest.

    On the bundled virtual-human benchmark by default: F3P features of DRL-Myopic MCTS with the
    PPO runs' best-run features, fitted on levels 1-134, levels 135-168 forecast as if new and
    checked against their held-back telemetry. Writes predictions with intervals, scores beside
    the paper's baseline and extended predictors, the levels to review (levels_to_review.csv),
    diagnostics in plain words, plots, report.md and a self-contained report.html to OUT.
    """
    import pandas as pd

    from ..features import compute_features
    from ..inference.model_store import (
        MODEL_FILES,
        predictor_to_arviz,
        write_model_files,
    )
    from ..plots.forecast import plot_forecast
    from ..predictors.bayesian import BayesianPopulationPredictor
    from ..reports.html import write_html_report
    from ..reports.posterior import (
        REPORT_FILES,
        design_notes,
        write_diagnostics,
        write_plots,
        write_report,
    )
    from ..reports.review import review_markdown, write_levels_to_review, write_point_predictions
    from ..studies.forecast import forecast_new_levels
    from ..studies.review import observed_retention
    from ..tables.errors import SbiChurnError
    from ..tables.io import read_human, read_runs, write_table
    from ..tables.output_folder import atomic_folder

    start = time.perf_counter()
    out_dir = Path(out)
    others = _comparison_predictors(compare)
    if not runs_paths:
        # The agent's own runs, and PPO's for F3P's best-run features; the bundled folder also
        # holds other tables (the MCTS variants on the hardest levels) that must not mix in.
        wanted = dict.fromkeys([agent, "ppo"] if feature_set == "F3P" else [agent])
        missing = [a for a in wanted if not (BUNDLED / f"runs_{a}.parquet").is_file()]
        if missing:
            raise SbiChurnError(
                f"{BUNDLED}: no bundled Runs table for {', '.join(missing)}; pass --runs."
            )
        runs_paths = tuple(str(BUNDLED / f"runs_{a}.parquet") for a in wanted)
    human_path = human_path or str(BUNDLED / "human.csv")
    # Every output is written into a temporary sibling folder that replaces OUT in one rename
    # at the end, under a lock taken here, before the fit: a second forecast into the same
    # OUT is refused at once, and one that fails or is killed leaves the previous outputs.
    with atomic_folder(out_dir, owned=(*MODEL_FILES, *REPORT_FILES, *FORECAST_OUTPUTS)) as work:
        steps = progress_bar(total=4, desc="forecast", unit="step", disable=None)
        steps.set_postfix_str("features")
        runs = pd.concat([read_runs(p) for p in runs_paths], ignore_index=True)
        human = read_human(human_path)
        features = compute_features(runs, agent, feature_set, n_levels=int(runs["level"].max()))
        steps.update()
        steps.set_postfix_str(
            f"fitting ({sampler.chains} chains x {sampler.warmup}+{sampler.draws})"
            + "".join(f", {name}" for name in others)
        )
        bayesian = BayesianPopulationPredictor.from_settings(
            sampler, grid, position_trend=position_trend
        )
        result = forecast_new_levels(
            features,
            human,
            last_fit_level=last_fit_level,
            interval=interval,
            bayesian=bayesian,
            compare=others,
        )
        steps.update()
        steps.set_postfix_str("diagnostics")
        posterior = predictor_to_arviz(result.bayesian)
        write_model_files(result.bayesian, work, arviz_obj=posterior)
        report = model_diagnostics(posterior)
        write_diagnostics(report, work)
        steps.update()
        steps.set_postfix_str("tables and plots")
        write_table(features, work / "features.csv")
        write_table(result.predictions.reset_index(), work / "predictions.csv")
        write_table(result.scores.reset_index(), work / "scores.csv")
        retention = result.bayesian.retention_curve(features, interval=interval)
        write_table(retention.reset_index(), work / "retention.csv")
        plots = write_plots(posterior, retention, work, observed_human=human)
        released = human[human["level"] <= last_fit_level]
        review = write_levels_to_review(
            result.bayesian,
            features,
            released,
            [int(level) for level in features["level"] if level not in set(released["level"])],
            work,
            interval=interval,
            churn_threshold=churn_threshold,
            pass_threshold=pass_threshold,
            point_predictions=result.point_predictions,
        )
        if result.point_predictions:
            write_point_predictions(result.point_predictions, work)
        plot_forecast(result.predictions, work / "forecast.png", last_fit_level=last_fit_level)
        steps.update()
        steps.close()

        scores_md = _scores_markdown(result.scores, interval)
        held = result.predictions[result.predictions["role"] == "held back"]
        wall = time.perf_counter() - start
        sources = ", ".join(f"`{p}`" for p in runs_paths)
        write_report(
            work,
            title="Forecast of new levels",
            lines=[
                f"Features: {feature_set} of `{agent}` from {sources}. Telemetry: `{human_path}`.",
                f"Fitted on the telemetry of levels <= {last_fit_level}; levels "
                f"{int(held.index.min())}-{int(held.index.max())} ({len(held)} with telemetry) "
                f"forecast as if new and checked against their held-back telemetry. "
                f"NUTS {sampler.describe()}, type grid {grid.describe()}; "
                f"difficulty trend in level position {'on' if position_trend else 'off'}; "
                f"{interval:.0%} credible intervals. Wall time {wall:.0f} s.",
                *design_notes(result.bayesian, result.predictions),
                "",
                "![forecast](forecast.png)",
                "",
                "Scores on the held-back levels (coverage: share inside the interval):",
                "",
                scores_md,
                "",
                *review_markdown(review),
            ],
            files={
                "interactive report (one file, opens offline)": "report.html",
                "levels to review": "levels_to_review.csv",
                "forecast figure": "forecast.png",
                "predictions with intervals and held-back truth": "predictions.csv",
                **({"point predictors' predictions": "point_predictions.csv"} if others else {}),
                "scores": "scores.csv",
                "retention curve with intervals (table)": "retention.csv",
                "features used": "features.csv",
                "posterior (netCDF, ArviZ)": "posterior.nc",
                "stored model for `sbi-churn predict`": "model.json",
                "diagnostics": "diagnostics.md",
                **plots,
            },
            report=report,
        )
        write_html_report(
            work,
            title="Forecast of new levels",
            summary=[
                f"Fitted on the telemetry of levels <= {last_fit_level} ({feature_set} features of "
                f"{agent}); levels {int(held.index.min())}-{int(held.index.max())} forecast as if "
                "new and checked against their held-back telemetry.",
            ],
            predictions=result.predictions,
            retention=retention,
            review=review,
            diagnostics=report,
            point_predictions=result.point_predictions,
            observed_retention=observed_retention(human),
            last_fit_level=last_fit_level,
            interval=interval,
            files={
                "levels to review": "levels_to_review.csv",
                "predictions with intervals": "predictions.csv",
                "point predictors' predictions": "point_predictions.csv",
                "retention curve": "retention.csv",
                "scores": "scores.csv",
                "features": "features.csv",
                "the Markdown report": "report.md",
            },
        )
    click.echo(
        f"\nForecast of levels {int(held.index.min())}-{int(held.index.max())} "
        f"(fitted on levels <= {last_fit_level}), held-back scores:\n"
    )
    click.echo(scores_md)
    for warning in report.warnings:
        click.secho(f"Warning: {warning}", fg="yellow", err=True)
    verdict = echo_verdict(report)
    flagged = int(review["flagged"].sum())
    click.echo(
        f"{flagged} of {len(review)} new level(s) to review: {out_dir / 'levels_to_review.csv'}"
    )
    click.echo(f"\nWrote {out_dir / 'report.md'} and report.html ({verdict}) in {wall:.0f} s.")


def _comparison_predictors(names: str) -> dict:
    """``"baseline,extended"`` -> fresh predictors by name."""
    from ..predictors.baseline import BaselinePredictor
    from ..predictors.extended import ExtendedPredictor
    from ..tables.errors import SbiChurnError

    known = {"baseline": BaselinePredictor, "extended": ExtendedPredictor}
    chosen = [n.strip() for n in names.split(",") if n.strip() and n.strip() != "none"]
    unknown = [n for n in chosen if n not in known]
    if unknown:
        raise SbiChurnError(
            f"--compare names unknown predictor {unknown[0]!r}; choose from baseline, extended "
            "or none."
        )
    return {name: known[name]() for name in chosen}


def _scores_markdown(scores, interval: float) -> str:
    from ..studies.scoring import coverage_name

    head = (
        f"| predictor | pass MSE | churn MSE | pass {interval:.0%} coverage | "
        f"churn {interval:.0%} coverage | fit (s) |"
    )
    lines = [head, "|---|---|---|---|---|---|"]
    columns = [f"{rate}_{coverage_name(interval)}" for rate in ("pass", "churn")]
    for name, row in scores.iterrows():
        values = [row.get(c, float("nan")) for c in columns]
        cover = ["—" if v != v else f"{v:.0%}" for v in values]  # NaN: no interval
        lines.append(
            f"| {name} | {row['pass_mse']:.5f} | {row['churn_mse']:.7f} | {cover[0]} | {cover[1]} "
            f"| {row['fit_s']:.0f} |"
        )
    return "\n".join(lines)
