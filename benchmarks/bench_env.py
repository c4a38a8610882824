"""Speed of the blast puzzle on one core, against pure pymunk stepping in the same run.

Run: ``python benchmarks/bench_env.py [--moves 600] [--levels 1,24,48,...]``

Prints, for a random policy over ladder levels:

- full-fidelity moves/s through ``BlastPuzzleEnv.step`` with RGB observations and the action
  mask (and with compact observations);
- planning-fidelity moves/s through ``BlastGame.step`` + ``legal_actions`` (what a planner
  does: no observations);
- for each, the *physics bound*: the same number of pymunk steps per move, timed with nothing
  else (``Space.step`` on the level's pile), so the figure reads as a fraction of it;
- ``snapshot()`` and ``restore()`` microseconds;
- how often a planning-fidelity simulation predicts the outcome of the next move that full
  fidelity gives: from a full-fidelity state, both fidelities play the same tap ``a``, then
  the same tap ``b``; the outcome of ``b`` (bubbles popped, goal units cleared) is compared;
- the goal units a 10-move goal-greedy rollout clears from the same snapshots at each
  fidelity (the bias a planner's rollouts carry);
- how high the pile stands over long play at each fidelity: rows (``2 R``) of the highest
  item above the playfield's top over 40 random moves per level (a coarse settle that lets
  columns hang grows towers out of the taps' reach; full fidelity is the reference).

Targets on an idle core: >= 300 full moves/s with observations, >= 1 500 planning moves/s,
snapshot <= 50 us, restore <= 1.5 ms. All times are CPU time of this process
(``time.process_time``), so other jobs on a shared machine do not count; cache contention
still slows everything a little, the physics bound alike. numpy's BLAS runs one thread (as
the playtest runner's players do).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from sbi_churn.env import BlastGame, BlastPuzzleEnv, ladder
from sbi_churn.env.physics import FIDELITIES, Pile
from sbi_churn.env.policies import random_policy


def _clock() -> float:
    """CPU seconds of this process: on a shared machine wall time counts the other jobs' time
    slices too, CPU time only ours (the game is single-threaded), so figures approach an idle
    core's."""
    return time.process_time()


def _pin_one_core() -> None:
    if hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
        except OSError:
            pass


def physics_bound(levels, steps_per_level, fidelity: str) -> float:
    """Seconds for pure pymunk stepping: the recorded steps on each level's starting pile."""
    settings = FIDELITIES[fidelity]
    total = 0.0
    for level, steps in zip(levels, steps_per_level, strict=True):
        game = BlastGame(level, seed=0)
        pile = Pile(game.n_items, game.width, game.height)
        pile.set_canonical(game.pos, settings.dt)
        pile.space.iterations = settings.iterations
        t0 = _clock()
        pile.step_only(steps, settings.dt)
        total += _clock() - t0
    return total


def env_moves(levels, moves_per_level: int, obs_mode: str):
    """(moves, seconds, settle steps per level) through BlastPuzzleEnv at full fidelity."""
    rng = np.random.default_rng(0)
    seconds, steps, moves = 0.0, [], 0
    for level in levels:
        env = BlastPuzzleEnv(level=level, obs_mode=obs_mode, move_budget_multiplier=4.0)
        _obs, info = env.reset(seed=1)
        n_steps = 0
        t0 = _clock()
        for _ in range(moves_per_level):
            action = rng.choice(np.flatnonzero(info["action_mask"]))
            _obs, _reward, terminated, _truncated, info = env.step(action)
            n_steps += info["settle_steps"]
            if terminated:
                _obs, info = env.reset()
        seconds += _clock() - t0
        steps.append(n_steps)
        moves += moves_per_level
    return moves, seconds, steps


def planning_moves(levels, moves_per_level: int):
    """(moves, seconds, settle steps per level) through BlastGame at planning fidelity."""
    rng = np.random.default_rng(0)
    seconds, steps, moves = 0.0, [], 0
    for level in levels:
        game = BlastGame(level, seed=1, move_budget=4 * level.move_limit, fidelity="planning")
        n_steps = 0
        t0 = _clock()
        for k in range(moves_per_level):
            _, done, info = game.step(random_policy(game, rng))
            n_steps += info["settle_steps"]
            if done:
                game.reset(k)
        seconds += _clock() - t0
        steps.append(n_steps)
        moves += moves_per_level
    return moves, seconds, steps


