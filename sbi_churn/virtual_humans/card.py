"""The data card of the bundled virtual-human benchmark, written from the files themselves.

Every figure on the card is computed here from the benchmark folder, so the card cannot drift
from the data: re-run ``sbi-churn benchmark card`` after any step.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from ..tables import validate_human
from ..tables.errors import SbiChurnError

__all__ = ["write_data_card"]

REGENERATE = """\
sbi-churn ladder generate                    # the committed ladder (env/levels/), seed 20211018
sbi-churn benchmark curves --episodes 20     # human-like play on 9 skills per level (resumable)
sbi-churn benchmark cohort                   # 95 266 players through the ladder -> human.csv
sbi-churn train-ppo ...                      # the PPO player (see the runs section)
sbi-churn playtest --agent ppo --checkpoint agents/checkpoints/ppo_ladder --runs 200 \\
    --chunk-size 25 --out sbi_churn/data/benchmark/runs_ppo.parquet
sbi-churn playtest --agent mcts-drl-myopic --checkpoint agents/checkpoints/ppo_ladder \\
    --runs 10 --iterations 25 --workers 2 \\
    --out sbi_churn/data/benchmark/runs_mcts-drl-myopic.parquet
sbi-churn features sbi_churn/data/benchmark/runs_ppo.parquet \\
    sbi_churn/data/benchmark/runs_mcts-drl-myopic.parquet \\
    --human sbi_churn/data/benchmark/human.csv --out sbi_churn/data/benchmark/features
sbi-churn table2 --checkpoint agents/checkpoints/ppo_ladder \\
    --human sbi_churn/data/benchmark/human.csv --mcts-runs 10 \\
    --iterations 25 --workers 2 --out benchmarks/results/table2
