"""Time per MCTS decision at the paper's budget, for each variant and planning fidelity.

The paper's budget: 200 iterations per move, rollouts of at most 10 moves (Section 5.1.2). Each
figure is the mean wall time of ``--decisions`` consecutive decisions of one run, on one core,
with subtree reuse, on a late (hard) level. The DRL variants use ``--checkpoint`` or, without
one, an untrained policy of the same architecture (the same cost per rollout move). The real
game advances at full fidelity; the planner simulates at the stated planning fidelity.
Target: DRL-Myopic at most 1 s per decision. The machine is shared: timings are upper bounds.

    python benchmarks/bench_mcts.py [--level 140] [--decisions 2] [--iterations 200]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import numpy as np
import torch


def level_for(index: int):
    from sbi_churn.env import LevelError, ladder
    from sbi_churn.env.ladder import LADDER_SEED, level_draft

    try:
        return ladder()[index - 1]
    except LevelError:
        return replace(level_draft(LADDER_SEED, index), move_limit=30)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=140)
    parser.add_argument("--decisions", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--fidelities", default="planning,full")
    parser.add_argument("--variants", default="mcts-vanilla,mcts-drl,mcts-myopic,mcts-drl-myopic")
    args = parser.parse_args()
    torch.set_num_threads(1)

    from sbi_churn.agents.mcts import MCTS, VARIANTS
    from sbi_churn.agents.players import AgentSpec, drl_rollout_policy
    from sbi_churn.agents.ppo import untrained_checkpoint
    from sbi_churn.agents.vec_env import EnvSpec
    from sbi_churn.env import BlastGame

    level = level_for(args.level)
    tmp = tempfile.TemporaryDirectory()
    checkpoint = args.checkpoint or str(
        untrained_checkpoint(tmp.name, EnvSpec(obs_mode="compact"), level)
    )
    print(
        f"level {args.level} ({level.columns}x{level.rows}, {len(level.colors)} colours, "
        f"{level.move_limit} moves), {args.iterations} iterations, {args.decisions} decisions "
        f"each, policy: {'trained' if args.checkpoint else 'untrained'}"
    )
    for fidelity in args.fidelities.split(","):
        for name in args.variants.split(","):
            config = replace(VARIANTS[name], iterations=args.iterations)
            spec = AgentSpec(name, checkpoint=checkpoint, planning_fidelity=fidelity)
            rollout = drl_rollout_policy(spec) if config.rollout_policy == "drl" else None
            game = BlastGame(level, seed=1)
            planner = MCTS(BlastGame(level, seed=2, fidelity=fidelity), config, rollout, seed=3)
            times = []
            for _ in range(args.decisions):
                if game.done:
                    break
                start = time.perf_counter()
                action = planner.plan(game)
                times.append(time.perf_counter() - start)
                game.step(action)
                planner.advance(action, game)
            print(
                f"{name:16s} planning={fidelity:8s} {np.mean(times):7.2f} s per decision "
                f"(min {np.min(times):.2f})"
            )


if __name__ == "__main__":
    main()
