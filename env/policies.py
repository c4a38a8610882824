"""Reference policies for tests and benchmarks: ``(game, rng) -> action``.

- :func:`random_policy`: a uniformly random distinct group or booster (one canonical tap
  each, :meth:`BlastGame.legal_actions`).
- :func:`largest_group_policy`: the tap that pops the most bubbles (boosters count by the
  size of their blast is not known ahead, so a booster counts as a group of 6).
- :func:`goal_greedy_policy`: the tap that advances the goals most this move (goal bubbles
  popped, crates and balloons touched), ties broken by group size; boosters are used when
  no group advances a goal.
"""

from __future__ import annotations

import numpy as np

from . import effects as fx
from .game import BlastGame

__all__ = ["POLICIES", "goal_greedy_policy", "largest_group_policy", "random_policy"]

BOOSTER_VALUE = 6.0


def random_policy(game: BlastGame, rng: np.random.Generator) -> int:
    """A uniformly random legal action."""
    legal = game.legal_actions()
    return int(legal[rng.integers(len(legal))])


def _targets(game: BlastGame) -> tuple[np.ndarray, np.ndarray]:
    """Legal actions and the item each acts on."""
    return game.legal_targets()


def largest_group_policy(game: BlastGame, rng: np.random.Generator) -> int:
    """The legal action popping the largest group (random among ties)."""
    legal, items = _targets(game)
    labels = game.group_labels()
    sizes = np.bincount(labels[labels >= 0], minlength=game.n_items)
    score = np.where(labels[items] >= 0, sizes[np.maximum(labels[items], 0)], BOOSTER_VALUE)
    best = np.flatnonzero(score == score.max())
    return int(legal[best[rng.integers(len(best))]])


def goal_greedy_policy(game: BlastGame, rng: np.random.Generator) -> int:
    """The legal action with the most goal progress this move (see the module docstring)."""
    legal, items = _targets(game)
    labels = game.group_labels()
    sizes = np.bincount(labels[labels >= 0], minlength=game.n_items)
    demand = game.goal_demand()
    goal_colors = {int(c) for c in np.flatnonzero(demand.bubbles_by_color)}
    want_crates, want_balloons = demand.crates, demand.balloons
    kind, color, pairs = game.kind, game.color, game.touching_pairs
    score = np.zeros(len(legal))
    for k, item in enumerate(items.tolist()):
        if labels[item] < 0:  # a booster: worth a big group, more once goals are scarce
            score[k] = BOOSTER_VALUE * (1.0 + 0.5 * (len(goal_colors) == 0))
            continue
        members = labels == labels[item]
        size = sizes[labels[item]]
        gain = size if int(color[item]) in goal_colors else 0.0
        near = fx.touched_by(pairs, members)
        if want_crates:
            gain += 1.5 * (near & (kind == fx.CRATE)).sum()
        if want_balloons:
            gain += 2.0 * (near & (kind == fx.BALLOON) & (color == color[item])).sum()
        # Big groups make boosters, so size breaks ties and counts a little on its own.
        score[k] = 10.0 * gain + size + (5.0 if size >= fx.ROCKET_MIN else 0.0)
    best = np.flatnonzero(score == score.max())
    return int(legal[best[rng.integers(len(best))]])


POLICIES = {
    "random": random_policy,
    "largest_group": largest_group_policy,
    "goal_greedy": goal_greedy_policy,
}
