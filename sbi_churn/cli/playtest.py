"""``sbi-churn playtest``: let an AI player play levels many times and write a Runs table."""

from __future__ import annotations

import click

from ._options import (
    FILE,
    backend_options,
    checkpoint_option,
    count_option,
    fidelity_option,
    iterations_option,
    levels_folder_option,
    levels_option,
    planning_fidelity_option,
)
from ._progress import quiet

AGENT_NAMES = [
    "ppo",
    "mcts-vanilla",
    "mcts-drl",
    "mcts-myopic",
    "mcts-drl-myopic",
    "random",
    "greedy",
]


@click.command()
@click.option("--agent", type=click.Choice(AGENT_NAMES), required=True, help="Which AI player.")
@levels_option("Levels, e.g. 1-168 or 3,7-9.", default="1-168")
@count_option("--runs", default=20, help="Runs per level (the paper: 1000 PPO, 20 MCTS).")
@click.option(
    "--out",
    type=FILE,
    required=True,
    help="Runs table to write (.csv or .parquet); finished chunks go to OUT.parts/.",
)
@checkpoint_option(
    required=False, help="PPO checkpoint folder (for ppo and the DRL MCTS variants)."
)
@backend_options()
@count_option(
    "--chunk-size",
    default=None,
    help="Runs per task and per saved part (default 5 for MCTS, 50 otherwise).",
)
@click.option(
    "--move-multiplier",
    type=float,
    default=None,
    help="Move budget as a multiple of the human limit (default 4 for ppo, else 1).",
)
@levels_folder_option()
@fidelity_option(help="Physics fidelity of the played game.")
@planning_fidelity_option()
@iterations_option()
def playtest(
    agent,
    levels,
    runs,
    out,
    checkpoint,
    workers,
    backend,
    address,
    chunk_size,
    move_multiplier,
    levels_folder,
    fidelity,
    planning_fidelity,
    iterations,
) -> None:
    """Play LEVELS RUNS times each with AGENT and write the Runs table to OUT.

    Resumable: rerun the same command after a crash or Ctrl-C and only missing runs are
    played. Seeds depend only on (level, agent, run), so the table does not depend on the
    number of workers or the backend.
    """
    from sbi_churn.agents.players import AGENTS

    from ..tables.errors import require

    if agent in AGENTS and AGENTS[agent].needs_checkpoint:
        # torch first: the agents extra brings the game too, so one install fixes both.
        require("torch", "agents", f"The {agent} player")
    require("pymunk", "game", "Playtesting")
    require("gymnasium", "game", "Playtesting")
    from sbi_churn.agents.players import AgentSpec
    from sbi_churn.agents.runner import parse_levels
    from sbi_churn.agents.runner import playtest as run_playtest

    spec = AgentSpec(
        name=agent,
        checkpoint=checkpoint,
        move_budget_multiplier=move_multiplier,
        fidelity=fidelity,
        levels_folder=levels_folder,
        planning_fidelity=planning_fidelity,
        mcts={"iterations": iterations} if iterations else {},
    )
    table = run_playtest(
        spec,
        parse_levels(levels),
        runs,
        out,
        workers=workers,
        backend=backend,
        address=address,
        chunk_size=chunk_size,
        progress=not quiet(),
    )
    click.echo(
        f"{out}: {len(table)} runs of {agent} on {table['level'].nunique()} levels, "
        f"pass rate {table['passed'].mean():.3f}."
    )
