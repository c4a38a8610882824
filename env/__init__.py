"""The blast puzzle game: pymunk physics behind a Gymnasium interface, and the level ladder.

An open stand-in for the paper's Angry Birds Dream Blast (Roohi et al. 2021, Section 4.1).

- :class:`BlastGame` (:mod:`.game`): the game without Gymnasium: ``step(tap)`` (the rules of a
  move: :mod:`.moves`), ``action_mask()``, ``legal_actions()`` (what a tap acts on:
  :mod:`.targets`), ``snapshot()`` / ``restore(snapshot, seed)`` for tree search,
  ``fidelity="full" | "planning"`` (:data:`.physics.FIDELITIES`).
- :class:`BlastPuzzleEnv` (:mod:`.gym_env`), registered as ``"sbi_churn/BlastPuzzle-v0"`` when
  this package is imported.
- Levels (:mod:`.levels`): :class:`Level`, :func:`load_level`, :class:`LevelError`; the ladder
  (:mod:`.ladder`): :func:`ladder`, :func:`generate_ladder`, :func:`write_ladder`.
- Reference policies (:mod:`.policies`).
- Compiled hot loops (:mod:`.kernels`, numba): touching groups, legal taps, tap resolution,
  respawns, the compact grid, a planner's tap draws; the numpy code they replace is the
  reference and the fallback, with the same results.

Additions beyond the agreed interface: ``BlastGame.reset(seed)``, ``legal_targets()`` (legal
actions and the item each acts on), ``resolve_tap(a)``, ``tap_items()``, ``tap_item(a)``,
``draw_target_tap(cdf, rng, max_draws)`` (a planner's rejection draw), ``group_labels()``,
``target_mask()``, ``goals_left``, ``goal_counts``, ``moves_left``,
``restore(..., reseed=)`` as an alias of ``seed``, and a writable ``fidelity`` attribute (a
planner may switch one game object between fidelities; snapshots are fidelity-free and carry
the labels and masks already computed, ``GameSnapshot.derived``). ``BlastPuzzleEnv`` also takes
``render_size`` (the people's frame, default 480 px). In compact mode ``image`` is
``Box(0, 1, (12, 16, 16), float32)``, channels first; ``vector`` is ``Box(0, 1, (20,))``.
``generate_ladder``'s ``seed`` defaults to the committed ladder's ``LADDER_SEED``.

Planning fidelity (:data:`.physics.FIDELITIES`): the same game with 3 physics steps of 1/20 s
and a 3-iteration solver per move (plus up to 24 while an item hangs over a row above the
top), instead of settling to rest (~20 steps of 1/30 s, 5 iterations). From a full-fidelity
state it predicts full fidelity's outcome of the next move about 3 times in 4 (goal units
alone about 5 in 6; ``benchmarks/bench_env.py``). Snapshots, restores and bit-identical
replays hold at both fidelities.
"""

from __future__ import annotations

from ._extras import gymnasium as gym  # first: a missing extra is named, not a module
from .game import BlastGame, GameSnapshot
from .gym_env import ENV_ID, BlastPuzzleEnv
from .ladder import LADDER_SEED, N_LEVELS, generate_ladder, is_spike, ladder, write_ladder
from .levels import Goal, Level, LevelError, load_level, write_level
from .moves import GameOverError, RewardWeights
from .physics import FIDELITIES
from .targets import N_ACTIONS

__all__ = [
    "ENV_ID",
    "FIDELITIES",
    "LADDER_SEED",
    "N_ACTIONS",
    "N_LEVELS",
    "BlastGame",
    "BlastPuzzleEnv",
    "GameOverError",
    "GameSnapshot",
    "Goal",
    "Level",
    "LevelError",
    "RewardWeights",
    "generate_ladder",
    "is_spike",
    "ladder",
    "load_level",
    "write_ladder",
    "write_level",
]

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="sbi_churn.env.gym_env:BlastPuzzleEnv")
