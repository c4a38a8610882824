"""The game's fast paths give what the plain computation gives: ``step_outcome`` (a planner's
last rollout move without the settle) and the compact grid written by flat index."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")

from sbi_churn.env import BlastGame, GameOverError, ladder
from sbi_churn.env import effects as fx
from sbi_churn.env.policies import random_policy
from sbi_churn.env.render import COMPACT_CHANNELS, COMPACT_GRID, compact_grid


def _plain_compact_grid(game) -> np.ndarray:
    """The compact grid by its definition: channel and value chosen per item kind."""
    G = COMPACT_GRID
    scale = G / max(game.width, game.height)
    ox, oy = (G - game.width * scale) / 2, (G - game.height * scale) / 2
    grid = np.zeros((COMPACT_CHANNELS, G, G), dtype=np.float32)
    pos, kind = game.pos, game.kind
    col = np.floor(ox + pos[:, 0] * scale).astype(np.int64)
    row = np.floor(oy + (game.height - pos[:, 1]) * scale).astype(np.int64)
    ok = (row >= 0) & (row < G) & (col >= 0) & (col < G)
    channel = np.where(kind == fx.CRATE, 9, np.where(kind >= fx.ROCKET, kind + 3, game.color))
    value = np.where(kind == fx.CRATE, game.hp / 3.0, np.where(kind == fx.BALLOON, 0.5, 1.0))
    grid[channel[ok], row[ok], col[ok]] = value[ok]
    balloon = ok & (kind == fx.BALLOON)
    grid[10, row[balloon], col[balloon]] = 1.0
    return grid


@pytest.mark.parametrize("fidelity", ["planning", "full"])
def test_step_outcome_gives_the_reward_and_end_step_gives(fidelity):
    for level in (30, 100, 140):
        game = BlastGame(ladder()[level - 1], seed=level, move_budget=12, fidelity=fidelity)
        rng = np.random.default_rng(level)
        while not game.done:
            snap = game.snapshot()
            action = random_policy(game, rng)
            outcome = game.step_outcome(action)
            game.restore(snap)
            reward, done, _ = game.step(action)
            assert outcome == (reward, done)


def test_a_game_left_mid_move_takes_no_move_until_restored():
    game = BlastGame(ladder()[29], seed=0)
    snap = game.snapshot()
    action = int(game.legal_actions()[0])
    game.step_outcome(action)
    with pytest.raises(GameOverError, match="mid-move"):
        game.step(action)
    with pytest.raises(GameOverError, match="mid-move"):
        game.snapshot()
    game.restore(snap)
    game.step(action)  # a restored game plays on


def test_compact_grid_matches_its_plain_definition_along_random_play():
    # Random taps make boosters, break crates and pop balloons, so every kind is written.
    kinds_seen = set()
    for level in range(1, 169, 11):
        game = BlastGame(ladder()[level - 1], seed=level, fidelity="planning")
        rng = np.random.default_rng(level)
        for _ in range(12):
            if game.done:
                break
            kinds_seen |= set(np.unique(game.kind).tolist())
            got = compact_grid(game)
            assert got.dtype == np.float32 and got.shape == (COMPACT_CHANNELS, 16, 16)
            assert got.tobytes() == _plain_compact_grid(game).tobytes()
            game.step(random_policy(game, rng))
    assert {fx.BUBBLE, fx.BALLOON, fx.CRATE, fx.ROCKET} <= kinds_seen
