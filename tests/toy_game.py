"""A tiny grid blast game with the :class:`sbi_churn.env.BlastGame` protocol, for the tests.

The agents (PPO, MCTS, the playtesting runner) only use the game through a small protocol:
``step(action) -> (reward, done, info)``, ``action_mask()``, ``legal_actions()``,
``snapshot()`` / ``restore(snapshot, seed)``, ``passed``, ``done``, ``moves_used``,
``move_budget``, ``goals_required``, ``goals_cleared`` and ``run_record()``. This module
implements that protocol on a small grid without physics, so the generic parts are testable in
milliseconds and independently of the real game.

Tests play it as ``AgentSpec(..., game=TOY)`` (:data:`TOY`, the name of :data:`TOY_GAME`, which
:func:`sbi_churn.agents.games.game_named` imports; ``conftest.py`` puts this folder on
``sys.path``, and spawned workers inherit it).

Rules
    A board of ``(rows, cols)`` cells, each holding a colour ``0..n_colours-1``; row 0 is the
    bottom. Tapping a cell that belongs to a 4-connected same-colour group of at least two cells
    removes the group; the cells above fall down and new cells, drawn from the game's spawn
    generator, fill each column from the top. The goal is to clear ``goal_units`` cells of
    colour 0 within ``move_budget`` taps.
Actions
    The 32 x 32 tap grid of the real game (1024 taps) laid over the board: tap ``a`` has grid
    coordinates ``(a // 32, a % 32)`` (row from the top, column), and hits the cell beneath it.
Rewards
    ``+1`` per goal unit cleared (capped at the goal), ``+5`` on passing, ``-5`` on failing,
    ``-0.01`` per move.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sbi_churn.agents.games import Game
from sbi_churn.agents.mcts import uniform_rollout_policy

__all__ = [
    "GRID",
    "N_ACTIONS",
    "TOY",
    "TOY_GAME",
    "ToyEnv",
    "ToyGame",
    "ToySnapshot",
    "make_toy_game",
    "toy_observation",
]

GRID = 32
N_ACTIONS = GRID * GRID


@dataclass(frozen=True)
class ToySnapshot:
    """A copy of the whole game state, spawn generator included."""

    board: np.ndarray
    moves_used: int
    goals_cleared: int
    done: bool
    passed: bool
    rng_state: dict


class ToyGame:
    """The toy blast game; see the module docstring for its rules.

    Parameters
    ----------
    board:
        ``(rows, cols)`` int array of colours, row 0 at the bottom.
    seed:
        Seeds the spawn generator.
    move_budget:
        Taps allowed.
    goal_units:
        Cells of colour 0 to clear.
    n_colours:
        Colours spawned cells are drawn from.
    """

    def __init__(
        self, board: np.ndarray, seed: int, move_budget: int, goal_units: int, n_colours: int = 3
    ) -> None:
        self.board = np.array(board, dtype=np.int64)
        self.rows, self.cols = self.board.shape
        self.move_budget = int(move_budget)
        self.goals_required = int(goal_units)
        self.n_colours = int(n_colours)
        self.rng = np.random.default_rng(seed)
        self.moves_used = 0
        self.goals_cleared = 0
        self.done = False
        self.passed = False
        # Which board cell each of the 1024 taps lands on (rows counted from the top).
        grid_rows = np.arange(GRID) * self.rows // GRID
        grid_cols = np.arange(GRID) * self.cols // GRID
        self._tap_cell = np.stack(
            np.meshgrid(self.rows - 1 - grid_rows, grid_cols, indexing="ij"), -1
        ).reshape(N_ACTIONS, 2)

    # -- the protocol -----------------------------------------------------------------------
    def step(self, action: int) -> tuple[float, bool, dict]:
        """Tap ``action``; return ``(reward, done, info)``. An invalid tap costs a move."""
        if self.done:
            raise RuntimeError("the game is over; restore a snapshot or start a new game")
        r, c = self._tap_cell[int(action)]
        group = self._group(r, c)
        reward = -0.01
        self.moves_used += 1
        if len(group) >= 2:
            colour = self.board[r, c]
            if colour == 0:
                before = self.goals_cleared
                self.goals_cleared = min(self.goals_required, before + len(group))
                reward += self.goals_cleared - before
            self._remove(group)
        self._reshuffle_if_stuck()
        if self.goals_cleared >= self.goals_required:
            self.done = self.passed = True
            reward += 5.0
        elif self.moves_used >= self.move_budget:
            self.done = True
            reward -= 5.0
        return reward, self.done, {"group_size": len(group)}

    def action_mask(self) -> np.ndarray:
        """``(1024,)`` bool: taps that land on a group of two or more cells."""
        valid = self._valid_cells()
        return valid[self._tap_cell[:, 0], self._tap_cell[:, 1]]

    def legal_actions(self) -> np.ndarray:
        """One canonical tap (the lowest index) per distinct group."""
        rows, cols = self._tap_cell[:, 0], self._tap_cell[:, 1]
        valid = self._valid_cells()[rows, cols]
        labels = self._labels()[rows, cols]
        taps = np.flatnonzero(valid)
        _, first = np.unique(labels[taps], return_index=True)
        return np.sort(taps[first]).astype(np.int64)

    def tap_cell(self, action: int) -> tuple[int, int]:
        """The board cell ``(row from the bottom, column)`` that tap ``action`` lands on."""
        r, c = self._tap_cell[int(action)]
        return int(r), int(c)

    def snapshot(self) -> ToySnapshot:
        return ToySnapshot(
            self.board.copy(),
            self.moves_used,
            self.goals_cleared,
            self.done,
            self.passed,
            self.rng.bit_generator.state,
        )

    def restore(self, snapshot: ToySnapshot, seed: int | None = None) -> None:
        """Return to ``snapshot``; a ``seed`` reseeds the spawn generator (else it is restored)."""
        self.board = snapshot.board.copy()
        self.moves_used = snapshot.moves_used
        self.goals_cleared = snapshot.goals_cleared
        self.done = snapshot.done
        self.passed = snapshot.passed
        if seed is None:
            self.rng.bit_generator.state = snapshot.rng_state
        else:
            self.rng = np.random.default_rng(seed)

    def run_record(self) -> dict:
        return {
            "passed": bool(self.passed),
            "moves_used": int(self.moves_used),
            "move_budget": int(self.move_budget),
            "goals_required": int(self.goals_required),
            "goals_cleared": int(self.goals_cleared),
        }

    # -- board mechanics --------------------------------------------------------------------
    def _labels(self) -> np.ndarray:
        labels = -np.ones(self.board.shape, dtype=np.int64)
        n = 0
        for r in range(self.rows):
            for c in range(self.cols):
                if labels[r, c] < 0:
                    for rr, cc in self._group(r, c):
                        labels[rr, cc] = n
                    n += 1
        return labels

    def _valid_cells(self) -> np.ndarray:
        b = self.board
        same = np.zeros(b.shape, dtype=bool)
        vertical = b[1:, :] == b[:-1, :]
        horizontal = b[:, 1:] == b[:, :-1]
        same[1:, :] |= vertical
        same[:-1, :] |= vertical
        same[:, 1:] |= horizontal
        same[:, :-1] |= horizontal
        return same

    def _group(self, r: int, c: int) -> list[tuple[int, int]]:
        colour = self.board[r, c]
        stack, seen = [(int(r), int(c))], {(int(r), int(c))}
        while stack:
            y, x = stack.pop()
            for yy, xx in ((y + 1, x), (y - 1, x), (y, x + 1), (y, x - 1)):
                if (
                    0 <= yy < self.rows
                    and 0 <= xx < self.cols
                    and (yy, xx) not in seen
                    and self.board[yy, xx] == colour
                ):
                    seen.add((yy, xx))
                    stack.append((yy, xx))
        return sorted(seen)

    def _reshuffle_if_stuck(self) -> None:
        # A board without any group would end the game silently; like the real game, redraw it.
        while not self._valid_cells().any():
            self.board = self.rng.integers(0, self.n_colours, size=self.board.shape)

    def _remove(self, group: list[tuple[int, int]]) -> None:
        gone = np.zeros(self.board.shape, dtype=bool)
        for r, c in group:
            gone[r, c] = True
        for c in range(self.cols):
            kept = self.board[~gone[:, c], c]
            fresh = self.rng.integers(0, self.n_colours, size=self.rows - kept.size)
            self.board[:, c] = np.concatenate([kept, fresh])


def toy_observation(game: ToyGame) -> dict[str, np.ndarray]:
    """The toy game's compact observation, channels first like the real game's: one-hot colours
    ``(n_colours, rows, cols)`` float32 (row 0 at the top, as on screen) and
    ``vector = [goals left, moves left]`` as fractions."""
    onehot = np.eye(game.n_colours, dtype=np.float32)[game.board[::-1]].transpose(2, 0, 1)
    vector = np.array(
        [
            1.0 - game.goals_cleared / game.goals_required,
            1.0 - game.moves_used / game.move_budget,
        ],
        dtype=np.float32,
    )
    return {"image": onehot, "vector": vector}


def make_toy_game(level: int, seed: int, move_budget_multiplier: float = 1.0) -> ToyGame:
    """Toy 'ladder': level ``n`` is a random 5 x 5 board with 3 colours (board from ``n``),
    goal ``4 + n`` cells of colour 0 and ``4 + n // 2`` moves (times the multiplier)."""
    board = np.random.default_rng(1000 + level).integers(0, 3, size=(5, 5))
    budget = max(1, round((4 + level // 2) * move_budget_multiplier))
    return ToyGame(board, seed=seed, move_budget=budget, goal_units=4 + level)


class ToyEnv:
    """A Gymnasium-style wrapper of :func:`make_toy_game` with the real environment's interface:
    ``reset(seed) -> (obs, info)``, ``step(a) -> (obs, reward, terminated, truncated, info)``,
    ``info["action_mask"]``, ``action_masks()`` and ``.game``."""

    def __init__(self, level: int, move_budget_multiplier: float = 1.0) -> None:
        self.level = level
        self.move_budget_multiplier = move_budget_multiplier
        self.game = make_toy_game(level, 0, move_budget_multiplier)

    def reset(self, seed: int | None = None, options: dict | None = None):
        self.game = make_toy_game(
            self.level, 0 if seed is None else seed, self.move_budget_multiplier
        )
        return toy_observation(self.game), {"action_mask": self.game.action_mask()}

    def step(self, action: int):
        reward, done, info = self.game.step(action)
        info = dict(info, action_mask=self.game.action_mask())
        return toy_observation(self.game), reward, done, False, info

    def action_masks(self) -> np.ndarray:
        return self.game.action_mask()


def _check_levels(levels: list[int], levels_folder: str | None) -> None:
    """Every positive level exists in the toy 'ladder'."""


#: The toy game as the agents use it (its baseline players both play uniformly random taps).
TOY_GAME = Game(
    make=lambda level, seed, multiplier, fidelity, folder: make_toy_game(level, seed, multiplier),
    observe=lambda game, obs_mode: toy_observation(game),
    make_env=lambda level, obs_mode, fidelity, multiplier, folder: ToyEnv(level, multiplier),
    check_levels=_check_levels,
    baseline_policy=lambda name: uniform_rollout_policy,
)
#: Its name for ``AgentSpec(game=...)`` and ``EnvSpec(game=...)``.
TOY = "toy_game:TOY_GAME"
