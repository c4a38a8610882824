"""The blast puzzle game itself, without Gymnasium: :class:`BlastGame`.

A play of a level is a sequence of taps, each one move: the tap acts on the nearest group or
booster (:mod:`sbi_churn.env.targets`), and the move pops, blasts, respawns and settles the pile
(:mod:`sbi_churn.env.moves`). The level is passed when every goal is met within
``move_budget`` moves.

:class:`BlastGame` is assembled from three parts, one module each: this one holds the game's
state (the board's arrays, the goals' progress, the moves used) with its snapshots and
restores for tree search; :class:`~sbi_churn.env.targets.TapTargets` says what a tap acts on;
:class:`~sbi_churn.env.moves.MoveRules` plays a move.

Randomness (spawn colours, spawn jitter, rocket directions, reshuffles) comes only from the
game's generator, seeded by ``seed``; the starting board comes from the level's own seed, so
every episode of a level starts on the same board.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import effects as fx
from .board import initial_board
from .levels import Level, load_level
from .moves import GameOverError, MoveRules, RewardWeights
from .physics import FIDELITIES, RADIUS, Pile
from .targets import TapTargets

__all__ = ["BlastGame", "GameSnapshot", "GoalDemand"]


@dataclass(frozen=True)
class GoalDemand:
    """The goals' remaining demand (:meth:`BlastGame.goal_demand`).

    ``bubbles_by_color``: ``(n_colors,)`` bubbles still wanted of each of the level's colours;
    ``crates`` / ``balloons``: whether a crate or balloon goal is still open.
    """

    bubbles_by_color: np.ndarray
    crates: bool
    balloons: bool


@dataclass(frozen=True, slots=True)
class GameSnapshot:
    """Everything that determines a game's future given its generator: picklable arrays.

    ``pos`` ``(n, 2)`` px; ``kind``, ``color``, ``hp``, ``aux`` ``(n,)`` int8 (see
    :mod:`~sbi_churn.env.effects`); ``progress`` ``(n_goals,)`` uncapped goal units done;
    ``rng_state`` the generator's ``bit_generator.state``. ``derived``: what the game had
    already computed from these arrays (touching pairs, group labels, target mask, tap items;
    any may be None), so a restore does not compute it again; read-only, never part of the
    state's meaning.
    """

    pos: np.ndarray
    kind: np.ndarray
    color: np.ndarray
    hp: np.ndarray
    aux: np.ndarray
    progress: np.ndarray
    moves_used: int
    passed: bool
    done: bool
    rng_state: dict
    derived: tuple | None = None


class BlastGame(TapTargets, MoveRules):
    """One play of one level: the rules of a move are in :mod:`sbi_churn.env.moves`, what a tap
    acts on in :mod:`sbi_churn.env.targets`.

    Parameters
    ----------
    level: a :class:`Level`, a level dict or a path to a level JSON file.
    seed: seeds the game's generator (spawns, rocket directions, reshuffles).
    move_budget: moves allowed; default the level's human ``move_limit``.
    fidelity: ``"full"`` or ``"planning"`` physics (:data:`~sbi_churn.env.physics.FIDELITIES`);
        may be changed between moves.
    reward_weights: the reward terms.
    """

    def __init__(
        self,
        level,
        seed: int,
        move_budget: int | None = None,
        fidelity: str = "full",
        reward_weights: RewardWeights | None = None,
    ) -> None:
        self.level: Level = load_level(level)
        if fidelity not in FIDELITIES:
            raise ValueError(f"fidelity is {fidelity!r}; expected one of {list(FIDELITIES)}")
        self.fidelity = fidelity
        self.move_budget = int(self.level.move_limit if move_budget is None else move_budget)
        if self.move_budget < 1:
            raise ValueError(f"move_budget is {self.move_budget}; expected >= 1")
        self.reward_weights = reward_weights or RewardWeights()
        lv = self.level
        self.width = lv.columns * 2 * RADIUS + 0.5 * RADIUS
        self.height = lv.rows * 2 * RADIUS
        self._start = initial_board(lv, self.width, self.height)
        self.n_items = len(self._start[1])
        # Crates and balloons are only ever placed by the level (a respawn makes a bubble).
        self._has_obstacles = bool(np.isin(self._start[1], (fx.CRATE, fx.BALLOON)).any())
        self.pile = Pile(self.n_items, self.width, self.height)
        self._init_taps()
        self._weights_cdf = np.cumsum(lv.spawn_weights) / sum(lv.spawn_weights)
        self._goal_color = np.array(
            [lv.colors.index(g.color) if g.type == "color" else -1 for g in lv.goals]
        )
        self._goal_type = [g.type for g in lv.goals]
        self._goal_count = np.array([g.count for g in lv.goals])
        self._goal_count_list = [int(g.count) for g in lv.goals]
        self._demand: tuple | None = None  # (progress, GoalDemand) last computed
        self._n_colors = len(lv.colors)
        self.goals_required = int(self._goal_count.sum())
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Start a new play of the level on its starting board, generator seeded by ``seed``."""
        pos, kind, color, hp = self._start
        self.pos, self.kind, self.color, self.hp = pos.copy(), kind.copy(), color.copy(), hp.copy()
        self.aux = np.zeros(self.n_items, dtype=np.int8)
        self.progress = np.zeros(len(self._goal_count), dtype=np.int64)
        self.moves_used = 0
        self.passed = False
        self.done = False
        self.rng = np.random.default_rng(seed)
        self._labels = self._targets = self._taps = self._sq = None
        self._unsettled = False  # set by step_outcome(): the board is mid-move

    def snapshot(self) -> GameSnapshot:
        """The game's state as a :class:`GameSnapshot` (a few µs: array copies)."""
        if self._unsettled:
            raise GameOverError("this game was left mid-move by step_outcome(); no snapshot")
        return GameSnapshot(
            self.pos.copy(),
            self.kind.copy(),
            self.color.copy(),
            self.hp.copy(),
            self.aux.copy(),
            self.progress.copy(),
            self.moves_used,
            self.passed,
            self.done,
            self.rng.bit_generator.state,
            self._derived(),
        )

    def _derived(self) -> tuple | None:
        """The cached ``(pairs, labels, targets, taps)`` of the current state, read-only
        (shared between the game and its snapshots, so they must never be written)."""
        if self._labels is None:
            return None
        for a in (self._pairs, self._labels, self._targets, self._taps):
            if a is not None:
                a.setflags(write=False)
        return (self._pairs, self._labels, self._targets, self._taps)

    def restore(
        self, snapshot: GameSnapshot, seed: int | None = None, *, reseed: int | None = None
    ) -> None:
        """Bring the game back to ``snapshot``. With ``seed`` (alias ``reseed``) not None the
        generator is reseeded instead of restored, so a planner simulating from a snapshot
        never sees the real game's future draws. Restoring the same snapshot (and seed) and
        playing the same taps gives bit-identical results, and so does the original game."""
        s = snapshot
        self.pos, self.kind, self.color = s.pos.copy(), s.kind.copy(), s.color.copy()
        self.hp, self.aux, self.progress = s.hp.copy(), s.aux.copy(), s.progress.copy()
        self.moves_used, self.passed, self.done = s.moves_used, s.passed, s.done
        seed = reseed if seed is None else seed
        if seed is None:
            self.rng.bit_generator.state = s.rng_state
        else:
            self.rng = np.random.default_rng(seed)
        self._labels = self._targets = self._taps = self._sq = None
        self._unsettled = False
        derived = getattr(s, "derived", None)  # absent from snapshots pickled before it existed
        if derived is not None:
            self._pairs, self._labels, self._targets, self._taps = derived

    @property
    def goals_cleared(self) -> int:
        """Goal units done, each goal capped at its count (Python ints over a level's handful
        of goals: cheaper than numpy calls)."""
        return sum(map(min, self.progress.tolist(), self._goal_count_list))

    @property
    def goal_counts(self) -> np.ndarray:
        """Goal units required per goal, ``(n_goals,)``."""
        return self._goal_count

    @property
    def goals_left(self) -> np.ndarray:
        """Goal units still to do per goal, ``(n_goals,)``."""
        return np.maximum(self._goal_count - self.progress, 0)

    @property
    def moves_left(self) -> int:
        return self.move_budget - self.moves_used

    def goal_demand(self) -> GoalDemand:
        """What the goals still need, as a policy sees it on the goal panel (read-only; the
        same object while the goals' progress stays the same)."""
        done = tuple(self.progress.tolist())
        cached = self._demand
        if cached is not None and cached[0] == done:
            return cached[1]
        left = [max(c - d, 0) for c, d in zip(self._goal_count_list, done, strict=True)]
        colors = np.zeros(len(self.level.colors), dtype=np.int64)
        for c, gtype, n in zip(self._goal_color.tolist(), self._goal_type, left, strict=True):
            if gtype == "color":
                colors[c] += n
        colors.setflags(write=False)
        wanted = {t for t, n in zip(self._goal_type, left, strict=True) if n > 0}
        demand = GoalDemand(colors, "crate" in wanted, "balloon" in wanted)
        self._demand = (done, demand)
        return demand

    def run_record(self) -> dict:
        """What a Runs-table row needs from this play."""
        return {
            "passed": bool(self.passed),
            "moves_used": int(self.moves_used),
            "move_budget": int(self.move_budget),
            "goals_required": self.goals_required,
            "goals_cleared": self.goals_cleared,
        }
