"""``sbi-churn features RUNS... --out DIR``: per-level features of every agent and feature set."""

from __future__ import annotations

from pathlib import Path

import click

from ._options import (
    FILE,
    agents_option,
    feature_sets_option,
    format_option,
    human_option,
    n_levels_option,
    out_option,
)


def _best_runs_option(flag: str, default: float, feature: str):
    """``flag``: the fraction of best runs over which F3P takes its ``feature`` mean."""
    return click.option(
        flag,
        type=click.FloatRange(0, 1, min_open=True),
        default=default,
        show_default=True,
        help=f"F3P: fraction of best runs for the {feature} mean.",
    )


@click.command()
@click.argument("runs_paths", metavar="RUNS...", nargs=-1, required=True, type=FILE)
@out_option("Folder for the outputs.")
@agents_option("Agent (repeatable; default: all in the runs).")
@feature_sets_option()
@human_option(
    "Human table: checks every level with telemetry has runs, and adds the Figure 2 "
    "best-run correlation table and plot."
)
@n_levels_option("Length of the level sequence (default: the highest level with runs).")
@_best_runs_option("--moves-left-best", 0.15, "moves-left")
@_best_runs_option("--goals-best", 0.05, "cleared-goals")
@click.option(
    "--best-run-agent",
    default="auto",
    show_default=True,
    help="F3P: whose runs give the best-run features: 'auto' (ppo for MCTS agents, the paper's "
    "combination), 'self', or an agent name.",
)
@click.option(
    "--correlation-agent",
    default="ppo",
    show_default=True,
    help="Agent of the Figure 2 correlation (with --human).",
)
@format_option()
def features(
    runs_paths: tuple[str, ...],
    out: str,
    agents: tuple[str, ...],
    feature_sets: tuple[str, ...],
    human_path: str | None,
    n_levels: int | None,
    moves_left_best: float,
    goals_best: float,
    best_run_agent: str,
    correlation_agent: str,
    fmt: str,
) -> None:
    """Compute F16/F20/F3/F3P features per level from Runs tables (CSV or Parquet).

    Several RUNS files are read as one table (e.g. the MCTS runs and the PPO runs that give
    F3P its best-run features). Writes one Features table per (agent, feature set) as
    OUT/features_AGENT_SET.csv and a short Markdown report OUT/features.md that links them.
    With --human, also the Spearman correlation of best-run F3 features with the human pass
    rate (the paper's Figure 2), as a table and a PNG.
    """
    import pandas as pd

    from ..features import compute_features
    from ..features.correlation import best_run_correlation
    from ..tables.io import read_human, read_runs, write_table
    from ._progress import progress_bar

    tables = [read_runs(p, n_levels=n_levels) for p in runs_paths]
    runs = pd.concat(tables, ignore_index=True) if len(tables) > 1 else tables[0]
    runs.attrs["source"] = " + ".join(runs_paths)  # errors about the runs name their files
    human = read_human(human_path) if human_path else None
    agents = agents or tuple(sorted(runs["agent"].unique()))
    feature_sets = feature_sets or ("F16", "F3", "F3P")
    best = None if best_run_agent == "self" else best_run_agent
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    lines = [f"# Features of {', '.join(f'`{p}`' for p in runs_paths)}", ""]
    lines += ["| agent | feature set | levels | columns | file |", "|---|---|---|---|---|"]
    jobs = [(a, fs) for a in agents for fs in feature_sets]
    for agent, fs in progress_bar(jobs, desc="features", unit="table", disable=len(jobs) < 4):
        table = compute_features(
            runs,
            agent,
            fs,
            moves_left_best_fraction=moves_left_best,
            goals_best_fraction=goals_best,
            best_run_agent=best,
            n_levels=n_levels,
            human=human,
        )
        name = f"features_{agent}_{fs}.{fmt}"
        write_table(table, folder / name)
        lines.append(f"| {agent} | {fs} | {len(table)} | {table.shape[1] - 1} | [{name}]({name}) |")
    click.echo(f"Wrote {len(jobs)} feature tables to {folder}.")
    if human is not None:
        from ..plots.correlation import plot_best_run_correlation

        table = best_run_correlation(runs, human, correlation_agent)
        write_table(table, folder / f"best_run_correlation.{fmt}")
        plot_best_run_correlation(table, folder / "best_run_correlation.png")
        defined = table.dropna(subset=["spearman_rho"])
        best_rows = defined.loc[defined.groupby("feature")["spearman_rho"].idxmax()]
        lines += ["", f"## Best-run correlation ({correlation_agent}, paper Figure 2)", ""]
        lines += ["| feature | best percentage | Spearman ρ |", "|---|---|---|"]
        for _, row in best_rows.iterrows():
            lines.append(
                f"| {row['feature']} | {row['best_run_pct']:g} % | {row['spearman_rho']:.3f} |"
            )
        lines += ["", "![best-run correlation](best_run_correlation.png)"]
        click.echo(f"Wrote the best-run correlation table and plot to {folder}.")
    (folder / "features.md").write_text("\n".join(lines) + "\n")
