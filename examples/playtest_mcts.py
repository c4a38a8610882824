"""Playtest a few levels with DRL-Myopic MCTS, locally or on a Ray cluster, and summarise.

The paper's best player (Section 5.1): MCTS whose rollouts sample the PPO policy, with rewards
discounted by gamma = 0.9, 200 iterations per move and the human move limit. Each run's seed
comes from (level, agent, run), so the table is the same whatever the workers or backend, and
rerunning this script after Ctrl-C only plays the missing runs.

    python examples/playtest_mcts.py --checkpoint checkpoints/ppo --levels 116,120 --runs 4
    python examples/playtest_mcts.py ... --backend ray --address HEAD:6379   # on a cluster

The same from the command line::

    sbi-churn playtest --agent mcts-drl-myopic --checkpoint checkpoints/ppo \\
        --levels 116,120 --runs 4 --out runs_mcts.csv [--backend ray --address HEAD:6379]
"""

from __future__ import annotations

import argparse

from sbi_churn.agents.players import AgentSpec
from sbi_churn.agents.runner import parse_levels, playtest

from sbi_churn.studies.table2 import summarise
from sbi_churn.tables import add_run_metrics


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", required=True, help="PPO checkpoint folder")
    parser.add_argument("--levels", default="116,120")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--backend", choices=["local", "ray"], default="local")
    parser.add_argument("--address", default=None)
    parser.add_argument("--levels-folder", default=None)
    parser.add_argument("--out", default="runs_mcts_drl_myopic.csv")
    args = parser.parse_args()

    spec = AgentSpec(
        "mcts-drl-myopic",
        checkpoint=args.checkpoint,
        mcts={"iterations": args.iterations},
        levels_folder=args.levels_folder,
    )
    runs = playtest(
        spec,
        parse_levels(args.levels),
        args.runs,
        args.out,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
    )
    print(summarise(runs).to_string(index=False))
    per_move = add_run_metrics(runs)["wall_s"].sum() / runs["moves_used"].sum()
    print(f"{per_move:.2f} s per decision on average; table in {args.out}")


if __name__ == "__main__":
    main()
