"""The 168-level ladder: a deterministic generator, and the committed levels it made.

Level ``i`` (1-based) of ``generate_ladder(seed)`` depends only on ``(seed, i)``, so a shorter
ladder is a prefix of a longer one. With ``t = (i - 1) / 167`` the difficulty trends upward:

- colours: 3 (levels 1-8), 4 (to 40), 5 (to 110), then 6;
- goals: one colour goal, a second from level 25; crates (hit points rising from 1 to 3)
  from level 6, more likely and more numerous with ``t``; balloons from level 15;
- colour-goal counts ``round(U(0.8, 1.2) * (16 + 24 t) / sqrt(k))`` for k colour goals (sized
  so that move limits land near a commercial blast game's 15-45 moves);
- the move limit is *calibrated*: the goal-greedy policy plays the level
  ``CALIBRATION_RUNS`` times with a generous budget, and the limit is the median of the
  moves it needed times ``0.75 + 0.55 p`` (at least ``MIN_MOVES``), with the target pass
  rate ``p = target_pass(i) = 0.97 - 0.45 t``: the greedy player passes about half the time
  at its median, more often on easy levels, less often on spikes.
- every ``SPIKE_EVERY``-th level is a *spike* (one more colour and target pass 0.30 lower),
  and the level after it a relief (target pass 0.08 higher), as in real games.

The committed ladder is ``generate_ladder(LADDER_SEED)`` in ``env/levels/level_NNN.json``
(written by ``sbi-churn ladder generate``).
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from .levels import PALETTE, Goal, Level, LevelError, load_level, write_level

__all__ = [
    "CALIBRATION_RUNS",
    "LADDER_SEED",
    "N_LEVELS",
    "SPIKE_EVERY",
    "generate_ladder",
    "is_spike",
    "ladder",
    "level_draft",
    "target_pass",
    "write_ladder",
]

N_LEVELS = 168
LADDER_SEED = 20211018
SPIKE_EVERY = 12
CALIBRATION_RUNS = 6
CALIBRATION_BUDGET = 90
MIN_MOVES = 8


def is_spike(i: int) -> bool:
    """Whether level ``i`` (1-based) is a difficulty spike."""
    return i % SPIKE_EVERY == 0


def target_pass(i: int) -> float:
    """The goal-greedy pass rate level ``i``'s move limit is calibrated to."""
    t = (i - 1) / (N_LEVELS - 1)
    p = 0.97 - 0.45 * t
    if is_spike(i):
        p -= 0.30
    elif i > 1 and is_spike(i - 1):
        p += 0.08
    return float(np.clip(p, 0.1, 0.97))


