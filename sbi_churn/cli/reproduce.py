"""``sbi-churn reproduce``: the paper's Table 1, Figures 2-5 and Table 2 on a benchmark folder."""

from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

import click

from ._options import (
    FILE,
    FOLDER,
    extended_options,
    folds_option,
    grid_options,
    out_option,
    sampler_options,
)
from .benchmark import DEFAULT_DIR


@click.command()
@click.option(
    "--benchmark",
    "folder",
    type=FOLDER,
    default=str(DEFAULT_DIR),
    show_default=True,
    help="Folder with human.csv, runs_ppo.parquet, runs_mcts-drl-myopic.parquet and, for "
    "Table 2, runs_mcts-hardest.parquet.",
)
@out_option(
    "Output folder; finished fits are cached in OUT/cache and reused on reruns.",
    default="reproduction-output",
)
@folds_option()
@sampler_options(warmup=500, draws=500)
@click.option(
    "--skip-bayesian", is_flag=True, help="Only the paper's 12 configurations, no NUTS fits."
)
@click.option(
    "--bayesian-agent",
    type=click.Choice(["mcts-drl-myopic", "ppo"]),
    default="mcts-drl-myopic",
    show_default=True,
    help="Whose features the Bayesian model gets (with each feature set).",
)
@click.option(
    "--bayesian-feature-sets",
    default="F16,F3,F3P",
    show_default=True,
    help="Which feature sets the Bayesian model is cross-validated with, comma-separated "
    "(each costs --folds NUTS fits).",
)
@grid_options()
@extended_options()
@click.option(
    "--docs-page",
    type=FILE,
    default=None,
    help="Also fill this Markdown page's reproduce:begin/end section (e.g. docs/results.md) "
    "and copy the figures beside it.",
)
def reproduce(
    folder,
    out,
    folds,
    sampler,
    skip_bayesian,
    bayesian_agent,
    bayesian_feature_sets,
    grid,
    extended_seeds,
    extended_players,
    extended_evaluations,
    docs_page,
) -> None:
    """Reproduce the paper's Sections 5-6 on the benchmark and say which findings hold.

    Table 1 for the 12 configurations ({Baseline, Extended} x {DRL, MCTS} x {F16, F3, F3P})
    plus the Bayesian model with each feature set, cross-validated over levels (--folds); the
    Figure 2 correlation curves, Figure 3 box plots, Figures 4-5 scatter plots and Table 2;
    OUT/reproduction.md links them all beside the paper's numbers. --seed seeds the folds, the
    extended predictor and NUTS. Resumable: stop it with Ctrl-C and run it again.
    """
    from ..reports.reproduction import check_docs_page, write_outputs
    from ..studies.reproduction import ReproductionSettings
    from ..studies.reproduction import reproduce as run

    settings = ReproductionSettings(
        folds=folds,
        seed=sampler.seed,
        skip_bayesian=skip_bayesian,
        bayesian_agent=bayesian_agent,
        bayesian_feature_sets=tuple(
            fs.strip() for fs in bayesian_feature_sets.split(",") if fs.strip()
        ),
        sampler=sampler,
        grid=grid,
        extended_seeds=extended_seeds,
        extended_players=extended_players,
        extended_evaluations=extended_evaluations,
    )
    if docs_page:
        check_docs_page(docs_page)  # before hours of fits, not after
    start = time.perf_counter()
    try:
        result = run(folder, out, settings)
    except KeyboardInterrupt:
        cache = Path(out) / "cache"
        done = sum(1 for _ in cache.glob("*/*.json")) if cache.is_dir() else 0
        click.echo(f"\nInterrupted; {done} finished fits are kept in {cache}. Rerun to resume.")
        sys.exit(130)
    wall = time.perf_counter() - start
    command = "sbi-churn " + shlex.join(sys.argv[1:]) if sys.argv[1:2] == ["reproduce"] else None
    report = write_outputs(result, out, docs_page=docs_page, command=command, wall_s=wall)
    click.echo("")
    for finding in result.findings:
        click.echo(f"{finding.verdict:>13}: {finding.claim}")
    done = f"{result.fits_run} fits run, {result.fits_reused} reused"
    click.echo(f"\nWrote {report} ({done}; {wall:.0f} s).")
    if docs_page:
        click.echo(f"Updated {docs_page}.")
