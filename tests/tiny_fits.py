"""A tiny ``sbi-churn fit`` of a simulated sequence, for the tests of stored fits and the CLI."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from click.testing import CliRunner, Result

from sbi_churn.cli import main

#: Levels of the simulated sequence, and how many of them have telemetry.
N_LEVELS, N_TELEMETRY = 10, 8


def tiny_fit(
    root: Path, *, chains: int, draws: int, grid: tuple[int, int]
) -> tuple[pd.DataFrame, Result]:
    """Simulate :data:`N_LEVELS` levels into ``root`` (``features.csv``, ``human.csv`` of the
    first :data:`N_TELEMETRY`) and fit them into ``root / "fit"`` with ``chains`` chains of
    ``draws`` warm-up and ``draws`` draws on a ``grid`` (skill nodes, failures) type grid.
    Returns the features and the command's result, checked to have succeeded."""
    from sbi_churn.population.bayes_model import simulate_dataset
    from sbi_churn.tables.io import write_table

    features, human, _ = simulate_dataset(N_LEVELS, 2, seed=3)
    write_table(features, root / "features.csv")
    write_table(human[human["level"] <= N_TELEMETRY], root / "human.csv")
    args = ["fit", "--features", str(root / "features.csv"), "--human", str(root / "human.csv")]
    args += ["--out", str(root / "fit"), "--chains", str(chains)]
    args += ["--warmup", str(draws), "--draws", str(draws)]
    args += ["--grid-skill", str(grid[0]), "--grid-failures", str(grid[1])]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    return features, result
