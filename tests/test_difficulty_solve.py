"""The cascade run backwards: observed difficulties solved from pass rates, their gradients,
and the change-of-variables density the population model scores pass rates with."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sbi_churn.population.bayes_model import population_model
from sbi_churn.population.difficulty_solve import solve_cascade
from sbi_churn.population.typegrid import PopulationParams, TypeGrid, level_rates

GRID = TypeGrid(n_skill=6, max_failures=59, exact_attempts=12)  # blocked, small
PARAMS = PopulationParams(1.2, 0.15, 12.0, 0.9, 0.03, 25.0)


def _ladder(n: int, seed: int) -> np.ndarray:
    return np.linspace(-1.0, 2.0, n) + np.random.default_rng(seed).normal(0.0, 1.0, n)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_solved_difficulties_reproduce_the_pass_rates_and_keep_the_given_ones(seed):
    d = _ladder(40, seed)
    rates = level_rates(jnp.asarray(d, jnp.float32), PARAMS, GRID)
    observed = np.random.default_rng(seed).random(40) < 0.7
    given = np.where(observed, 0.0, d)  # the solve must not read d where observed
    out = solve_cascade(rates["pass_rate"], observed, given, PARAMS, GRID)
    np.testing.assert_allclose(out["difficulty"], d, atol=2e-3)
    np.testing.assert_allclose(out["pass_rate"], rates["pass_rate"], atol=1e-5)
    np.testing.assert_allclose(out["churn_rate"], rates["churn_rate"], atol=1e-5)
    assert np.all(np.asarray(out["log_jacobian"])[~observed] == 0.0)


def test_gradients_through_the_solve_equal_finite_differences():
    with jax.enable_x64(True):
        d = jnp.asarray(_ladder(15, 4))
        target = level_rates(d, PARAMS, GRID)["pass_rate"]
        observed = np.arange(15) % 3 != 1

        def loss(values, pass_rate):
            params = PopulationParams(*values, 1.0)
            out = solve_cascade(pass_rate, observed, d, params, GRID)
            return jnp.sum(out["churn_rate"]) + jnp.sum(out["log_jacobian"]) * 0.1

        theta = jnp.asarray(PARAMS[:6], dtype=jnp.float64)
        grad_theta, grad_p = jax.grad(loss, argnums=(0, 1))(theta, target)
        for i in range(6):
            step = jnp.zeros(6).at[i].set(1e-5 * max(1.0, float(theta[i])))
            numeric = (loss(theta + step, target) - loss(theta - step, target)) / (2 * step[i])
            assert float(grad_theta[i]) == pytest.approx(float(numeric), rel=2e-3, abs=1e-6)
        bump = jnp.zeros(15).at[5].set(1e-6)
        numeric = (loss(theta, target + bump) - loss(theta, target - bump)) / 2e-6
        assert float(grad_p[5]) == pytest.approx(float(numeric), rel=2e-3, abs=1e-6)


def test_the_pass_rate_density_of_an_observed_level_integrates_to_one():
    # log p(pass_rate | globals) = log Normal(r*(p); 0, sd_d) + log |dr/dp|: a density over
    # the pass rate, so it integrates to 1 over (0, 1) whatever the globals (no players).
    from numpyro import handlers

    with jax.enable_x64(True):
        features = np.array([[0.5], [-0.3]])
        globals_ = {
            "difficulty_intercept": jnp.array(-0.5),
            "difficulty_coef": jnp.array([0.4]),
            "difficulty_sd": jnp.array(0.7),
            "skill_sd": jnp.array(1.1),
            "persistence_median": jnp.array(10.0),
            "persistence_sd": jnp.array(0.8),
            "boredom_mean": jnp.array(0.03),
            "boredom_concentration": jnp.array(20.0),
            "churn_precision": jnp.array(300.0),
        }
        grid = np.linspace(1e-4, 1 - 1e-4, 4001)
        model = partial(population_model, grid=GRID)

        def density(p):  # the second level's pass rate, the first one's fixed
            fixed = handlers.substitute(model, data=globals_)
            trace = handlers.trace(fixed).get_trace(
                features, None, jnp.array([0.6, p]), jnp.array([0.02, 0.02])
            )
            return jnp.exp(trace["pass_rate_log_density"]["value"][1])

        values = np.asarray(jax.vmap(density)(jnp.asarray(grid)))
        assert np.trapezoid(values, grid) == pytest.approx(1.0, abs=5e-3)


def test_a_pass_rate_no_difficulty_reaches_is_penalised_not_rewarded():
    # A skill spread far wider than the attempt noise makes the quadrature's few skill nodes
    # pass or fail deterministically: the mean field is a step function of the difficulty, so
    # a pass rate between two steps has no root. Its change of variables alone, log |dr/dp|
    # at a flat stretch, would score such a population far above the posterior's bulk (found
    # on a misspecified world); the linearised marginal keeps the misfit in the density.
    from numpyro import handlers

    degenerate = {
        "difficulty_intercept": jnp.array(0.0),
        "difficulty_coef": jnp.array([0.0]),
        "difficulty_sd": jnp.array(0.3),
        "skill_sd": jnp.array(64.0),
        "persistence_median": jnp.array(32.5),
        "persistence_sd": jnp.array(0.005),
        "boredom_mean": jnp.array(0.01),
        "boredom_concentration": jnp.array(1e4),
        "churn_precision": jnp.array(800.0),
    }
    ordinary = {
        **degenerate,
        "skill_sd": jnp.array(1.0),
        "persistence_sd": jnp.array(0.8),
    }

    def log_density(values, pass_rate):
        fixed = handlers.substitute(population_model, data=values)
        trace = handlers.trace(fixed).get_trace(
            np.zeros((1, 1)), None, jnp.array([pass_rate]), jnp.array([0.01]), np.array([1e5])
        )
        return float(trace["pass_rate_log_density"]["value"][0]), trace

    # The solve stops on a flat stretch: no difficulty it reaches gives this population 0.86.
    flat, trace = log_density(degenerate, 0.86)
    assert abs(float(trace["pass_rate_latent"]["value"][0]) - 0.86) > 0.05
    # An ordinary population reaches the rate (its density: the change of variables).
    reached, trace = log_density(ordinary, 0.86)
    assert float(trace["pass_rate_latent"]["value"][0]) == pytest.approx(0.86, abs=1e-5)
    assert flat < reached - 1000.0
