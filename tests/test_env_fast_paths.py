"""The game's fast paths give what the plain computation gives: ``step_outcome`` (a planner's
last rollout move without the settle), the compact grid written by flat index, and the
touching pairs, group labels and touched items measured without a k-d tree."""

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
    grid = np.zeros((COMPACT_CHANNELS, G, G), dtype=np.float32)
    pos, kind = game.pos, game.kind
    col = np.floor(pos[:, 0] / game.width * G).astype(np.int64)
    row = np.floor((game.height - pos[:, 1]) / game.height * G).astype(np.int64)
    ok = (row >= 0) & (row < G) & (col >= 0) & (col < G)
    channel = np.where(kind == fx.CRATE, 9, np.where(kind >= fx.ROCKET, kind + 3, game.color))
    value = np.where(kind == fx.CRATE, game.hp / 3.0, np.where(kind == fx.BALLOON, 0.5, 1.0))
    grid[channel[ok], row[ok], col[ok]] = value[ok]
    balloon = ok & (kind == fx.BALLOON)
    grid[10, row[balloon], col[balloon]] = 1.0
    demand = game.goal_demand()
    for i in np.flatnonzero(ok):  # the goal channel item by item, from the goal panel
        if kind[i] == fx.BUBBLE:
            wanted = demand.bubbles_by_color[game.color[i]] > 0
        else:
            wanted = (kind[i] == fx.CRATE and demand.crates) or (
                kind[i] == fx.BALLOON and demand.balloons
            )
        if wanted:
            grid[11, row[i], col[i]] = 1.0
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


def test_each_tap_falls_in_the_compact_cell_of_its_grid_square():
    # The spatial policy head gives tap (r, c) the logit of cell (r // 2, c // 2): the compact
    # grid and the taps must cover the playfield the same way, for every level shape. One
    # bubble placed on each of the game's own tap points must land in that cell.
    from types import SimpleNamespace

    from sbi_churn.env.game import GoalDemand
    from sbi_churn.env.targets import GRID

    for level in (1, 60, 140):
        game = BlastGame(ladder()[level - 1], seed=0)
        demand = GoalDemand(np.zeros(len(game.level.colors), dtype=np.int64), False, False)
        for a in range(0, GRID * GRID, 7):
            one = SimpleNamespace(
                width=game.width,
                height=game.height,
                pos=game.tap_points[a : a + 1],
                kind=np.array([fx.BUBBLE]),
                color=np.array([0]),
                hp=np.zeros(1),
                goal_demand=lambda demand=demand: demand,
            )
            cells = np.argwhere(compact_grid(one)[0] > 0)
            assert cells.tolist() == [[(a // GRID) // 2, (a % GRID) // 2]], (level, a)


def _boards(n_boards: int = 40):
    """Boards met along random play at both fidelities, on early and late ladder levels."""
    rng = np.random.default_rng(7)
    boards = []
    for index, fidelity in ((3, "full"), (60, "planning"), (140, "planning"), (168, "full")):
        game = BlastGame(ladder()[index - 1], seed=index, move_budget=500, fidelity=fidelity)
        for _ in range(n_boards // 4):
            game.step(random_policy(game, rng))
            boards.append((game.pos.copy(), game.kind.copy(), game.color.copy()))
    return boards


def test_touching_pairs_match_a_kd_tree_query_and_group_labels_match_their_definition():
    from scipy.spatial import cKDTree

    for pos, kind, color in _boards():
        pairs = fx.touching_pairs(pos)
        assert (pairs[:, 0] < pairs[:, 1]).all()
        want = cKDTree(pos).query_pairs(fx.TOUCH)  # set of (i, j), i < j, distance <= TOUCH
        assert set(map(tuple, pairs.tolist())) == want
        labels = fx.group_labels(pos, kind, color)
        np.testing.assert_array_equal(labels, fx.touching_groups(pairs, kind, color))
        # The definition: same-colour touching bubbles, components of >= 2, lowest index.
        for i in np.flatnonzero(labels >= 0):
            assert kind[i] == fx.BUBBLE and labels[i] <= i and labels[labels[i]] == labels[i]
        for i, j in pairs.tolist():
            same_group = kind[i] == kind[j] == fx.BUBBLE and color[i] == color[j]
            assert (labels[i] == labels[j] >= 0) == same_group


def test_touching_a_group_is_what_the_touching_pairs_say():
    for pos, kind, color in _boards():
        pairs = fx.touching_pairs(pos)
        labels = fx.group_labels(pos, kind, color)
        for label in np.unique(labels[labels >= 0])[:5]:
            members = labels == label
            np.testing.assert_array_equal(fx.touching(pos, members), fx.touched_by(pairs, members))
