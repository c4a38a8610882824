"""Time per MCTS decision at the paper's budget, for each variant and planning fidelity.

The paper's budget: 200 iterations per move, rollouts of at most 10 moves (Section 5.1.2). Each
figure is the mean wall time of ``--decisions`` consecutive decisions of one run, on one core,
with subtree reuse, on a late (hard) level. The DRL variants use ``--checkpoint`` or, without
one, an untrained policy of the same architecture (the same cost per rollout move). The real
game advances at full fidelity; the planner simulates at the stated planning fidelity.
Target: DRL-Myopic at most 1 s per decision on one core. Times are CPU seconds of this process
(``time.process_time``: on a shared machine wall time counts other jobs' slices too), wall
seconds beside them; numpy's BLAS is limited to one thread, as the playtest runner does. Also
printed: the planner's simulated moves per CPU second (expansions plus rollout moves).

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


def _count_moves(game) -> list[int]:
    """A one-element counter of ``game.step`` and ``game.step_outcome`` calls (wraps the
    bound methods; ``step_outcome``, a rollout's last move without the settle, is absent
    before 2026-12-13)."""
    count = [0]
    for name in ("step", "step_outcome"):
        method = getattr(game, name, None)
        if method is None:
            continue

        def counted(action, _method=method):
            count[0] += 1
            return _method(action)

        setattr(game, name, counted)
    return count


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

    from sbi_churn.agents import players
    from sbi_churn.agents.mcts import MCTS, VARIANTS
    from sbi_churn.agents.players import AgentSpec, drl_rollout_policy
    from sbi_churn.agents.ppo import untrained_checkpoint
    from sbi_churn.agents.vec_env import EnvSpec
    from sbi_churn.env import BlastGame

    if hasattr(players, "one_blas_thread"):  # absent before the speed work (baseline runs)
        players.one_blas_thread()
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
            sim = BlastGame(level, seed=2, fidelity=fidelity)
            planner = MCTS(sim, config, rollout, seed=3)
            moves = _count_moves(sim)
            cpu, wall = [], []
            for _ in range(args.decisions):
                if game.done:
                    break
                start, start_wall = time.process_time(), time.perf_counter()
                action = planner.plan(game)
                cpu.append(time.process_time() - start)
                wall.append(time.perf_counter() - start_wall)
                game.step(action)
                planner.advance(action, game)
            print(
                f"{name:16s} planning={fidelity:8s} {np.mean(cpu):6.2f} s CPU per decision "
                f"(min {np.min(cpu):.2f}, wall {np.mean(wall):.2f}), "
                f"{moves[0] / sum(cpu):5.0f} simulated moves/s"
            )


if __name__ == "__main__":
    main()
