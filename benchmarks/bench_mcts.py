"""Time per MCTS decision at the paper's budget, for each variant and planning fidelity.

The paper's budget: 200 iterations per move, rollouts of at most 10 moves (Section 5.1.2). Each
figure is the mean CPU time of ``--decisions`` consecutive decisions of one run, on one core,
with subtree reuse, on a late (hard) level. The DRL variants use ``--checkpoint`` or, without
one, an untrained policy of the same architecture (the same cost per rollout move). The real
game advances at full fidelity; the planner simulates at the stated planning fidelity.
Targets (issue 26): DRL-Myopic at most 1 s per decision on one core, and at most 1.25 x
Vanilla's time measured in the same run (the ratios are printed last). For a DRL variant the
line below it splits the decision: its rollout-policy calls (observation, policy forward, tap
draw) and the rest (the search and the game), the part no speed-up of the policy removes.
``--policy-at REV`` runs each DRL variant a second time with git revision ``REV``'s rollout
policy (its policy head, see ``bench_mcts_strength.py``), in the same process, and says
whether it chose the same taps. ``--floor`` also prints what the decisions' physics steps and
policy-network forwards cost on their own (timed alone on the same pile and observation): the
part no speed-up of the game's logic removes. ``--compare-numpy`` runs each variant a second
time with the game's numpy code instead of its compiled kernels (:mod:`sbi_churn.env.kernels`),
in the same process. Times are CPU seconds of this process (``time.process_time``: on a shared
machine wall time counts other jobs' slices too), wall seconds beside them; numpy's BLAS is
limited to one thread, as the playtest runner does. Also printed: the planner's simulated moves
per CPU second (expansions plus rollout moves).

    python benchmarks/bench_mcts.py [--level 140] [--decisions 2] [--iterations 200] \
        [--floor] [--compare-numpy] [--policy-at REV]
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


def _count_calls(owner, *names: str) -> list[int]:
    """A one-element counter of calls of the callables ``owner.<name>``, one count for all of
    them (each is wrapped in place; a name ``owner`` lacks is skipped: ``step_outcome``, a
    rollout's last move without the settle, is absent before 2026-12-13)."""
    count = [0]
    for name in names:
        inner = getattr(owner, name, None)
        if inner is None:
            continue

        def counted(*args, _inner=inner):
            count[0] += 1
            return _inner(*args)

        setattr(owner, name, counted)
    return count


def _timed_calls(owner, name: str) -> list[float]:
    """A one-element accumulator of the CPU seconds spent in calls of ``owner.<name>``
    (wrapped in place)."""
    total = [0.0]
    inner = getattr(owner, name)

    def timed(*args):
        start = time.process_time()
        try:
            return inner(*args)
        finally:
            total[0] += time.process_time() - start

    setattr(owner, name, timed)
    return total


def best_cpu_us(fn, reps: int = 200, repeats: int = 5) -> float:
    """Best of ``repeats`` mean CPU microseconds of ``fn()`` over ``reps`` calls."""
    fn()
    best = np.inf
    for _ in range(repeats):
        start = time.process_time()
        for _ in range(reps):
            fn()
        best = min(best, (time.process_time() - start) / reps * 1e6)
    return best


def floor_seconds(sim, steps: int, forwards: int, spec) -> str:
    """What ``steps`` physics steps and ``forwards`` policy forwards cost alone, timed on the
    simulator's pile and on its current observation: the part of a decision no game-logic
    speed-up removes (without a smaller network or fewer physics steps)."""
    from sbi_churn.env.physics import FIDELITIES

    settings = FIDELITIES[sim.fidelity]  # the pile's solver iterations are its last settle's
    step_us = best_cpu_us(lambda: sim.pile.step_only(1, settings.dt))
    text = (
        f"physics {steps} steps x {step_us:.0f} us = {steps * step_us / 1e6:.2f} s (purges aside)"
    )
    if forwards:
        from sbi_churn.agents.networks import NumpyPolicyHead
        from sbi_churn.agents.players import _policy, observe

        policy = _policy(spec.checkpoint, spec.game)
        head = NumpyPolicyHead(policy.agent)
        obs = observe(spec, sim, policy.obs_mode)
        forward = head.cells if head.spatial else head  # what a rollout move calls
        head_us = best_cpu_us(lambda: forward(obs["image"], obs["vector"]))
        text += (
            f", policy network {forwards} forwards x {head_us:.0f} us = "
            f"{forwards * head_us / 1e6:.2f} s"
        )
    return text


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--level", type=int, default=140)
    parser.add_argument("--decisions", type=int, default=2)
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--checkpoint", default=None)
    parser.add_argument("--fidelities", default="planning,full")
    parser.add_argument("--variants", default="mcts-vanilla,mcts-drl,mcts-myopic,mcts-drl-myopic")
    parser.add_argument(
        "--floor",
        action="store_true",
        help="also print what the decisions' physics steps and policy forwards cost alone",
    )
    parser.add_argument(
        "--compare-numpy",
        action="store_true",
        help="also run each variant with the game's numpy code instead of its compiled kernels",
    )
    parser.add_argument(
        "--policy-at",
        default=None,
        metavar="REV",
        help="also run each DRL variant with git revision REV's rollout policy (its policy head)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)

    from sbi_churn.agents import players
    from sbi_churn.agents.players import AgentSpec
    from sbi_churn.agents.ppo import untrained_checkpoint
    from sbi_churn.agents.vec_env import EnvSpec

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
    try:
        from sbi_churn.env import kernels
    except ImportError:  # before the kernels existed (baseline runs)
        kernels = None
    modes = [True, False] if args.compare_numpy and kernels and kernels.AVAILABLE else [None]
    revs = [None] if args.policy_at is None else [None, args.policy_at]
    runs = [
        (fidelity, name, compiled, rev)
        for fidelity in args.fidelities.split(",")
        for name in args.variants.split(",")
        for compiled in modes
        for rev in (revs if "drl" in name else [None])
    ]
    means: dict[tuple[str, str], tuple[float, float]] = {}
    actions: dict[tuple[str, str], list[int]] = {}
    for fidelity, name, compiled, rev in runs:
        if compiled is not None:  # None: the game as installed
            kernels.AVAILABLE = compiled
        spec = AgentSpec(name, checkpoint=checkpoint, planning_fidelity=fidelity)
        factory = None
        if rev is not None:
            from bench_mcts_strength import rollout_policy_at

            factory = rollout_policy_at(rev)
        cpu, wall, counts, sim, chosen = time_decisions(
            level, spec, args.iterations, args.decisions, factory
        )
        code = "" if len(modes) == 1 else (" kernels" if compiled else " numpy  ")
        code += "" if rev is None else f" at {rev}"
        label = name if rev is None else f"{name} at {rev}"
        if rev is not None:
            same = chosen == actions.get((fidelity, name))
            code += f" (same decisions: {'yes' if same else 'no'})"
        print(
            f"{name:16s} planning={fidelity:8s}{code} {np.mean(cpu):6.2f} s CPU per decision "
            f"(min {np.min(cpu):.2f}, wall {np.mean(wall):.2f}), "
            f"{counts['moves'] / sum(cpu):5.0f} simulated moves/s"
        )
        n = len(cpu)
        policy_s = counts["policy_s"] / n
        if counts["forwards"]:
            print(
                f"{'':16s} rollout-policy calls {policy_s:.2f} s "
                f"({counts['forwards'] // n} x {policy_s / (counts['forwards'] / n) * 1e6:.0f} "
                f"us), the rest {np.mean(cpu) - policy_s:.2f} s"
            )
        if args.floor and compiled is not False and rev is None:
            floor = floor_seconds(sim, counts["steps"] // n, counts["forwards"] // n, spec)
            print(f"{'':16s} floor per decision: {floor}")
        if compiled is not False:
            means[fidelity, label] = (float(np.mean(cpu)), float(np.mean(cpu)) - policy_s)
            actions.setdefault((fidelity, name), chosen)
    for (fidelity, label), (cpu, rest) in means.items():
        base = means.get((fidelity, "mcts-vanilla"))
        if base is not None and label != "mcts-vanilla":
            print(
                f"{label:16s} planning={fidelity:8s} {cpu / base[0]:.2f} x Vanilla's CPU time "
                f"(without its rollout-policy calls {rest / base[0]:.2f} x)"
            )
    if modes[0] is not None:
        kernels.AVAILABLE = True


def time_decisions(level, spec, iterations: int, decisions: int, rollout_factory=None):
    """CPU and wall seconds of each of ``decisions`` consecutive decisions of ``spec``'s
    planner on ``level``, the simulated moves, physics steps, policy forwards and CPU seconds
    in rollout-policy calls they took, the planner's simulator and the chosen taps.
    ``rollout_factory`` (``spec -> rollout policy``) replaces the DRL rollout policy."""
    from sbi_churn.agents.mcts import MCTS, VARIANTS
    from sbi_churn.agents.players import drl_rollout_policy
    from sbi_churn.env import BlastGame

    config = replace(VARIANTS[spec.name], iterations=iterations)
    rollout = None
    if config.rollout_policy == "drl":
        rollout = (rollout_factory or drl_rollout_policy)(spec)
    game = BlastGame(level, seed=1)
    sim = BlastGame(level, seed=2, fidelity=spec.planning_fidelity)
    # Warm-up: loads (or compiles) every code path a decision takes before the clock runs.
    MCTS(sim, replace(config, iterations=5), rollout, seed=0).plan(game)
    planner = MCTS(sim, config, rollout, seed=3)
    # A DRL rollout move is one policy-network forward.
    forwards = _count_calls(planner, "rollout_policy") if rollout is not None else [0]
    policy_s = _timed_calls(planner, "rollout_policy") if rollout is not None else [0.0]
    moves = _count_calls(sim, "step", "step_outcome")
    steps = _count_calls(sim.pile, "_step")
    settles = _count_calls(sim.pile, "settle")
    cpu, wall, chosen = [], [], []
    for _ in range(decisions):
        if game.done:
            break
        start, start_wall = time.process_time(), time.perf_counter()
        action = planner.plan(game)
        cpu.append(time.process_time() - start)
        wall.append(time.perf_counter() - start_wall)
        chosen.append(action)
        game.step(action)
        planner.advance(action, game)
    # Each settle's contact purge is a step of a far-apart pile, a quarter of a real one's cost.
    from sbi_churn.env.physics import PURGE_STEPS

    solver_steps = steps[0] - PURGE_STEPS * settles[0]
    counts = {
        "moves": moves[0],
        "steps": solver_steps,
        "forwards": forwards[0],
        "policy_s": policy_s[0],
    }
    return cpu, wall, counts, sim, chosen


if __name__ == "__main__":
    main()
