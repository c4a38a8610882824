"""``sbi-churn table2``: the four MCTS variants and PPO on the five hardest levels."""

from __future__ import annotations

import click

from ._options import (
    backend_options,
    checkpoint_option,
    fidelity_option,
    iterations_option,
    levels_folder_option,
)
from ._progress import quiet


@click.command()
@checkpoint_option(required=True, help="PPO checkpoint folder (PPO and the DRL MCTS variants).")
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    required=True,
    help="Folder for the Runs tables, table2.csv and table2.md.",
)
@click.option(
    "--human",
    type=click.Path(dir_okay=False),
    default=None,
    help="Human table: the hardest levels are those with the lowest pass rate.",
)
@click.option("--levels", default=None, help="Use these levels instead, e.g. 116,120,130.")
@click.option("--mcts-runs", type=click.IntRange(min=1), default=20, show_default=True)
@click.option("--ppo-runs", type=click.IntRange(min=1), default=100, show_default=True)
@click.option(
    "--ppo-move-multiplier",
    type=click.FloatRange(min=1.0),
    default=None,
    help="PPO's move budget over the human limit (default the paper's 4); 1 plays it at the "
    "human limit like the MCTS rows.",
)
@click.option(
    "--greedy-runs",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Goal-greedy runs per level to rank levels when no Human table is given.",
)
@iterations_option()
@fidelity_option(
    "--planning-fidelity", default="planning", help="Physics fidelity of the MCTS simulator."
)
@backend_options()
@levels_folder_option()
@click.option(
    "--methods",
    default="mcts-vanilla,mcts-drl,mcts-myopic,mcts-drl-myopic,ppo",
    show_default=True,
    help="Table rows to play (comma-separated agent names).",
)
def table2(
    checkpoint,
    out,
    human,
    levels,
    mcts_runs,
    ppo_runs,
    ppo_move_multiplier,
    greedy_runs,
    iterations,
    planning_fidelity,
    workers,
    backend,
    address,
    levels_folder,
    methods,
) -> None:
    """Play the paper's Table 2 experiment and write it as Markdown and CSV (resumable)."""
    from ..tables.errors import require

    # torch first: the agents extra brings the game too, so one install fixes both.
    require("torch", "agents", "The Table 2 experiment")
    require("pymunk", "game", "The Table 2 experiment")
    from sbi_churn.agents.runner import parse_levels
    from sbi_churn.agents.table2 import run_table2
    from sbi_churn.tables.io import read_human

    _, markdown = run_table2(
        out,
        checkpoint,
        human=read_human(human) if human else None,
        levels=parse_levels(levels) if levels else None,
        mcts_runs=mcts_runs,
        ppo_runs=ppo_runs,
        ppo_move_multiplier=ppo_move_multiplier,
        greedy_runs=greedy_runs,
        workers=workers,
        backend=backend,
        address=address,
        iterations=iterations,
        planning_fidelity=planning_fidelity,
        levels_folder=levels_folder,
        methods=tuple(m.strip() for m in methods.split(",") if m.strip()),
        progress=not quiet(),
    )
    click.echo(markdown)
