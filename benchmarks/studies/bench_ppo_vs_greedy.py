"""PPO against the goal-greedy policy: pass rate and moves-left ratio per level band, same budget.

Issue 5 asks that the trained PPO checkpoint pass clearly more ladder levels within 4 x the
human moves than the goal-greedy policy. Both Runs tables are played with ``sbi-churn
playtest``, full fidelity, at the same move budget::

    sbi-churn playtest --agent ppo --checkpoint agents/checkpoints/ppo_ladder --runs 25 \\
        --out sbi_churn/data/benchmark/runs_ppo.parquet          # committed, 4 x the moves
    sbi-churn playtest --agent greedy --move-multiplier 4 --runs 10 \\
        --out benchmarks/results/runs_greedy_x4.parquet          # committed

(``--move-multiplier 1`` for both compares them at the human move limit, where the goal-greedy
policy does not pass everything). This script prints, per band of 28 levels (1-28, 29-56, ...)
and overall, for the pass rate and for the moves-left ratio (the share of the budget a passed
run left unused, 0 for a failed run: how efficiently it passes): each agent's mean with its
standard error, the difference PPO - greedy with its standard error (runs are independent across
agents), and how many levels each does better on. Levels are weighted by their runs.

    python benchmarks/studies/bench_ppo_vs_greedy.py \\
        --greedy runs_greedy.parquet [MORE.parquet ...] \\
        [--ppo sbi_churn/data/benchmark/runs_ppo.parquet] [--band 28]
"""

from __future__ import annotations

import argparse

import numpy as np
import pandas as pd

from sbi_churn.tables.io import read_runs
from sbi_churn.virtual_humans import BUNDLED_DIR

AGENTS = ("ppo", "greedy")


METRICS = {
    "passed": "pass rate",
    "moves_left_ratio": "moves-left ratio (moves left / move budget; 0 for a failed run)",
}


def with_metrics(runs: pd.DataFrame) -> pd.DataFrame:
    """``runs`` with ``moves_left_ratio``: the share of the budget a run left unused."""
    left = (runs["move_budget"] - runs["moves_used"]) / runs["move_budget"]
    return runs.assign(moves_left_ratio=left.where(runs["passed"], 0.0))


def per_level(runs: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Per level: the metric's mean, its sum of squares about the mean and the run count."""
    g = runs.groupby("level")[metric]
    mean = g.mean()
    return pd.DataFrame({"rate": mean, "ss": g.var(ddof=0) * g.size(), "n": g.size()})


def compare(ppo: pd.DataFrame, greedy: pd.DataFrame, band: int, metric="passed") -> pd.DataFrame:
    """One row per band (and ``all``): each agent's mean of ``metric``, its standard error and
    the difference.

    A band's mean is over its ``N`` runs; its standard error ``sqrt(v / N)`` with ``v`` the
    variance of the runs' values about their level's mean (for pass/fail runs this is the
    binomial ``sqrt(p (1 - p) / N)`` within levels: levels are fixed, not sampled); of the
    difference, the two errors added in quadrature. ``levels_ppo_better`` /
    ``levels_greedy_better``: levels where one agent's mean is strictly higher."""
    a, b = per_level(ppo, metric), per_level(greedy, metric)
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
                float(np.sqrt(t.loc[lv, "ss"].sum() / n / n)),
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
    ppo, greedy = with_metrics(ppo), with_metrics(greedy)
    for metric, label in METRICS.items():
        table = compare(ppo, greedy, args.band, metric)
        print(
            f"{label} per level band, PPO ({len(ppo)} runs, budget x{_budget(ppo)}) against "
            f"goal-greedy ({len(greedy)} runs, budget x{_budget(greedy)}); +- one standard error"
        )
        print(f"{'band':>8s} {'ppo':>14s} {'greedy':>14s} {'ppo - greedy':>15s}  levels better")
        for r in table.itertuples():
            print(
                f"{r.band:>8s} {r.ppo_pass:7.3f} +-{r.ppo_se:5.3f} {r.greedy_pass:7.3f} +-"
                f"{r.greedy_se:5.3f} {r.diff:+8.3f} +-{r.diff_se:5.3f}  ppo "
                f"{r.levels_ppo_better:3d} / greedy {r.levels_greedy_better:3d} of {r.levels}"
            )
        print()


if __name__ == "__main__":
    main()