cp benchmarks/results/table2/runs_mcts-hardest.parquet sbi_churn/data/benchmark/
sbi-churn benchmark card                     # this card and its figure
"""


def _json(path: Path) -> dict | None:
    return json.loads(path.read_text()) if path.is_file() else None


def _settings_table(settings: dict) -> list[str]:
    rows = ["| setting | value |", "|---|---|"]
    for key, value in settings.items():
        if isinstance(value, dict):
            value = ", ".join(f"{k}={v}" for k, v in value.items())
        elif isinstance(value, list | tuple):
            value = ", ".join(str(v) for v in value)
        rows.append(f"| `{key}` | {value} |")
    return rows


def _runs_section(folder: Path) -> list[str]:
    lines = ["## AI runs", ""]
    files = sorted(folder.glob("runs_*.parquet")) + sorted(folder.glob("runs_*.csv"))
    if not files:
        return [*lines, "No Runs tables are bundled yet.", ""]
    lines += [
        "| file | agent | levels | runs per level (min–max) | median move budget | search |",
        "|---|---|---|---|---|---|",
    ]
    for path in files:
        runs = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
        for agent, part in runs.groupby("agent"):
            per_level = part.groupby("level").size()
            lines.append(
                f"| `{path.name}` | {agent} | {per_level.size} | "
                f"{per_level.min()}–{per_level.max()} | {_budget(part)} | {_search(part)} |"
            )
    return [*lines, ""]


def _features_section(folder: Path) -> list[str]:
    """The bundled Features tables (``features/``, from ``sbi-churn features``), if any."""
    files = sorted((folder / "features").glob("features_*.csv"))
    if not files:
        return []
    lines = [
        "## Features",
        "",
        "Per-level features of the runs above (`features/`, written by `sbi-churn features`; "
        "the MCTS agent's F3P takes its best-run features from the PPO runs, the paper's "
        "combination). `features/features.md` also has the paper's Figure 2: the Spearman "
        "correlation of best-run features with the human pass rate.",
        "",
        "| file | levels | feature columns |",
        "|---|---|---|",
    ]
    for path in files:
        table = pd.read_csv(path)
        columns = ", ".join(f"`{c}`" for c in table.columns if c != "level")
        lines.append(f"| `features/{path.name}` | {len(table)} | {columns} |")
    return [*lines, ""]


def _search(runs: pd.DataFrame) -> str:
    """An MCTS agent's budget: iterations per move (the paper's is 200) and planning fidelity."""
    if "iterations" not in runs or runs["iterations"].isna().all():
        return "—"
    iterations = " / ".join(f"{int(i)}" for i in sorted(runs["iterations"].dropna().unique()))
    text = f"{iterations} iterations per move"
    if "planning_fidelity" in runs:
        text += (
            f", planning fidelity {' / '.join(sorted(runs['planning_fidelity'].dropna().unique()))}"
        )
    return text


def _budget(runs: pd.DataFrame) -> str:
    """The median move budget of one agent's runs, with its multiple of the human move limit.

    ``budget_multiplier`` (written by ``sbi-churn playtest``) is the budget over the level's
    human move limit; a Runs table from elsewhere may not have it, and then only moves are shown.
    """
    text = f"{runs['move_budget'].median():.0f} moves"
    if "budget_multiplier" in runs:
        multipliers = sorted(runs["budget_multiplier"].unique())
        text += f" ({' / '.join(f'{m:g}' for m in multipliers)} × the human move limit)"
    return text


def write_data_card(folder: str | Path, *, figure: bool = True) -> Path:
    """Write ``README.md`` (and ``figure1_pass_vs_churn.png``) into the benchmark folder."""
    folder = Path(folder)
    human_path = folder / "human.csv"
    if not human_path.is_file():
        raise SbiChurnError(f"{human_path}: no Human table yet; run `sbi-churn benchmark cohort`.")
    human = validate_human(pd.read_csv(human_path), source=str(human_path))
    attempts = pd.read_csv(folder / "cohort_attempts.csv")
    curve_settings = _json(folder / "skill_curves_settings.json") or {}
    cohort_config = _json(folder / "cohort_config.json") or {}

    pass_q = np.quantile(human["pass_rate"], [0.05, 0.5, 0.95])
    churn_q = np.quantile(human["churn_rate"], [0.05, 0.5, 0.95])
    hardest = human.nsmallest(5, "pass_rate")["level"].sort_values().tolist()
    quits = attempts[["quit_frustration", "quit_boredom", "quit_background", "quit_gave_up"]].sum()
    quit_share = (quits / quits.sum() * 100).round(1)
    n_plays = len(list((folder / "skill_plays").glob("plays_level_*.csv")))

    if figure:
        from ..plots.evaluation import plot_pass_churn_scatter

        plot_pass_churn_scatter(
            {"Virtual humans": human},
            folder / "figure1_pass_vs_churn.png",
            n_groups=min(4, len(human)),
        )

    lines = [
        "# The virtual-human benchmark — data card",
        "",
        "**This is a virtual-human benchmark, not human data.** Its Human table comes from "
        "simulated players playing our open blast puzzle game; it stands in for the private "
        "telemetry of the paper (Roohi et al. 2021) so that predictors can be compared openly.",
        "",
        "## How it was made",
        "",
        "1. **Levels**: the committed 168-level ladder (`env/levels/`, generator seed 20211018).",
        "2. **Human-like players** (`sbi_churn.agents.human_like`) play every level at the "
        "human move limit with a bounded-rational policy unlike the AI agents: a softmax over "
        "the visible value of each move (goal bubbles, obstacles, group size, boosters) whose "
        "temperature falls with skill; no search.",
        f"3. **Skill curves** (`sbi_churn.agents.skill_curves`): {n_plays} levels played "
        f"{curve_settings.get('episodes', '?')} times at each of "
        f"{len(curve_settings.get('skills', [])) or '?'} skills "
        f"(fidelity `{curve_settings.get('fidelity', '?')}`, seed "
        f"{curve_settings.get('seed', '?')}); pass probability per attempt made monotone in "
        "skill by isotonic regression.",
        f"4. **Cohort** (`sbi_churn.virtual_humans.cohort`): {cohort_config.get('n_players', '?')} "
        "players with frustration that builds over failures and across levels, boredom on too-"
        "easy levels, a background hazard and slow learning (settings below).",
        "",
        "## The Human table (`human.csv`)",
        "",
        f"- {len(human)} levels; {int(human['players'].iat[0])} players start, "
        f"{int(human['players'].iat[-1])} try level {int(human['level'].iat[-1])}.",
        f"- pass rate: 5 % / 50 % / 95 % quantiles {pass_q[0]:.3f} / {pass_q[1]:.3f} / "
        f"{pass_q[2]:.3f} (range {human['pass_rate'].min():.3f}–{human['pass_rate'].max():.3f}).",
        f"- churn rate: 5 % / 50 % / 95 % quantiles {churn_q[0] * 100:.2f} % / "
        f"{churn_q[1] * 100:.2f} % / {churn_q[2] * 100:.2f} % (range "
        f"{human['churn_rate'].min() * 100:.2f} %–{human['churn_rate'].max() * 100:.2f} %).",
        f"- the five hardest levels (lowest pass rate): {', '.join(map(str, hardest))}.",
        f"- why players quit: frustration {quit_share['quit_frustration']} %, boredom "
        f"{quit_share['quit_boredom']} %, background {quit_share['quit_background']} %, gave up "
        f"after the attempt cap {quit_share['quit_gave_up']} %.",
        "",
        "![pass versus churn by level](figure1_pass_vs_churn.png)",
        "",
        *_runs_section(folder),
        *_features_section(folder),
        "## Settings",
        "",
        "Skill curves:",
        "",
        *_settings_table(curve_settings),
        "",
        "Cohort:",
        "",
        *_settings_table(cohort_config),
        "",
        "## Regenerate",
        "",
        "```bash",
        REGENERATE.rstrip(),
        "```",
        "",
    ]
    path = folder / "README.md"
    path.write_text("\n".join(lines))
    return path
