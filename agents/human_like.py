"""Human-like players: bounded-rational choice among the moves a person can see.

Unlike the AI agents, a human-like player does no search and learns nothing: it looks at the
board, values each available move by what is visible — goal bubbles it would pop, obstacles it
would hit, the group's size, whether it makes a booster, whether it fires one — and picks a
move by a softmax whose temperature falls with skill:

.. math::

    u_a = w^\\top \\phi_a, \\qquad
    P(a \\mid s) = \\frac{\\exp(u_a / T(s))}{\\sum_b \\exp(u_b / T(s))}, \\qquad
    T(s) = T_0 \\, e^{-k s},

with :math:`\\phi_a` the visible features of move :math:`a` (:func:`visible_move_features`),
weights :math:`w` and temperature settings in :class:`HumanLikeSettings`. A skill of 0 is an
average player; high skill is near-greedy on the utility, low skill close to random. The player
gets the human move limit (the level's ``move_limit``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from sbi_churn.env import BlastGame
from sbi_churn.env import effects as fx

__all__ = ["FEATURE_NAMES", "HumanLikePlayer", "HumanLikeSettings", "visible_move_features"]

FEATURE_NAMES = ("goal_bubbles", "obstacles", "group_size", "makes_booster", "booster_power")
#: Blast strength of a fired booster as a person would rate it, by kind.
BOOSTER_POWER = {fx.ROCKET: 1.0, fx.BOMB: 1.5, fx.COLOR_BOMB: 2.0}


@dataclass(frozen=True)
class HumanLikeSettings:
    """Utility weights (per feature of :data:`FEATURE_NAMES`) and the temperature law."""

    goal_bubbles: float = 1.0
    obstacles: float = 2.0
    group_size: float = 0.2
    makes_booster: float = 1.5
    booster_power: float = 3.0
    base_temperature: float = 1.5
    skill_slope: float = 0.9

    def weights(self) -> np.ndarray:
        return np.array([getattr(self, name) for name in FEATURE_NAMES])

    def temperature(self, skill: float) -> float:
        """``T(s) = T0 exp(-k s)``."""
        return float(self.base_temperature * np.exp(-self.skill_slope * skill))

    def to_dict(self) -> dict:
        return asdict(self)


def visible_move_features(game: BlastGame) -> tuple[np.ndarray, np.ndarray]:
    """The legal moves and their visible features.

    Returns
    -------
    legal:
        ``(m,)`` canonical taps, one per distinct group or booster.
    features:
        ``(m, 5)`` columns as :data:`FEATURE_NAMES`: goal bubbles popped (capped by what the
        colour's goals still need), obstacles hit that a goal still needs (crates touched,
        same-colour balloons touched), group size, 1 if the group makes a booster (size >= 5),
        and the booster's power if the move fires one (0 for groups).
    """
    legal, items = game.legal_targets()
    labels, kind, color = game.group_labels(), game.kind, game.color
    n_groups = int(labels.max()) + 1 if labels.size and labels.max() >= 0 else 0
    sizes = np.bincount(labels[labels >= 0], minlength=n_groups)

    demand = game.goal_demand()  # every colour of the level, on the board or not
    color_left = demand.bubbles_by_color.astype(float)
    crates_wanted, balloons_wanted = demand.crates, demand.balloons

    # Obstacles each group touches, counted once per (group, obstacle) from the touch pairs.
    pairs = game.touching_pairs
    both = np.concatenate([pairs, pairs[:, ::-1]]) if len(pairs) else np.zeros((0, 2), int)
    a, b = both[:, 0], both[:, 1]
    grouped = labels[a] >= 0
    useful = np.zeros(len(both), dtype=bool)
    if crates_wanted:
        useful |= kind[b] == fx.CRATE
    if balloons_wanted:
        useful |= (kind[b] == fx.BALLOON) & (color[b] == color[a])
    hits = np.unique(np.stack([labels[a], b], axis=1)[grouped & useful], axis=0)
    obstacles_of_group = (
        np.bincount(hits[:, 0], minlength=n_groups) if len(hits) else np.zeros(n_groups)
    )

    group = labels[items]
    is_group = group >= 0
    g = np.maximum(group, 0)
    features = np.zeros((len(legal), len(FEATURE_NAMES)))
    size = np.where(is_group, sizes[g] if n_groups else 0, 0)
    features[:, 0] = np.where(is_group, np.minimum(size, color_left[color[items]]), 0)
    features[:, 1] = np.where(is_group, obstacles_of_group[g] if n_groups else 0, 0)
    features[:, 2] = size
    features[:, 3] = is_group & (size >= fx.ROCKET_MIN)
    features[:, 4] = [
        BOOSTER_POWER.get(int(k), 0.0) if not ig else 0.0
        for k, ig in zip(kind[items], is_group, strict=True)
    ]
    return legal, features


class HumanLikePlayer:
    """A human-like policy at one skill: ``player(game, rng) -> tap``.

    Parameters
    ----------
    skill:
        On the cohort's skill scale (average player 0, standard deviation 1).
    settings:
        Utility weights and temperature law.
    """

    def __init__(self, skill: float, settings: HumanLikeSettings = HumanLikeSettings()) -> None:
        self.skill = float(skill)
        self.settings = settings
        self._weights = settings.weights()
        self._temperature = settings.temperature(self.skill)

    def probabilities(self, game: BlastGame) -> tuple[np.ndarray, np.ndarray]:
        """Legal taps and the probability of choosing each."""
        legal, features = visible_move_features(game)
        utility = features @ self._weights / self._temperature
        utility -= utility.max()
        p = np.exp(utility)
        return legal, p / p.sum()

    def __call__(self, game: BlastGame, rng: np.random.Generator) -> int:
        legal, p = self.probabilities(game)
        return int(legal[rng.choice(len(legal), p=p)])
