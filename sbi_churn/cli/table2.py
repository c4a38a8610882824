"""``sbi-churn table2``: the four MCTS variants and PPO on the five hardest levels."""

from __future__ import annotations

import click

from ._extras import require_agents
from ._options import (
    FILE,
    backend_options,
    checkpoint_option,
    count_option,
    iterations_option,
    levels_folder_option,
    levels_option,
    out_option,
    planning_fidelity_option,
)
from ._progress import quiet


@click.command()
@checkpoint_option(required=False, help="PPO checkpoint folder (PPO and the DRL MCTS variants).")
@out_option("Folder for the Runs tables, table2.csv and table2.md.")
@click.option(
    "--human",
    type=FILE,
    default=None,
    help="Human table: the hardest levels are those with the lowest pass rate.",
)
@levels_option("Use these levels instead, e.g. 116,120,130.")
@count_option("--mcts-runs", default=20)
@count_option("--ppo-runs", default=100)
@click.option(
    "--ppo-move-multiplier",
    type=click.FloatRange(min=1.0),
    default=None,
    help="PPO's move budget over the human limit (default the paper's 4); 1 plays it at the "
    "human limit like the MCTS rows.",
)
@count_option(
    "--greedy-runs",
    default=10,
    help="Goal-greedy runs per level to rank levels when no Human table is given.",
)
@iterations_option()
@planning_fidelity_option()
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
    require_agents("The Table 2 experiment")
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
