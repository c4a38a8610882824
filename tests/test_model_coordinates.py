"""The coordinates NUTS moves the population model's spreads in: the prior kept exactly."""

from __future__ import annotations

from functools import cache

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from numpyro import handlers
from numpyro.distributions.transforms import biject_to
from scipy.stats import lognorm

from sbi_churn.population.bayes_model import population_model

# (site, log-scale median, log-scale sd) of the LogNormal priors
SPREADS = [("skill_sd", 0.0, 0.5), ("persistence_sd", np.log(0.8), 0.5)]


@cache
def _prior_sites() -> dict:
    trace = handlers.trace(handlers.seed(population_model, 0)).get_trace(np.zeros((3, 1)))
    return {name: site for name, site in trace.items() if site["type"] == "sample"}


@pytest.mark.parametrize(("name", "log_median", "log_sd"), SPREADS)
def test_a_spread_sampled_on_its_coordinate_keeps_its_lognormal_prior(name, log_median, log_sd):
    site = _prior_sites()[name]
    to_value = biject_to(site["fn"].support)
    u = jnp.linspace(-4.0, 12.0, 200_001)
    x = to_value(u)
    # The density NUTS sees on the coordinate: the prior at x times |dx/du|.
    density = np.exp(
        np.asarray(site["fn"].log_prob(x) + to_value.log_abs_det_jacobian(u, x), dtype=float)
    )
    du = float(u[1] - u[0])
    assert density.sum() * du == pytest.approx(1.0, abs=2e-3)
    cumulative = np.cumsum(density) * du
    for quantile in (0.1, 0.5, 0.9):
        at = lognorm.ppf(quantile, s=log_sd, scale=np.exp(log_median))
        below = float(np.interp(at, np.asarray(x, dtype=float), cumulative))
        assert below == pytest.approx(quantile, abs=3e-3)


@pytest.mark.parametrize(("name", "log_median", "log_sd"), SPREADS)
def test_a_spread_coordinate_is_linear_in_the_bulk_and_logarithmic_near_zero(
    name, log_median, log_sd
):
    # The likelihood is even and smooth in a spread at 0, so the coordinate must not stretch
    # the spread's neighbourhood of 0 into a long tail (a log coordinate does): one unit of
    # the coordinate is about one unit of the spread wherever the prior has its mass.
    to_value = biject_to(_prior_sites()[name]["fn"].support)
    to_coordinate = to_value.inv
    slope = jax.grad(lambda v: to_value(v))

    def slope_at(z):  # dx/du at the prior's median shifted by z log-scale sds
        return float(slope(to_coordinate(jnp.float32(np.exp(log_median + log_sd * z)))))

    assert slope_at(0.0) == pytest.approx(1.0, abs=1e-3)
    assert slope_at(2.0) == pytest.approx(1.0, abs=1e-3)
    assert 0.9 < slope_at(-2.0) < 1.0
    # Far below the prior's mass the coordinate turns logarithmic, so the spread stays > 0.
    tiny = jnp.float32(1e-3)
    log_slope = float(jax.grad(lambda v: jnp.log(to_value(v)))(to_coordinate(tiny)))
    assert log_slope > 5.0
    assert float(to_value(jnp.float32(-5.0))) > 0.0
