"""PPO training throughput (env steps/s): ours against sb3-contrib's MaskablePPO, same run.

Both learn on the same environment (the blast game, compact view, 4 x the human moves, full
physics, environments stepped in this process) with the same hyperparameters (n_envs, horizon,
minibatch, epochs, learning rate, gamma, lambda, clip, entropy, value coefficient, gradient
clipping) and one torch thread. Ours is timed with ICM curiosity on (the default) and off
(SB3 has none). Throughput counts every second of ``learn`` (env steps, forward passes,
updates). The machine is shared, so read the ratio, not the absolute figures.

    python benchmarks/bench_ppo.py [--steps 3072] [--levels 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace

import torch


def bench_levels(n: int) -> list:
    """The first ``n`` ladder levels (a level every 168/n), or drafts while none is committed."""
    from sbi_churn.env import LevelError, ladder
    from sbi_churn.env.ladder import LADDER_SEED, level_draft

    picks = [1 + round(i * 167 / max(1, n - 1)) for i in range(n)]
    try:
        levels = ladder()
        return [levels[i - 1] for i in picks]
    except LevelError:
        return [replace(level_draft(LADDER_SEED, i), move_limit=20) for i in picks]


def ours(levels, steps, n_envs, horizon, minibatch, curiosity) -> float:
    from sbi_churn.agents.ppo import PPOConfig, train_ppo
    from sbi_churn.agents.vec_env import EnvSpec

    config = PPOConfig(
        total_steps=steps,
        buffer_size=n_envs * horizon,
        horizon=horizon,
        minibatch_size=minibatch,
        checkpoint_every=10**9,
        curiosity_strength=0.02 if curiosity else 0.0,
    )
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        train_ppo(config, EnvSpec(obs_mode="compact"), levels, out, resume=False, progress=False)
        return steps / (time.perf_counter() - start)


def sb3(levels, steps, n_envs, horizon, minibatch) -> float:
    from sb3_contrib import MaskablePPO
    from sbi_churn.agents.ppo import PPOConfig
    from sbi_churn.env import BlastPuzzleEnv
    from stable_baselines3.common.vec_env import DummyVecEnv

    c = PPOConfig()

    def maker(level):
        return lambda: BlastPuzzleEnv(level=level, obs_mode="compact", move_budget_multiplier=4.0)

    start = time.perf_counter()
    env = DummyVecEnv([maker(levels[i % len(levels)]) for i in range(n_envs)])
    model = MaskablePPO(
        "MultiInputPolicy",
        env,
        n_steps=horizon,
        batch_size=minibatch,
        n_epochs=c.epochs,
        learning_rate=lambda f: c.learning_rate * f,
        gamma=c.gamma,
        gae_lambda=c.gae_lambda,
        clip_range=c.clip,
        ent_coef=c.entropy_coef,
        vf_coef=c.value_coef,
        max_grad_norm=c.max_grad_norm,
        seed=0,
        device="cpu",
        verbose=0,
    )
    model.learn(total_timesteps=steps)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3072)
    parser.add_argument("--levels", type=int, default=5)
    parser.add_argument("--n-envs", type=int, default=4)
    parser.add_argument("--horizon", type=int, default=256)
    parser.add_argument("--minibatch", type=int, default=256)
    args = parser.parse_args()
    torch.set_num_threads(1)
    levels = bench_levels(args.levels)
    shape = (args.steps, args.n_envs, args.horizon, args.minibatch)
    print(
        f"steps={args.steps} n_envs={args.n_envs} horizon={args.horizon} "
        f"minibatch={args.minibatch}, {len(levels)} levels, compact view, full physics"
    )
    sb3_sps = sb3(levels, *shape)
    ours_icm = ours(levels, *shape, curiosity=True)
    ours_plain = ours(levels, *shape, curiosity=False)
    print(f"sb3-contrib MaskablePPO : {sb3_sps:8.1f} env steps/s")
    print(
        f"ours, ICM on            : {ours_icm:8.1f} env steps/s  ({ours_icm / sb3_sps:.2f} x SB3)"
    )
    print(
        f"ours, ICM off           : {ours_plain:8.1f} env steps/s  "
        f"({ours_plain / sb3_sps:.2f} x SB3)"
    )


if __name__ == "__main__":
    main()
