"""The paper's Table 2: the four MCTS variants and PPO on the five hardest levels.

For each method and level: the AI pass rate, the average moves-left ratio and the average
cleared-goal percentage (Section 5.1.3). The hardest levels are those with the lowest human
pass rate when a Human table is given (the virtual-human benchmark, or a studio's telemetry);
otherwise, until one exists, the five with the lowest goal-greedy pass rate, measured by
playing goal-greedy on every level (saved and resumed like any playtest).

Every run is an ordinary playtest (:func:`~sbi_churn.agents.runner.playtest`) written under the
output folder, so the command resumes where it stopped and its Runs tables feed the features.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from sbi_churn.studies.reproduction import HARDEST_FILE
from sbi_churn.studies.table2 import METHODS, hardest_levels, summarise, to_markdown
from sbi_churn.tables.io import write_table

from .players import AGENTS, AgentSpec
from .runner import playtest

__all__ = ["run_table2"]


def run_table2(
    out: str | Path,
    checkpoint: str | None,
    human: pd.DataFrame | None = None,
    levels: list[int] | None = None,
    mcts_runs: int = 20,
    ppo_runs: int = 100,
    greedy_runs: int = 10,
    workers: int = 1,
    backend: str = "local",
    address: str | None = None,
    iterations: int | None = None,
    planning_fidelity: str = "planning",
    ppo_move_multiplier: float | None = None,
    methods=METHODS,
    levels_folder: str | None = None,
    progress: bool = True,
) -> tuple[pd.DataFrame, str]:
    """Play Table 2's experiment; write ``table2.csv``, ``table2.md`` and the Runs of every
    method together as ``runs_mcts-hardest.parquet`` (the file ``sbi-churn reproduce`` reads
    from a benchmark folder) under ``out``.

    ``levels`` fixes the levels; else the five hardest by ``human`` pass rate; else by
    goal-greedy pass rate over ``greedy_runs`` runs of every ladder level.
    ``ppo_move_multiplier`` is PPO's move budget over the human limit (default the paper's 4;
    1 compares it with the MCTS rows, which play at the human limit).
    """
    # Every row's player first: a method that needs the missing checkpoint, or an unknown
    # one, is refused before minutes of play of the rows before it.
    specs = [
        AgentSpec(
            method,
            checkpoint=checkpoint if AGENTS[method].needs_checkpoint else None,
            planning_fidelity=planning_fidelity,
            levels_folder=levels_folder,
            mcts={"iterations": iterations} if iterations else {},
            move_budget_multiplier=ppo_move_multiplier if method == "ppo" else None,
        )
        for method in methods
    ]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    common = dict(workers=workers, backend=backend, address=address, progress=progress)
    if levels is None:
        if human is not None:
            levels = hardest_levels(human)
        else:
            from sbi_churn.env import N_LEVELS

            greedy = playtest(
                AgentSpec("greedy", levels_folder=levels_folder),
                range(1, N_LEVELS + 1),
                greedy_runs,
                out / "runs_greedy.csv",
                **common,
            )
            rates = greedy.groupby("level")["passed"].mean().rename("pass_rate").reset_index()
            levels = hardest_levels(rates)
    tables = []
    for spec in specs:
        runs = ppo_runs if spec.name == "ppo" else mcts_runs
        tables.append(playtest(spec, levels, runs, out / f"runs_{spec.name}.csv", **common))
    runs = pd.concat(tables, ignore_index=True)
    write_table(runs, out / HARDEST_FILE)
    summary = summarise(runs)
    summary.to_csv(out / "table2.csv", index=False)
    markdown = to_markdown(summary)
    (out / "table2.md").write_text(markdown)
    return summary, markdown
