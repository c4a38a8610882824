"""``sbi-churn validate PATH``: check a table against its contract."""

from __future__ import annotations

import click

from ..tables.io import read_table
from ._options import n_levels_option


@click.command()
@click.argument("path", type=click.Path(dir_okay=False))
@click.option(
    "--kind",
    type=click.Choice(["runs", "human", "features"]),
    default=None,
    help="Table kind; detected from the columns when omitted.",
)
@n_levels_option("Length of the level sequence; levels beyond it are errors.")
def validate(path: str, kind: str | None, n_levels: int | None) -> None:
    """Check a Runs, Human or Features table (CSV or Parquet) against its contract.

    Exits 0 and prints a one-line summary when the table is valid; otherwise prints what is
    wrong, where (file, row, level, column) and what was expected, and exits 1.
    """
    kind, table = read_table(path, kind, n_levels=n_levels)
    levels = table["level"].nunique()
    click.echo(f"{path}: valid {kind} table, {len(table)} rows, {levels} levels.")
