"""The type-grid population model simulated player by player (numpy), to check the mean field.

Each of ``n_players`` players draws its type once at level 1: skill ``s ~ N(0, skill_sd^2)``
(or, with ``skill="grid"``, one of the quadrature nodes of :class:`TypeGrid` with its weight,
which is the mean field's own skill distribution), persistence ``m`` from
:func:`persistence_pmf`, boredom ``b ~ Beta(alpha, beta)``. On each level every remaining
player attempts until it passes or has failed ``m + 1`` times; attempt ``k`` passes with
probability ``sigmoid((s + g (k-1) - d_l) / t)``. A player that fails out churns; one that passes
churns with probability ``b``; everyone else goes on to the next level. Nothing here is
mean-field: boredom is a per-player draw, so the test that these counts match
:func:`~sbi_churn.population.typegrid.level_rates` also checks the closed-form boredom of
survivors.

The loop runs over levels and, within a level, over attempt numbers, each step vectorised over
the players still trying, so the work is proportional to the attempts actually made. Each
player draws one uniform per level and passes on the first attempt at which its probability of
having failed every attempt so far drops below it (inverse CDF), so attempts need no random
numbers of their own and no exponentials (odds factorise into player, level and attempt).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .typegrid import DEFAULT_GRID, PopulationParams, TypeGrid, boredom_params, persistence_pmf

__all__ = ["PlayerSimulation", "simulate_players"]


@dataclass(frozen=True)
class PlayerSimulation:
    """Per-level counts of a player-by-player run, arrays of shape ``(n_levels,)``.

    Attributes
    ----------
    tried:
        Players who attempted the level.
    passed:
        Players who passed it.
    churned:
        Players who stopped after it (failed out, or bored after passing).
    inv_attempts_sum, inv_attempts_sq_sum:
        Sums over the level's players of ``x = 1{pass} / attempts`` and of ``x^2``.
    """

    tried: np.ndarray
    passed: np.ndarray
    churned: np.ndarray
    inv_attempts_sum: np.ndarray
    inv_attempts_sq_sum: np.ndarray

    @property
    def pass_rate(self) -> np.ndarray:
        """Mean ``1/attempts`` (0 if never passed) over players who tried the level."""
        return self.inv_attempts_sum / np.maximum(self.tried, 1)

    @property
    def churn_rate(self) -> np.ndarray:
        """Share of the level's players who stopped playing after it."""
        return self.churned / np.maximum(self.tried, 1)

    @property
    def pass_rate_se(self) -> np.ndarray:
        """Monte-Carlo standard error of :attr:`pass_rate` (sample sd / sqrt(n))."""
        n = np.maximum(self.tried, 2)
        var = (self.inv_attempts_sq_sum - n * self.pass_rate**2) / (n - 1)
        return np.sqrt(np.maximum(var, 0.0) / n)

    @property
    def churn_rate_se(self) -> np.ndarray:
        """Monte-Carlo standard error of :attr:`churn_rate` (binomial)."""
        c = self.churn_rate
        return np.sqrt(c * (1.0 - c) / np.maximum(self.tried, 1))

    @property
    def retention(self) -> np.ndarray:
        """Share of the starting players still playing after each level."""
        return (self.tried - self.churned) / self.tried[0]


def simulate_players(
    difficulty,
    params: PopulationParams,
    n_players: int,
    *,
    grid: TypeGrid = DEFAULT_GRID,
    skill: str = "normal",
    seed: int | np.random.Generator | None = None,
) -> PlayerSimulation:
    """Simulate ``n_players`` players through the levels of ``difficulty`` (shape ``(L,)``).

    ``skill="normal"`` draws skill from the continuous normal (so agreement with the mean field
    also checks the quadrature); ``skill="grid"`` draws it from the grid's nodes (so agreement
    checks the algebra alone). ``grid.max_failures`` caps persistence as in the mean field.
    """
    if skill not in ("normal", "grid"):
        raise ValueError(f"skill must be 'normal' or 'grid', not {skill!r}")
    rng = np.random.default_rng(seed)
    d = np.asarray(difficulty, dtype=float)
    n_levels = d.shape[0]
    p = PopulationParams(*(None if v is None else float(v) for v in params))
    if skill == "normal":
        s = rng.normal(0.0, p.skill_sd, n_players)
    else:
        z, w = grid.skill_nodes()
        s = p.skill_sd * z[rng.choice(z.size, size=n_players, p=w)]
    pmf = persistence_pmf(p.persistence_median, p.persistence_sd, grid.max_failures, xp=np)
    m = rng.choice(pmf.size, size=n_players, p=pmf / pmf.sum())
    alpha, beta = boredom_params(p.boredom_mean, p.boredom_concentration)
    b = rng.beta(alpha, beta, n_players)
    # Attempt k+1 fails with probability 1 / (1 + e^{s - d} e^{g k}) (logits over t): one exp
    # per player and level, then a constant factor per attempt.
    odds_player = np.exp(s / p.temperature)
    odds_level = np.exp(-d / p.temperature)
    learning = 0.0 if p.learning_rate is None else p.learning_rate
    odds_attempt = np.exp(learning / p.temperature * np.arange(grid.n_attempts))

    counts = np.zeros((5, n_levels))
    inv_k = np.r_[0.0, 1.0 / np.arange(1, grid.n_attempts + 1)]  # 1/attempts, 0 = never passed
    for level in range(n_levels):
        n = odds_player.size
        if n == 0:
            break
        # Inverse CDF with one uniform per player: it passes on the first attempt k at which
        # Q_k = prod_{j<=k} (1 - p_j) drops below u, so P(pass at k) = Q_{k-1} - Q_k.
        u, v = rng.random((2, n))  # v: the boredom draw after a pass
        odds = odds_player * odds_level[level]
        q = 1.0 / (1.0 + odds * odds_attempt[0])
        attempts = (q < u).astype(np.int64)  # attempt on which the player passed, 0 = none
        # After k+1 failures a player goes on only if it tolerates that many.
        trying = np.flatnonzero((attempts == 0) & (m > 0))
        q = q[trying]
        for k in range(1, grid.n_attempts):
            if trying.size == 0:
                break
            q = q / (1.0 + odds[trying] * odds_attempt[k])
            win = q < u[trying]
            attempts[trying[win]] = k + 1
            go_on = ~win & (m[trying] > k)
            trying, q = trying[go_on], q[go_on]
        by_attempts = np.bincount(attempts, minlength=inv_k.size)
        churn = (attempts == 0) | (v < b)
        counts[:, level] = (
            n,
            n - by_attempts[0],
            churn.sum(),
            by_attempts @ inv_k,
            by_attempts @ inv_k**2,
        )
        stay = ~churn
        odds_player, m, b = odds_player[stay], m[stay], b[stay]
    tried, passed, churned, inv_sum, inv_sq = counts
    return PlayerSimulation(
        tried=tried.astype(np.int64),
        passed=passed.astype(np.int64),
        churned=churned.astype(np.int64),
        inv_attempts_sum=inv_sum,
        inv_attempts_sq_sum=inv_sq,
    )