def compiled_kernels(levels, moves_per_level: int, rounds: int = 3) -> None:
    """Planning moves/s with the compiled kernels (:mod:`sbi_churn.env.kernels`) and with the
    numpy code they replace, alternating in this process (best of ``rounds`` each); the same
    moves, so the ratio is the kernels' share alone."""
    try:
        from sbi_churn.env import kernels
    except ImportError:  # before the kernels existed (baseline runs)
        return
    if not kernels.AVAILABLE:
        print("compiled kernels: numba is not installed, the game runs its numpy code")
        return
    rates = {True: [], False: []}
    for _ in range(rounds):
        for compiled in (True, False):
            kernels.AVAILABLE = compiled
            moves, seconds, _ = planning_moves(levels, moves_per_level)
            rates[compiled].append(moves / seconds)
    kernels.AVAILABLE = True
    on, off = max(rates[True]), max(rates[False])
    print(
        f"planning moves/s, compiled kernels {on:.0f} against numpy {off:.0f} "
        f"(x{on / off:.2f}, best of {rounds} alternating)"
    )


def snapshot_restore_us(level, reps: int = 400, repeats: int = 7) -> tuple[float, float, float]:
    """Best-of-``repeats`` mean microseconds of snapshot, restore, restore with a reseed (the
    best of several repeats filters out the time slices a loaded machine takes away)."""
    game = BlastGame(level, seed=0, move_budget=100)
    rng = np.random.default_rng(0)
    for _ in range(5):
        game.step(random_policy(game, rng))
    snap = game.snapshot()
    calls = (game.snapshot, lambda: game.restore(snap), lambda: game.restore(snap, seed=11))
    best = [np.inf] * 3
    for _ in range(repeats):
        for k, call in enumerate(calls):
            t0 = _clock()
            for _ in range(reps):
                call()
            best[k] = min(best[k], (_clock() - t0) / reps * 1e6)
    return best[0], best[1], best[2]


def planning_agreement(levels, trials_per_level: int) -> tuple[float, float, int]:
    """Share of trials where planning fidelity predicts move b's (popped, goal units) and its
    goal units alone, as full fidelity plays them (see the module docstring)."""
    rng = np.random.default_rng(7)
    both = goal = total = 0
    for level in levels:
        game = BlastGame(level, seed=3, move_budget=10_000)
        for trial in range(trials_per_level):
            game.fidelity = "full"
            if game.done:
                game.reset(trial)
            game.step(random_policy(game, rng))  # move on to a fresh state
            if game.done:
                continue
            snap = game.snapshot()
            a = random_policy(game, rng)
            outcomes = []
            b = None
            for fidelity in ("full", "planning"):
                game.restore(snap)
                game.fidelity = fidelity
                _, done, _ = game.step(a)
                if done:  # the level ended on move a: both fidelities agree on that
                    outcomes.append(None)
                    continue
                if b is None:
                    b = random_policy(game, rng)
                _, _, info = game.step(b)
                outcomes.append((info["popped"], info["goal_progress"]))
            if None in outcomes:
                continue
            both += outcomes[0] == outcomes[1]
            goal += outcomes[0][1] == outcomes[1][1]
            total += 1
            game.restore(snap)
    return both / total, goal / total, total


def rollout_bias(levels, starts_per_level: int = 4, seeds: int = 3, depth: int = 10):
    """Mean goal units (and standard error) a goal-greedy rollout of ``depth`` moves clears
    from the same snapshots (reseeded alike) at full and at planning fidelity: what a tree
    search's rollouts see."""
    from sbi_churn.env.policies import goal_greedy_policy

    rng = np.random.default_rng(0)
    starts = []
    for level in levels:
        game = BlastGame(level, seed=3, move_budget=10_000)
        for _ in range(starts_per_level):
            for _ in range(3):
                if not game.done:
                    game.step(random_policy(game, rng))
            if not game.done:
                starts.append((game, game.snapshot()))
    out = {}
    for fidelity in ("full", "planning"):
        gains = []
        for game, snap in starts:
            for seed in range(seeds):
                game.restore(snap, seed=seed)
                game.fidelity = fidelity
                policy_rng = np.random.default_rng(seed)
                before = game.goals_cleared
                for _ in range(depth):
                    if game.done:
                        break
                    game.step(goal_greedy_policy(game, policy_rng))
                gains.append(game.goals_cleared - before)
        out[fidelity] = (float(np.mean(gains)), float(np.std(gains) / np.sqrt(len(gains))))
    return out


