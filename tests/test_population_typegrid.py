"""The mean-field type-grid model against the same model simulated player by player."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from sbi_churn.population.player_sim import simulate_players
from sbi_churn.population.typegrid import (
    DEFAULT_GRID,
    PopulationParams,
    TypeGrid,
    level_rates,
    persistence_pmf,
)

N_PLAYERS = 100_000
N_LEVELS = 50
# An exact attempt axis (every block one attempt): the player-by-player simulation checks the
# algebra and the quadrature; the blocked default is checked against a long exact axis below.
EXACT = TypeGrid(n_skill=8, max_failures=40, exact_attempts=41)

# Several corners of the parameter space: a forgiving ladder, an impatient population with
# strong boredom heterogeneity, and a persistent, fast-learning one on hard levels.
SETTINGS = {
    "typical": (PopulationParams(1.0, 0.2, 6.0, 0.8, 0.02, 40.0), 0.0, 1.0),
    "impatient": (PopulationParams(0.6, 0.05, 1.5, 1.2, 0.10, 3.0), -1.0, 0.7),
    "persistent": (PopulationParams(1.5, 0.5, 15.0, 0.5, 0.005, 200.0), 1.5, 1.5),
}


def _ladder(seed: int, shift: float, spread: float) -> np.ndarray:
    return shift + spread * np.random.default_rng(seed).normal(size=N_LEVELS)


def _mean_field(difficulty, params, grid=EXACT):
    return {k: np.asarray(v, dtype=float) for k, v in level_rates(difficulty, params, grid).items()}


@pytest.mark.parametrize("skill", ["grid", "normal"])
@pytest.mark.parametrize("name", sorted(SETTINGS))
def test_mean_field_rates_equal_player_simulation_within_4_mc_standard_errors(name, skill):
    params, shift, spread = SETTINGS[name]
    difficulty = _ladder(len(name), shift, spread)
    exact = _mean_field(difficulty, params)
    sim = simulate_players(difficulty, params, N_PLAYERS, grid=EXACT, skill=skill, seed=7)
    assert sim.tried[-1] > 1000, "the ladder must keep enough players to test every level"
    # The rates are computed from the survivors the simulation itself produced, so the
    # per-level standard errors are those of a mean over sim.tried[l] players.
    z_pass = (sim.pass_rate - exact["pass_rate"]) / sim.pass_rate_se
    z_churn = (sim.churn_rate - exact["churn_rate"]) / sim.churn_rate_se
    assert np.all(np.abs(z_pass) < 4), (
        f"pass rate off at levels {np.flatnonzero(np.abs(z_pass) >= 4) + 1}"
    )
    assert np.all(np.abs(z_churn) < 4), (
        f"churn off at levels {np.flatnonzero(np.abs(z_churn) >= 4) + 1}"
    )
    # Retention is a product of the churn rates: compare it on the log-odds scale loosely,
    # through its binomial standard error at the last level.
    r, n0 = exact["retention"][-1], sim.tried[0]
    assert abs(sim.retention[-1] - r) < 4 * np.sqrt(r * (1 - r) / n0)


@pytest.mark.parametrize("median", [5.0, 44.0, 150.0])
def test_the_blocked_attempt_axis_is_within_2_percent_of_an_exact_400_attempt_axis(median):
    # The default grid's 35 entries stand for 400 attempts; what that costs in accuracy, at
    # persistence far beyond the exact part (16 attempts) too.
    params = PopulationParams(1.0, 0.1, median, 0.8, 0.02, 40.0)
    d = np.linspace(-1.0, 2.0, 120) + np.random.default_rng(1).normal(0.0, 0.9, 120)
    exact = _mean_field(d, params, TypeGrid(8, 399, exact_attempts=400))
    blocked = _mean_field(d, params, DEFAULT_GRID)
    assert DEFAULT_GRID.n_entries < 50
    np.testing.assert_allclose(blocked["pass_rate"], exact["pass_rate"], atol=5e-4)
    np.testing.assert_allclose(blocked["churn_rate"], exact["churn_rate"], rtol=0.02)


def test_blocked_persistence_keeps_the_mass_and_the_mean_attempts_allowed():
    grid = TypeGrid(8, 199, exact_attempts=10)
    mass = np.asarray(grid.persistence(30.0, 1.0), dtype=float)
    pmf = np.asarray(persistence_pmf(30.0, 1.0, 199), dtype=float)
    assert mass.shape == (grid.n_entries,) and grid.attempt_edges()[-1] == 200
    assert mass.sum() == pytest.approx(1.0, abs=1e-6)
    allowed = np.arange(1, 201)
    assert mass @ grid.attempt_edges() == pytest.approx(pmf @ allowed, rel=1e-5)
    # An axis whose exact part covers every attempt is the per-attempt grid itself.
    full = TypeGrid(8, 30, exact_attempts=31)
    np.testing.assert_array_equal(full.edge_split(), np.eye(31))


def test_persistence_pmf_is_a_distribution_with_the_requested_median():
    pmf = np.asarray(persistence_pmf(6.0, 0.8, 40), dtype=float)
    assert pmf.shape == (41,)
    assert np.all(pmf >= 0) and abs(pmf.sum() - 1) < 1e-6
    cdf = np.cumsum(pmf)
    # m = floor(P) with median(P) = 6 puts the median of m at 5 (P(m <= 5) = P(P < 6) = 1/2).
    assert cdf[4] < 0.5 <= cdf[5] + 1e-6


def test_retention_equals_mixture_of_type_survival_times_prior_boredom_factor():
    params = PopulationParams(1.0, 0.2, 6.0, 0.8, 0.03, 20.0)
    grid = TypeGrid(n_skill=12, max_failures=30, exact_attempts=31)  # exact, like the sum below
    d = _ladder(3, 0.0, 1.0)
    exact = _mean_field(d, params, grid)
    # Direct: sum over (s, m) of w0 prod_{j<=l} P_j(pass | s, m), times E[(1-b)^l] under
    # Beta(alpha, beta) = prod_{i<l} (beta + i) / (alpha + beta + i).
    z, w = grid.skill_nodes()
    pmf = np.asarray(persistence_pmf(6.0, 0.8, 30), dtype=float)
    k = np.arange(grid.n_attempts)
    logits = params.skill_sd * z[:, None, None] + params.learning_rate * k - d[None, :, None]
    q = np.cumprod(1 / (1 + np.exp(logits)), axis=-1)
    surv = np.cumprod(1 - q, axis=1)
    type_part = np.einsum("s,m,slm->l", w, pmf, surv)
    alpha, beta = 0.03 * 20.0, 0.97 * 20.0
    i = np.arange(N_LEVELS)
    boredom_part = np.cumprod((beta + i) / (alpha + beta + i))
    np.testing.assert_allclose(exact["retention"], type_part * boredom_part, rtol=2e-4)


def test_harder_level_has_lower_pass_rate_and_rates_are_differentiable():
    params = PopulationParams(1.0, 0.2, 6.0, 0.8, 0.03, 20.0)
    d = np.zeros(10)
    harder = d.copy()
    harder[4] = 1.0
    base, hard = _mean_field(d, params), _mean_field(harder, params)
    assert hard["pass_rate"][4] < base["pass_rate"][4]
    assert hard["churn_rate"][4] > base["churn_rate"][4]
    grad = jax.grad(lambda x: level_rates(x, params)["churn_rate"].sum())(d)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_player_simulation_rejects_unknown_skill_mode():
    with pytest.raises(ValueError, match="skill"):
        simulate_players(np.zeros(3), SETTINGS["typical"][0], 10, skill="uniform")


@pytest.mark.parametrize("grid", [DEFAULT_GRID, EXACT], ids=["blocked", "exact"])
def test_no_learning_path_equals_a_learning_rate_of_zero(grid):
    # learning_rate=None takes the mean field's shorter path (one pass probability per skill
    # node and level); it must be the same model as g = 0 on the general path, and the
    # player-by-player simulation must read None as g = 0.
    zero = PopulationParams(1.2, 0.0, 30.0, 0.9, 0.03, 15.0)
    none = zero._replace(learning_rate=None)
    difficulty = _ladder(3, 0.5, 1.5)
    general, short = _mean_field(difficulty, zero, grid), _mean_field(difficulty, none, grid)
    for key in general:
        np.testing.assert_allclose(short[key], general[key], rtol=2e-5, atol=1e-7, err_msg=key)
    sims = [simulate_players(difficulty, p, 2000, grid=grid, seed=3) for p in (zero, none)]
    np.testing.assert_array_equal(sims[0].churn_rate, sims[1].churn_rate)
