"""The compiled kernels (sbi_churn.env.kernels) give exactly what the numpy code they replace
gives: on boards met in play, on random boards (ties at the touching distance included), and
and whole games without them (tests/test_env_golden.py)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pymunk")
pytest.importorskip("gymnasium")

from hypothesis import given, settings
from hypothesis import strategies as st
from sbi_churn.env import BlastGame, kernels, ladder
from sbi_churn.env import effects as fx
from sbi_churn.env.policies import random_policy

pytestmark = pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")


def _games():
    """Games along random play, with and without obstacles and boosters, at both fidelities,
    yielded after every move."""
    rng = np.random.default_rng(11)
    for index, fidelity in ((2, "full"), (45, "planning"), (110, "planning"), (166, "full")):
        game = BlastGame(ladder()[index - 1], seed=index, move_budget=500, fidelity=fidelity)
        for k in range(12):
            if game.done:
                game.reset(k)
            game.step(random_policy(game, rng))
            yield game


def _legal_targets_numpy(game, monkeypatch):
    with monkeypatch.context() as m:
        m.setattr(kernels, "AVAILABLE", False)
        game._targets = game._taps = None  # labels stay: the same ones for both paths
        return game.legal_targets()


def test_the_kernels_use_the_games_constants():
    from sbi_churn.env.targets import GRID

    assert kernels._TOUCH2 == fx.TOUCH2 and kernels._GRID == GRID
    assert (kernels._BUBBLE, kernels._BALLOON, kernels._CRATE, kernels._ROCKET) == (
        fx.BUBBLE,
        fx.BALLOON,
        fx.CRATE,
        fx.ROCKET,
    )


def test_group_labels_and_legal_targets_equal_the_numpy_code_on_boards_from_play(monkeypatch):
    boosters = 0
    for game in _games():
        pos, kind, color = game.pos, game.kind, game.color
        labels = kernels.group_labels(pos, kind, color)
        np.testing.assert_array_equal(labels, fx.group_labels_numpy(pos, kind, color))
        assert labels.dtype == np.int64
        game._labels = None
        legal, items = game.legal_targets()
        want_legal, want_items = _legal_targets_numpy(game, monkeypatch)
        np.testing.assert_array_equal(legal, want_legal)
        np.testing.assert_array_equal(items, want_items)
        boosters += int((kind >= fx.ROCKET).sum())
    assert boosters > 0  # the boards had boosters, so their keys were exercised


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 60),
    seed=st.integers(0, 2**31 - 1),
    lattice=st.booleans(),
)
def test_group_labels_equal_the_numpy_code_on_random_boards(n, seed, lattice):
    rng = np.random.default_rng(seed)
    if lattice:  # items exactly TOUCH or a hair less or more apart: the boundary decides
        grid = rng.integers(0, 6, size=(n, 2)).astype(np.float64) * fx.TOUCH
        pos = grid + rng.choice([-1e-9, 0.0, 1e-9], size=(n, 2))
    else:
        pos = rng.uniform(0, 300, size=(n, 2))
    kind = rng.choice([fx.BUBBLE] * 6 + [fx.BALLOON, fx.CRATE, fx.ROCKET], size=n).astype(np.int8)
    color = rng.integers(0, 3, size=n).astype(np.int8)
    np.testing.assert_array_equal(
        kernels.group_labels(pos, kind, color), fx.group_labels_numpy(pos, kind, color)
    )


def test_respawn_stacks_items_as_the_numpy_code_does(monkeypatch):
    rng = np.random.default_rng(5)
    for game in _games():
        remove = rng.random(game.n_items) < 0.3
        state = game.snapshot()
        game._respawn(remove)
        compiled = game.pos.copy(), game.color.copy(), game.rng.bit_generator.state
        game.restore(state)
        with monkeypatch.context() as m:
            m.setattr(kernels, "AVAILABLE", False)
            game._respawn(remove)
        np.testing.assert_array_equal(game.pos, compiled[0])
        np.testing.assert_array_equal(game.color, compiled[1])
        assert game.rng.bit_generator.state == compiled[2]
        game.restore(state)


def test_compact_grid_equals_the_numpy_code(monkeypatch):
    from sbi_churn.env.render import compact_grid

    kinds = set()
    for game in _games():
        compiled = compact_grid(game)
        with monkeypatch.context() as m:
            m.setattr(kernels, "AVAILABLE", False)
            reference = compact_grid(game)
        assert compiled.dtype == reference.dtype and compiled.shape == reference.shape
        np.testing.assert_array_equal(compiled, reference)
        kinds |= set(np.unique(game.kind).tolist())
    assert {fx.BUBBLE, fx.CRATE, fx.BALLOON} <= kinds  # every channel's rule was exercised


def test_a_popped_group_hits_the_crates_and_balloons_the_numpy_code_finds():
    hits = 0
    for game in _games():
        pos, kind, color, labels = game.pos, game.kind, game.color, game.group_labels()
        for t in np.unique(labels[labels >= 0]):
            popped, balloons, crates = kernels.pop_group(pos, kind, color, labels, t)
            near = fx.touching(pos, labels == labels[t])
            np.testing.assert_array_equal(popped, labels == labels[t])
            np.testing.assert_array_equal(
                balloons, near & (kind == fx.BALLOON) & (color == color[t])
            )
            np.testing.assert_array_equal(crates, near & (kind == fx.CRATE))
            hits += int(balloons.sum() + crates.sum())
    assert hits > 0


def test_every_tap_resolves_to_the_item_the_numpy_code_picks(monkeypatch):
    misses = 0
    for game in list(_games())[::6]:
        compiled = [game.resolve_tap(a) for a in range(1024)]
        with monkeypatch.context() as m:
            m.setattr(kernels, "AVAILABLE", False)
            assert [game.resolve_tap(a) for a in range(1024)] == compiled
        misses += sum(missed for _, missed in compiled)
    assert misses > 0  # taps off every target snapped, so that branch was compared too
