"""What a DRL rollout move's policy forward costs, by design (issue 26's candidates).

The DRL MCTS variants sample every rollout move from the PPO policy: about 2 000 forwards of
one state per decision at the paper's budget. Timed here, per state, on observations of real
states of ``--level`` (CPU microseconds, best of 5 repeats; one thread):

* ``numpy``: :class:`~sbi_churn.agents.networks.NumpyPolicyHead` (what the planner uses), the
  spatial head's cell logits;
* ``torch``: the same network in torch, one state, under ``inference_mode``;
* ``torch-jit``: traced, frozen and optimised for inference (fused, no Python between layers);
* ``torch-batch-K``: K states in one call, per state: what leaf-parallel rollouts (K leaves
  in lockstep, one batched forward per rollout step) would pay at best for the network;
* ``--cache``: how many rollout moves of ``--decisions`` DRL-Myopic decisions see an
  observation seen before in the same decision (what caching the policy per state saves).

    python benchmarks/bench_policy_forward.py --checkpoint agents/checkpoints/ppo_ladder \\
        [--level 140] [--cache]
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np
import torch
from bench_mcts import best_cpu_us


def observations(spec, level, n: int) -> list[dict]:
    """Policy observations of ``n`` states of one uniform-random game of ``level``."""
    from sbi_churn.agents.mcts import uniform_rollout_policy
    from sbi_churn.agents.players import _policy, observe
    from sbi_churn.env import BlastGame

    obs_mode = _policy(spec.checkpoint, spec.game).obs_mode
    game, rng, out = BlastGame(level, seed=0), np.random.default_rng(0), []
    while len(out) < n and not game.done:
        out.append(observe(spec, game, obs_mode))
        game.step(uniform_rollout_policy(game, rng))
    return out


def repeated_observations(spec, level, decisions: int) -> tuple[int, int]:
    """Rollout moves of ``decisions`` DRL-Myopic decisions, and how many of them observed a
    state already observed in the same decision."""
    from sbi_churn.agents.mcts import MCTS, VARIANTS
    from sbi_churn.agents.players import _policy, drl_rollout_policy, observe
    from sbi_churn.env import BlastGame

    obs_mode = _policy(spec.checkpoint, spec.game).obs_mode
    policy = drl_rollout_policy(spec)
    seen: set[bytes] = set()
    counts = [0, 0]

    def counting(game, rng):
        obs = observe(spec, game, obs_mode)
        key = hashlib.blake2b(obs["image"].tobytes() + obs["vector"].tobytes()).digest()
        counts[0] += 1
        counts[1] += key in seen
        seen.add(key)
        return policy(game, rng)

    game = BlastGame(level, seed=1)
    planner = MCTS(BlastGame(level, seed=2, fidelity="planning"), VARIANTS[spec.name], counting, 3)
    for _ in range(decisions):
        seen.clear()
        action = planner.plan(game)
        game.step(action)
        planner.advance(action, game)
    return counts[0], counts[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="agents/checkpoints/ppo_ladder")
    parser.add_argument("--level", type=int, default=140)
    parser.add_argument("--cache", action="store_true", help="also count repeated states")
    parser.add_argument("--decisions", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    from bench_mcts import level_for
    from sbi_churn.agents.networks import NumpyPolicyHead
    from sbi_churn.agents.players import AgentSpec, _policy, one_blas_thread

    one_blas_thread()
    spec = AgentSpec("mcts-drl-myopic", checkpoint=args.checkpoint)
    level = level_for(args.level)
    agent = _policy(spec.checkpoint, spec.game).agent.eval()
    head = NumpyPolicyHead(agent)
    obs = observations(spec, level, 32)
    images = torch.as_tensor(np.stack([o["image"] for o in obs]))
    vectors = torch.as_tensor(np.stack([o["vector"] for o in obs]))
    forward = head.cells if head.spatial else head
    k = [0]

    def numpy_one():
        o = obs[k[0] % len(obs)]
        k[0] += 1
        return forward(o["image"], o["vector"])

    print(f"level {args.level}, {len(obs)} states, CPU us per state (one thread)")
    print(f"numpy           {best_cpu_us(numpy_one):7.0f}")
    # The policy's logits in torch: the spatial head alone, or the whole actor-critic.
    net = agent.policy if head.spatial else agent
    with torch.inference_mode():
        one = (images[:1].clone(), vectors[:1].clone())
        print(f"torch           {best_cpu_us(lambda: net(*one)):7.0f}")
        jit = torch.jit.optimize_for_inference(torch.jit.freeze(torch.jit.trace(net, one)))
        print(f"torch-jit       {best_cpu_us(lambda: jit(*one)):7.0f}")
        for size in (8, 16, 32):
            batch = (images[:size].contiguous(), vectors[:size].contiguous())
            per_state = best_cpu_us(lambda b=batch: net(*b), reps=20) / size
            print(f"torch-batch-{size:<3d} {per_state:7.0f}")
        ref = net(images, vectors)
        ref = (ref if head.spatial else ref[0]).numpy()
    got = np.stack([head(o["image"], o["vector"]) for o in obs])
    gap = np.abs(got - ref).max() / np.abs(ref).max()
    print(f"numpy against torch: max |difference| / max |logit| = {gap:.1e}")
    if args.cache:
        moves, repeats = repeated_observations(spec, level, args.decisions)
        print(f"cache: {repeats} of {moves} rollout moves saw a state seen before in its decision")


if __name__ == "__main__":
    main()