def pile_height(levels, moves_per_level: int = 40) -> dict[str, tuple[float, float]]:
    """Per fidelity, the mean and 90th percentile over moves of the highest item's height above
    the playfield's top, in rows (``2 R``), over random play from each level's start."""
    from sbi_churn.env.physics import RADIUS

    out = {}
    for fidelity in ("full", "planning"):
        rows = []
        for level in levels:
            game = BlastGame(level, seed=1, move_budget=moves_per_level, fidelity=fidelity)
            rng = np.random.default_rng(0)
            while not game.done:
                game.step(random_policy(game, rng))
                rows.append((game.pos[:, 1].max() - game.height) / (2 * RADIUS))
        out[fidelity] = (float(np.mean(rows)), float(np.quantile(rows, 0.9)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--moves", type=int, default=600, help="moves per fidelity, in all")
    parser.add_argument("--levels", default="1,24,48,72,96,120,144,168")
    parser.add_argument("--agreement-trials", type=int, default=120)
    parser.add_argument("--pin", action="store_true", help="pin the process to one CPU core")
    args = parser.parse_args()
    if args.pin:  # the game is single-threaded either way; pinning hurts on a busy machine
        _pin_one_core()
    from sbi_churn.agents import players

    if hasattr(players, "one_blas_thread"):  # absent before the speed work (baseline runs)
        players.one_blas_thread()
    print(f"load average {' '.join(f'{x:.1f}' for x in os.getloadavg())} ({os.cpu_count()} cores)")
    numbers = [int(x) for x in args.levels.split(",")]
    all_levels = ladder()
    levels = [all_levels[i - 1] for i in numbers]
    per_level = max(1, args.moves // len(levels))
    for level in levels:  # warm the starting-board cache and imports
        BlastGame(level, seed=0)
    print(f"levels {numbers}, {per_level} random-policy moves per level, one thread")
    print(f"{'':38s}{'moves/s':>10s}{'steps/move':>12s}{'physics-bound/s':>17s}{'fraction':>10s}")
    rows = [
        ("full fidelity, env.step + rgb obs + mask", *env_moves(levels, per_level, "rgb"), "full"),
        ("full fidelity, env.step + compact obs", *env_moves(levels, per_level, "compact"), "full"),
        ("planning fidelity, game.step + legal", *planning_moves(levels, per_level), "planning"),
    ]
    for name, moves, seconds, steps, fidelity in rows:
        bound = physics_bound(levels, steps, fidelity)
        rate, bound_rate = moves / seconds, moves / bound
        print(
            f"{name:38s}{rate:10.0f}{sum(steps) / moves:12.1f}{bound_rate:17.0f}"
            f"{rate / bound_rate:10.2f}"
        )
    compiled_kernels(levels, per_level)
    snap, restore, reseed = snapshot_restore_us(levels[len(levels) // 2])
    print(f"snapshot {snap:.1f} us, restore {restore:.1f} us, restore with reseed {reseed:.1f} us")
    trials = max(1, args.agreement_trials // len(levels))
    both, goal, total = planning_agreement(levels, trials)
    print(
        f"planning predicts full fidelity's next-move outcome: popped and goal units "
        f"{both:.0%}, goal units {goal:.0%} ({total} trials)"
    )
    bias = rollout_bias(levels[1::2])
    print(
        "10-move goal-greedy rollouts, goal units cleared: "
        + ", ".join(f"{k} {m:.1f} +- {se:.1f}" for k, (m, se) in bias.items())
    )
    height = pile_height(levels)
    print(
        "highest item above the top over 40 random moves (rows, mean / 90th percentile): "
        + ", ".join(f"{k} {m:.2f} / {q:.2f}" for k, (m, q) in height.items())
    )
    print(
        "targets (idle core): full >= 300/s, planning >= 1500/s, snapshot <= 50 us, "
        "restore <= 1500 us"
    )


if __name__ == "__main__":
    main()
