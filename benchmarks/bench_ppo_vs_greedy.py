"""PPO against the goal-greedy policy: pass rate per level band, same move budget.

Issue 5 asks that the trained PPO checkpoint pass clearly more ladder levels within 4 x the
human moves than the goal-greedy policy. Both Runs tables are played with ``sbi-churn
playtest`` at 4 x the human move limit, full fidelity, 25 runs per level::

    sbi-churn playtest --agent ppo --checkpoint agents/checkpoints/ppo_ladder --runs 25 \\
        --out sbi_churn/data/benchmark/runs_ppo.parquet          # committed
    sbi-churn playtest --agent greedy --move-multiplier 4 --runs 25 \\
        --out runs_greedy.parquet

and this script prints, per band of 28 levels (1-28, 29-56, ...) and overall: each agent's
pass rate with its binomial standard error, the difference PPO - greedy with its standard
error (runs are independent across agents), and how many levels each passes more often.
Levels are weighted equally (every level has the same number of runs in both tables).

    python benchmarks/bench_ppo_vs_greedy.py --greedy runs_greedy.parquet [MORE.parquet ...] \\
        [--ppo sbi_churn/data/benchmark/runs_ppo.parquet] [--band 28]
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from sbi_churn.benchmark import BUNDLED_DIR
from sbi_churn.io import read_runs

AGENTS = ("ppo", "greedy")


def per_level(runs: pd.DataFrame) -> pd.DataFrame:
    """Pass rate and run count per level, ``(levels, [rate, n])``."""
    g = runs.groupby("level")["passed"]
    return pd.DataFrame({"rate": g.mean(), "n": g.size()})


def compare(ppo: pd.DataFrame, greedy: pd.DataFrame, band: int) -> pd.DataFrame:
    """One row per band (and ``all``): pass rates, their standard errors and the difference.

    The standard error of a band's rate is ``sqrt(p (1 - p) / N)`` over its ``N`` runs; of the
    difference, the two errors added in quadrature. ``levels_ppo_better`` /
    ``levels_greedy_better``: levels where one agent's pass rate is strictly higher."""
    a, b = per_level(ppo), per_level(greedy)
    levels = a.index.intersection(b.index)
    if len(levels) == 0:
        raise SystemExit("the two Runs tables share no level")
    a, b = a.loc[levels], b.loc[levels]
    bands = ((levels - 1) // band).to_numpy()
    rows = []
    for key in [*np.unique(bands), "all"]:
        sel = np.ones(len(levels), bool) if key == "all" else bands == key
        lv = levels[sel]
        row = {"band": "all" if key == "all" else f"{lv.min()}-{lv.max()}", "levels": len(lv)}
        for name, t in zip(AGENTS, (a, b), strict=True):
            n = t.loc[lv, "n"].sum()
            p = float((t.loc[lv, "rate"] * t.loc[lv, "n"]).sum() / n)
            row[f"{name}_pass"], row[f"{name}_se"], row[f"{name}_runs"] = (
                p,
                np.sqrt(p * (1 - p) / n),
                int(n),
            )
        row["diff"] = row["ppo_pass"] - row["greedy_pass"]
        row["diff_se"] = float(np.hypot(row["ppo_se"], row["greedy_se"]))
        row["levels_ppo_better"] = int((a.loc[lv, "rate"] > b.loc[lv, "rate"]).sum())
        row["levels_greedy_better"] = int((a.loc[lv, "rate"] < b.loc[lv, "rate"]).sum())
        rows.append(row)
    return pd.DataFrame(rows)


def _budget(runs: pd.DataFrame) -> str:
    mult = runs["budget_multiplier"].unique() if "budget_multiplier" in runs else ["?"]
    return "/".join(f"{m:g}" if isinstance(m, float) else str(m) for m in mult)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ppo", default=str(BUNDLED_DIR / "runs_ppo.parquet"))
    parser.add_argument(
        "--greedy", required=True, nargs="+", help="goal-greedy Runs table(s), joined"
    )
    parser.add_argument("--band", type=int, default=28)
    args = parser.parse_args()
    ppo = read_runs(args.ppo)
    greedy = pd.concat([read_runs(path) for path in args.greedy], ignore_index=True)
    # Tables played in parts may overlap; a run's seed depends only on (level, agent, run), so
    # a run played twice is the same row twice.
    greedy = greedy.drop_duplicates(["agent", "level", "run"], ignore_index=True)
    table = compare(ppo, greedy, args.band)
    print(
        f"pass rate per level band, PPO ({len(ppo)} runs, budget x{_budget(ppo)}) against "
        f"goal-greedy ({len(greedy)} runs, budget x{_budget(greedy)}); +- one standard error"
    )
    print(f"{'band':>8s} {'ppo':>14s} {'greedy':>14s} {'ppo - greedy':>15s}  levels better")
    for r in table.itertuples():
        print(
            f"{r.band:>8s} {r.ppo_pass:7.3f} +-{r.ppo_se:5.3f} {r.greedy_pass:7.3f} +-"
            f"{r.greedy_se:5.3f} {r.diff:+8.3f} +-{r.diff_se:5.3f}  ppo {r.levels_ppo_better:3d}"
            f" / greedy {r.levels_greedy_better:3d} of {r.levels}"
        )


if __name__ == "__main__":
    main()
