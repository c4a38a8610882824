"""``sbi-churn evaluate``: the paper's evaluation grid (Table 1, Figures 3-5) on your data."""

from __future__ import annotations

from pathlib import Path

import click

from ..tables.errors import SbiChurnError
from ._options import (
    FILE,
    FOLDER,
    agents_option,
    bayesian_options,
    extended_options,
    feature_sets_option,
    folds_option,
    format_option,
    human_option,
    last_fit_level_option,
    out_option,
    seed_option,
)

PREDICTOR_NAMES = ["baseline", "extended", "bayesian"]


def make_predictors(
    names, *, extended_seeds, extended_players, extended_evaluations, seed, bayesian=None
):
    """Unfitted predictors by name; the Bayesian one is imported only when asked for.

    ``bayesian`` is the Bayesian predictor's
    :class:`~sbi_churn.predictors.settings.SamplerSettings` (default: its defaults); its
    seed is ``seed``.
    """
    out = {}
    for name in names:
        if name == "baseline":
            from ..predictors.baseline import BaselinePredictor

            out[name] = BaselinePredictor()
        elif name == "extended":
            from ..predictors.extended import ExtendedPredictor

            out[name] = ExtendedPredictor(
                n_seeds=extended_seeds,
                random_state=seed,
                n_players_fit=extended_players,
                max_evaluations=extended_evaluations,
            )
        else:
            try:
                from ..predictors.bayesian import BayesianPopulationPredictor
            except ImportError as exc:
                raise SbiChurnError(
                    f"the Bayesian predictor is not available ({exc}); drop --predictor bayesian"
                ) from exc
            from ..predictors.settings import SamplerSettings

            sampler = (bayesian or SamplerSettings()).replace(seed=seed)
            out[name] = BayesianPopulationPredictor.from_settings(sampler)
    return out


@click.command()
@click.option("--runs", "runs_path", type=FILE, required=True)
@human_option(required=True)
@out_option("Folder for the outputs.")
@agents_option("Agent (repeatable; default: ppo and mcts-drl-myopic where present, else all).")
@feature_sets_option()
@click.option(
    "--predictor",
    "predictor_names",
    multiple=True,
    type=click.Choice(PREDICTOR_NAMES),
    help="Predictor (repeatable; default: baseline and extended).",
)
@click.option(
    "--split",
    type=click.Choice(["cv", "future", "both"]),
    default="cv",
    show_default=True,
    help="5-fold CV over levels, the future-levels split, or both.",
)
@folds_option()
@seed_option(help="Seed of the CV folds.")
@last_fit_level_option("Future split: last level fitted (default round(134/168 * L)).")
@click.option(
    "--cache",
    "cache_dir",
    type=FOLDER,
    default=None,
    help="Folder of finished folds, reused on reruns (default OUT/cache).",
)
@extended_options()
@bayesian_options()
@format_option()
def evaluate(
    runs_path,
    human_path,
    out,
    agents,
    feature_sets,
    predictor_names,
    split,
    folds,
    seed,
    last_fit_level,
    cache_dir,
    extended_seeds,
    extended_players,
    extended_evaluations,
    bayesian,
    fmt,
) -> None:
    """Score (agent x feature set x predictor) configurations as in the paper's Section 6.

    Features are computed from RUNS for the whole sequence; each predictor is fitted on them
    and the training levels' HUMAN rows, and scored on the held-out levels. Writes, per split,
    OUT/SPLIT/table1.md (the paper's Table 1), table1, folds and predictions tables, the
    Figure 3 box plots, the Figures 4-5 scatter plots, and OUT/report.md linking them all.
    Finished folds are cached, so an interrupted run resumes.
    """
    from ..features import compute_feature_tables
    from ..plots.evaluation import (
        plot_human_vs_predicted,
        plot_mse_boxplots,
        plot_pass_churn_scatter,
    )
    from ..studies.evaluation import evaluate as run_grid
    from ..tables.io import read_human, read_runs, write_table
    from ._progress import quiet

    runs, human = read_runs(runs_path), read_human(human_path)
    present = sorted(runs["agent"].unique())
    if not agents:
        agents = [a for a in ("ppo", "mcts-drl-myopic") if a in present] or present
    feature_sets = feature_sets or ("F16", "F3", "F3P")
    predictor_names = predictor_names or ("baseline", "extended")
    predictors = make_predictors(
        predictor_names,
        extended_seeds=extended_seeds,
        extended_players=extended_players,
        extended_evaluations=extended_evaluations,
        seed=seed,
        bayesian=bayesian,
    )
    features = compute_feature_tables(runs, agents, feature_sets, human=human)
    folder = Path(out)
    cache = Path(cache_dir) if cache_dir else folder / "cache"
    splits = ["cv", "future"] if split == "both" else [split]
    report = [f"# Evaluation of `{runs_path}` against `{human_path}`", ""]
    for name in splits:
        result = run_grid(
            features,
            human,
            predictors,
            split=name,
            n_splits=folds,
            seed=seed,
            last_fit_level=last_fit_level,
            cache_dir=cache,
            progress=not quiet(),
        )
        sub = folder / name
        table = result.table1()
        markdown = result.to_markdown()
        write_table(table, sub / f"table1.{fmt}")
        write_table(result.folds, sub / f"folds.{fmt}")
        write_table(result.predictions, sub / f"predictions.{fmt}")
        (sub / "table1.md").write_text(markdown)
        plot_mse_boxplots(result.folds, sub / "fig3_mse_boxplots.png")
        best = table.sort_values("pass_mse_mean").iloc[0]
        label = f"{best['predictor'].capitalize()}-{best['agent']}-{best['feature_set']}"
        chosen = result.predictions
        chosen = chosen[
            (chosen["predictor"] == best["predictor"])
            & (chosen["agent"] == best["agent"])
            & (chosen["feature_set"] == best["feature_set"])
        ]
        scatter = {"Human": human[human["level"].isin(chosen["level"])], label: chosen}
        plot_pass_churn_scatter(scatter, sub / "fig4_pass_vs_churn.png")
        plot_human_vs_predicted(chosen, sub / "fig5_human_vs_predicted.png", title=label)
        title = "5-fold cross-validation" if name == "cv" else "Future levels"
        report += [f"## {title}", "", markdown, f"Lowest pass-rate MSE: **{label}**.", ""]
        report += [
            f"- [Table 1 ({fmt})]({name}/table1.{fmt}), [folds]({name}/folds.{fmt}), "
            f"[held-out predictions]({name}/predictions.{fmt})",
            "",
        ]
        report += [
            f"![Figure 3]({name}/fig3_mse_boxplots.png)",
            "",
            f"![Figure 4]({name}/fig4_pass_vs_churn.png)",
            "",
            f"![Figure 5]({name}/fig5_human_vs_predicted.png)",
            "",
        ]
        click.echo(f"{title}:\n{markdown}")
    (folder / "report.md").write_text("\n".join(report))
    click.echo(f"Wrote the report to {folder / 'report.md'}.")
