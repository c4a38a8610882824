"""Save a GIF of one episode of a ladder level played by a reference policy.

Run: ``python examples/save_episode_gif.py [LEVEL] [--policy goal_greedy] [--out episode.gif]``

Needs ``imageio`` (the ``play`` extra). Each frame is the board after a move, 360 px.
"""

from __future__ import annotations

import argparse

import numpy as np
from sbi_churn.env import BlastPuzzleEnv
from sbi_churn.env.policies import POLICIES

from sbi_churn.tables.errors import require


def main() -> None:
    parser = argparse.ArgumentParser(description="Save a GIF of an episode.")
    parser.add_argument("level", nargs="?", type=int, default=1)
    parser.add_argument("--policy", choices=sorted(POLICIES), default="goal_greedy")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=360)
    parser.add_argument("--out", default="episode.gif")
    args = parser.parse_args()
    imageio = require("imageio", "play", "Saving a GIF")
    env = BlastPuzzleEnv(level=args.level, render_mode="rgb_array", render_size=args.size)
    env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    frames = [env.render()]
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(POLICIES[args.policy](env.game, rng))
        frames.append(env.render())
    frames += [frames[-1]] * 3  # linger on the final board
    imageio.mimsave(args.out, frames, duration=0.4, loop=0)
    verdict = "passed" if info["passed"] else "failed"
    print(
        f"{args.out}: level {args.level} {verdict} in {info['moves_used']}/"
        f"{info['move_budget']} moves, {len(frames)} frames"
    )


if __name__ == "__main__":
    main()
