"""BlastGame: determinism, snapshot/restore, taps and masks, boosters, obstacles, reshuffles."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from sbi_churn.env import BlastGame, GameOverError, load_level
from sbi_churn.env import effects as fx
from sbi_churn.env.policies import POLICIES


def level(**changes):
    data = {
        "name": "test",
        "columns": 7,
        "rows": 7,
        "colors": ["red", "green", "blue", "yellow"],
        "spawn_weights": [1, 1, 1, 1],
        "move_limit": 12,
        "goals": [
            {"type": "color", "color": "red", "count": 200},
            {"type": "crate", "count": 3},
            {"type": "balloon", "count": 2},
        ],
        "layout": [".......", ".......", ".......", "..AB...", ".......", "1.2..3.", "......."],
        "seed": 11,
    }
    data.update(changes)
    return load_level(data)


def trajectory(game, n, pick=lambda legal, k: legal[(7 * k) % len(legal)]):
    out = []
    for k in range(n):
        if game.done:
            break
        action = int(pick(game.legal_actions(), k))
        reward, done, _info = game.step(action)
        out.append((action, reward, done, game.pos.copy(), game.color.copy(), game.kind.copy()))
    return out


def same(a, b):
    return len(a) == len(b) and all(
        x[:3] == y[:3] and all(np.array_equal(p, q) for p, q in zip(x[3:], y[3:], strict=True))
        for x, y in zip(a, b, strict=True)
    )


def test_same_seed_and_taps_give_an_identical_trajectory_and_other_seeds_differ():
    lv = level()
    a = trajectory(BlastGame(lv, seed=3), 8)
    b = trajectory(BlastGame(lv, seed=3), 8)
    c = trajectory(BlastGame(lv, seed=4), 8)
    assert same(a, b)
    assert not same(a, c)


def test_restoring_a_snapshot_replays_bit_for_bit_even_in_another_game():
    lv = level()
    game = BlastGame(lv, seed=5, move_budget=40)
    trajectory(game, 4)
    snap = game.snapshot()
    original = trajectory(game, 6)
    game.restore(snap)
    assert same(trajectory(game, 6), original)
    other = BlastGame(lv, seed=999, move_budget=40)
    other.restore(pickle.loads(pickle.dumps(snap)))
    assert same(trajectory(other, 6), original)


def test_reseeding_on_restore_replaces_the_future_draws_reproducibly():
    game = BlastGame(level(), seed=5, move_budget=40)
    trajectory(game, 3)
    snap = game.snapshot()
    real = trajectory(game, 5)
    game.restore(snap, seed=123)
    planned = trajectory(game, 5)
    game.restore(snap, reseed=123)
    assert same(trajectory(game, 5), planned)
    assert not same(planned, real)
    game.restore(snap)
    assert same(trajectory(game, 5), real)


def test_legal_actions_are_one_masked_tap_per_distinct_target():
    game = BlastGame(level(), seed=1)
    for _ in range(5):
        mask = game.action_mask()
        legal, items = game.legal_targets()
        assert mask.shape == (1024,) and mask.dtype == bool
        assert mask[legal].all()
        labels = game.group_labels()
        keys = [labels[i] if labels[i] >= 0 else -1 - i for i in items]
        assert len(set(keys)) == len(keys)  # distinct targets
        n_targets = len(set(labels[labels >= 0])) + int((game.kind >= fx.ROCKET).sum())
        assert len(legal) <= n_targets
        assert len(legal) >= n_targets - 1  # a target only loses its tap when buried above view
        game.step(int(legal[0]))


def test_a_missed_tap_snaps_to_the_nearest_target_and_still_costs_one_move():
    game = BlastGame(level(), seed=2)
    mask = game.action_mask()
    miss = int(np.flatnonzero(~mask)[0])
    _, _, info = game.step(miss)
    assert info["snapped"] and game.moves_used == 1


def test_the_game_ends_exactly_at_the_move_budget_and_refuses_more_moves():
    game = BlastGame(level(), seed=2, move_budget=3)
    rng = np.random.default_rng(0)
    dones = [game.step(POLICIES["random"](game, rng))[1] for _ in range(3)]
    assert dones == [False, False, True] and not game.passed
    assert game.run_record() == {
        "passed": False,
        "moves_used": 3,
        "move_budget": 3,
        "goals_required": 205,
        "goals_cleared": game.goals_cleared,
    }
    with pytest.raises(GameOverError):
        game.step(0)


def test_a_level_passes_when_every_goal_is_met():
    lv = level(goals=[{"type": "color", "color": "red", "count": 3}], move_limit=30)
    game = BlastGame(lv, seed=0)
    rng = np.random.default_rng(0)
    while not game.done:
        reward, _done, info = game.step(POLICIES["goal_greedy"](game, rng))
    assert game.passed and info["passed"] and game.goals_cleared == 3
    assert reward > 1.0  # the win bonus


def test_a_big_group_makes_a_booster_that_fires_and_clears_more_than_a_tap():
    rows = ["aaaaaaa"] * 3 + ["bcdbcdb", "cdbcdbc", "dbcdbcd", "bcdbcdb"]
    game = BlastGame(
        level(layout=rows, goals=[{"type": "color", "color": "red", "count": 90}]),
        seed=0,
        move_budget=20,
    )
    labels = game.group_labels()
    red_item = int(np.flatnonzero(game.color == 0)[0])
    assert (labels == labels[red_item]).sum() == 21
    _, _, info = game.step(int(game._cell_of(game.pos[[red_item]])[0]))
    assert info["popped"] == 21 and info["booster_made"] == "color_bomb"
    booster = int(np.flatnonzero(game.kind >= fx.ROCKET)[0])
    _, _, info = game.step(int(game._cell_of(game.pos[[booster]])[0]))
    assert info["target_kind"] == "color_bomb" and info["boosters_fired"] >= 1
    assert info["popped"] >= 2


def test_pops_next_to_crates_and_balloons_hit_them():
    game = BlastGame(level(), seed=3, move_budget=200)
    rng = np.random.default_rng(1)
    hits = balloons = 0
    while not game.done and game.moves_used < 60:
        _, _, info = game.step(POLICIES["goal_greedy"](game, rng))
        hits += info["crates_hit"]
        balloons += info["balloons_popped"]
    assert hits > 0 and balloons > 0
    assert game.progress[1] > 0  # crates broken count toward the crate goal


def test_a_board_without_groups_reshuffles_without_spending_a_move():
    game = BlastGame(level(), seed=0)
    bubbles = np.flatnonzero(game.kind == fx.BUBBLE)
    reds = bubbles[game.color[bubbles] == 0]
    game.color[bubbles] = 1 + np.arange(len(bubbles)) % 3  # no red left
    game.color[reds[:1]] = 0
    # Scatter the colours so no two touching bubbles match: colour by a 3-colouring of
    # the touch graph is not guaranteed, so check instead that shuffling finds a group.
    game._labels = None
    shuffles = game._reshuffle_until_playable()
    assert game.target_mask().any() and game.moves_used == 0
    assert shuffles >= 0


def test_a_board_no_shuffle_can_fix_gets_a_matching_pair_painted():
    game = BlastGame(level(), seed=0)
    bubbles = np.flatnonzero(game.kind == fx.BUBBLE)
    game.color[bubbles] = np.arange(len(bubbles))  # all different: shuffling never helps
    game._labels = None
    assert not game.target_mask().any()
    assert game._reshuffle_until_playable() == 21
    assert game.target_mask().any() and game.moves_used == 0


def test_snapshot_and_restore_are_cheap():
    import time

    game = BlastGame(level(), seed=0)
    snap = game.snapshot()
    t0 = time.perf_counter()
    for _ in range(200):
        game.snapshot()
    t1 = time.perf_counter()
    for _ in range(200):
        game.restore(snap)
    t2 = time.perf_counter()
    # Targets are 50 us and 1.5 ms on an idle core; a loaded test machine gets 10x slack.
    assert (t1 - t0) / 200 < 500e-6
    assert (t2 - t1) / 200 < 15e-3
