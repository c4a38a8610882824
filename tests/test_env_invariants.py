"""Random play never crashes and keeps the game's invariants (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")
hypothesis = pytest.importorskip("hypothesis")

from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from sbi_churn.env import BlastGame, ladder  # noqa: E402
from sbi_churn.env import effects as fx  # noqa: E402

LEVELS = (1, 12, 30, 77, 140)


def counts(game):
    return {k: int((game.kind == k).sum()) for k in range(6)}


# derandomize: the same examples on every run, so CI fails for a change and not for a draw
# (a random draw found the known crate bug below on one CI run and missed it on another).
@settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    level_index=st.sampled_from(LEVELS),
    seed=st.integers(0, 2**32),
    taps=st.lists(st.integers(0, 1023), min_size=1, max_size=14),
    budget=st.integers(1, 12),
    fidelity=st.sampled_from(["full", "planning"]),
)
def test_random_taps_keep_the_invariants(level_index, seed, taps, budget, fidelity):
    game = BlastGame(ladder(level_index)[-1], seed=seed, move_budget=budget, fidelity=fidelity)
    n = game.n_items
    for tap in taps:
        if game.done:
            break
        before, progress = counts(game), game.progress.copy()
        moves = game.moves_used
        assert game.action_mask().any()  # never stuck: reshuffles keep a target on the board
        _, done, info = game.step(tap)
        after = counts(game)
        made = info["booster_made"] is not None
        # Items never appear or vanish: every removed item respawns as a bubble.
        assert sum(after.values()) == n == len(game.pos)
        assert after[fx.BUBBLE] - before[fx.BUBBLE] == (
            -made + info["balloons_popped"] + info["crates_broken"] + info["boosters_fired"]
        )
        assert after[fx.CRATE] == before[fx.CRATE] - info["crates_broken"]
        assert after[fx.BALLOON] == before[fx.BALLOON] - info["balloons_popped"]
        assert sum(after[k] for k in fx.BOOSTERS) == (
            sum(before[k] for k in fx.BOOSTERS) + made - info["boosters_fired"]
        )
        assert (game.progress >= progress).all()  # goal counters never go backwards
        assert game.moves_used == moves + 1  # one move per tap
        assert done == (game.passed or game.moves_used == game.move_budget)
        assert game.passed == bool((game.progress >= game.goal_counts).all())
        assert np.isfinite(game.pos).all()
        assert (game.pos[:, 0] >= 0).all() and (game.pos[:, 0] <= game.width).all()
        assert (game.pos[:, 1] > 0).all()
    assert game.goals_cleared <= game.goals_required


def test_a_blast_removes_only_the_crates_it_breaks():
    game = BlastGame(ladder(30)[-1], seed=0, move_budget=6, fidelity="full")
    for tap in [0, 544, 0, 0, 0]:
        game.step(tap)
    before = counts(game)
    _, _, info = game.step(416)  # a rocket fires through a crate with hit points left
    assert info["boosters_fired"] == 1
    assert counts(game)[fx.CRATE] == before[fx.CRATE] - info["crates_broken"]