def level_draft(seed: int, i: int) -> Level:
    """Level ``i`` of the ladder for ``seed`` with its move limit not yet calibrated (1)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, i]))
    t = (i - 1) / (N_LEVELS - 1)
    n_colors = 3 if i <= 8 else 4 if i <= 40 else 5 if i <= 110 else 6
    if is_spike(i):
        n_colors = min(6, n_colors + 1)
    names = list(PALETTE)
    colors = [names[k] for k in sorted(rng.choice(len(names), n_colors, replace=False))]
    columns = int(rng.integers(7, 10))
    rows = int(rng.integers(8, 11))
    cells = np.full((rows, columns), ".", dtype="<U1")
    goals: list[Goal] = []
    goal_colors = rng.choice(
        n_colors, 2 if i >= 25 and rng.random() < 0.5 + 0.4 * t else 1, replace=False
    )
    for c in goal_colors:
        count = round(rng.uniform(0.8, 1.2) * (16 + 24 * t) / np.sqrt(len(goal_colors)))
        goals.append(Goal("color", int(count), colors[int(c)]))
    lower = rows // 2  # obstacles start in the lower half, so they are reached after a while
    if i >= 6 and rng.random() < 0.35 + 0.6 * t:
        n = int(rng.integers(3, 5 + round(10 * t)))
        spots = rng.choice((rows - lower) * columns, min(n, (rows - lower) * columns), False)
        hp_p = np.array([1 - t, 0.7 * t, 0.3 * t]) + 1e-9
        for s in spots:
            hp = int(rng.choice(3, p=hp_p / hp_p.sum())) + 1
            cells[lower + s // columns, s % columns] = str(hp)
        goals.append(Goal("crate", len(spots)))
    if i >= 15 and rng.random() < 0.25 + 0.45 * t:
        free = np.argwhere(cells[rows // 3 :] == ".")
        n = min(int(rng.integers(2, 4 + round(6 * t))), len(free))
        for r, c in free[rng.choice(len(free), n, replace=False)]:
            cells[rows // 3 + r, c] = "ABCDEF"[int(rng.integers(n_colors))]
        goals.append(Goal("balloon", n))
    weights = [1.0] * n_colors
    if t > 0.5:  # late levels spawn their goal colours a little less often
        for c in goal_colors:
            weights[int(c)] = 0.85
    return Level(
        name=f"level_{i:03d}",
        columns=columns,
        rows=rows,
        colors=tuple(colors),
        spawn_weights=tuple(weights),
        move_limit=1,
        goals=tuple(goals),
        layout=tuple("".join(r) for r in cells),
        seed=int(rng.integers(2**31)),
    )


def calibrate(draft: Level, i: int, runs: int = CALIBRATION_RUNS) -> Level:
    """``draft`` with its move limit set from goal-greedy play (see the module docstring)."""
    from dataclasses import replace

    from .game import BlastGame
    from .policies import goal_greedy_policy

    needed = []
    for run in range(runs):
        game = BlastGame(draft, seed=10_000 * i + run, move_budget=CALIBRATION_BUDGET)
        rng = np.random.default_rng([i, run])
        while not game.done:
            game.step(goal_greedy_policy(game, rng))
        needed.append(game.moves_used if game.passed else CALIBRATION_BUDGET + 1)
    # The median is robust to the odd run that never passes; the greedy player passes about
    # half the time at its median, more with the larger scale an easier target gives.
    limit = int(np.ceil(np.median(needed) * (0.75 + 0.55 * target_pass(i))))
    return replace(draft, move_limit=max(MIN_MOVES, min(limit, CALIBRATION_BUDGET)))


def generate_ladder(seed: int = LADDER_SEED, n: int = N_LEVELS, progress=None) -> list[Level]:
    """Levels 1..n of the ladder for ``seed`` (deterministic; see the module docstring).

    ``progress``, if given, is called with each finished level (e.g. a tqdm ``update``).
    """
    levels = []
    for i in range(1, n + 1):
        levels.append(calibrate(level_draft(seed, i), i))
        if progress is not None:
            progress(levels[-1])
    return levels


def write_ladder(levels: list[Level], folder: str | Path) -> list[Path]:
    """Write ``levels`` as ``folder/level_001.json`` ...; return the paths."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i, level in enumerate(levels, start=1):
        path = folder / f"level_{i:03d}.json"
        write_level(level, path)
        paths.append(path)
    return paths


@lru_cache(maxsize=4)
def _committed(n: int) -> tuple[Level, ...]:
    folder = resources.files("sbi_churn.env") / "levels"
    out = []
    for i in range(1, n + 1):
        path = folder / f"level_{i:03d}.json"
        if not path.is_file():
            raise LevelError(
                str(path),
                "<file>",
                "is missing from the committed ladder; "
                "regenerate it with: sbi-churn ladder generate",
            )
        out.append(load_level(Path(str(path))))
    return tuple(out)


def ladder(n: int = N_LEVELS) -> list[Level]:
    """The committed ladder's first ``n`` levels (``env/levels/level_001.json`` ...)."""
    if not 1 <= n <= N_LEVELS:
        raise ValueError(f"n is {n}; the ladder has levels 1..{N_LEVELS}")
    return list(_committed(n))
