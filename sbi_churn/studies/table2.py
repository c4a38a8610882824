"""The paper's Table 2 from Runs tables: per method and level, the AI pass rate, the average
moves-left ratio and the average cleared-goal percentage (Section 5.1.3), and its Markdown.

The runs themselves are played by :func:`sbi_churn.agents.table2.run_table2`; this module
only reads tables, so :mod:`sbi_churn.studies.reproduction` builds Table 2 from a benchmark
folder without the game or the agents.
"""

from __future__ import annotations

import pandas as pd

from ..tables import add_run_metrics

__all__ = ["LABELS", "METHODS", "hardest_levels", "summarise", "to_markdown"]

#: Table 2's rows, in the paper's order.
METHODS = ("mcts-vanilla", "mcts-drl", "mcts-myopic", "mcts-drl-myopic", "ppo")
LABELS = {
    "mcts-vanilla": "Vanilla MCTS",
    "mcts-drl": "DRL MCTS",
    "mcts-myopic": "Myopic MCTS",
    "mcts-drl-myopic": "DRL-Myopic MCTS",
    "ppo": "DRL (PPO)",
}


def hardest_levels(rates: pd.DataFrame, n: int = 5, column: str = "pass_rate") -> list[int]:
    """The ``n`` levels with the lowest ``column`` (ties: the earlier level), ascending."""
    order = rates.sort_values([column, "level"]).head(n)
    return sorted(int(level) for level in order["level"])


def summarise(runs: pd.DataFrame) -> pd.DataFrame:
    """Per (agent, level): ``pass_rate``, ``moves_left_ratio``, ``goals_cleared_pct`` (means
    over runs), ``runs``, and the fidelity columns the runs state."""
    df = add_run_metrics(runs)
    extras = [
        c for c in ("fidelity", "budget_multiplier", "planning_fidelity", "iterations") if c in df
    ]
    out = df.groupby(["agent", "level"], sort=True).agg(
        pass_rate=("passed", "mean"),
        moves_left_ratio=("moves_left_ratio", "mean"),
        goals_cleared_pct=("goals_cleared_pct", "mean"),
        runs=("run", "size"),
        **{c: (c, "first") for c in extras},
    )
    return out.reset_index()


def to_markdown(summary: pd.DataFrame) -> str:
    """The paper's layout: one row per method; pass rate, moves-left ratio and cleared-goal
    percentage, one column per level each."""
    levels = sorted(summary["level"].unique())
    metrics = [
        ("pass_rate", "Pass rate"),
        ("moves_left_ratio", "Moves left ratio"),
        ("goals_cleared_pct", "Cleared goals"),
    ]
    head = ["Method"] + [f"{label} L{lv}" for _, label in metrics for lv in levels]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for agent in [m for m in METHODS if m in set(summary["agent"])]:
        mine = summary[summary["agent"] == agent].set_index("level")
        cells = [LABELS[agent]]
        for column, _ in metrics:
            cells += [f"{mine.at[lv, column]:.2f}" if lv in mine.index else "" for lv in levels]
        lines.append("| " + " | ".join(cells) + " |")
    notes = []
    for agent in [m for m in METHODS if m in set(summary["agent"])]:
        row = summary[summary["agent"] == agent].iloc[0]
        how = f"{int(row['runs'])} runs per level, game fidelity {row.get('fidelity', 'full')}"
        if "budget_multiplier" in row:
            how += f", move budget {row['budget_multiplier']:g} x the human limit"
        if agent.startswith("mcts"):
            how += (
                f", {int(row['iterations'])} iterations per move, planning fidelity "
                f"{row['planning_fidelity']}"
            )
        notes.append(f"- {LABELS[agent]}: {how}.")
    return "\n".join([*lines, "", *notes]) + "\n"
