"""The population model's two ways of sampling the observed levels' residuals are one model.

``centred=True`` samples an observed level's residual as ``u_l`` with ``r_l = s_l u_l``
(site ``difficulty_scaled``); ``centred=False`` as ``eps_l`` with ``r_l = sd_d eps_l`` (site
``difficulty_free``). At the same point (``u_l = sd_d eps_l / s_l``) the two log joint
densities must differ by the change of variables alone, ``sum_l log(s_l / sd_d)``, whatever
the constant ``kappa_0`` in ``s_l`` is (``scale_precision``). The pilot-centred residuals
(``residual_centre``, site ``difficulty_centred``, ``r_l = w_l rhat_l + t_l v_l``) likewise
differ by ``sum_l log(t_l / sd_d)``, with the sampled ``kappa_p`` in ``t_l`` and ``w_l``.
"""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest
from numpyro.infer.util import log_density

from sbi_churn.population import bayes_model
from sbi_churn.population.typegrid import TypeGrid

GRID = TypeGrid(n_skill=6, max_failures=12)
N_LEVELS = 8
GLOBALS = {
    "difficulty_intercept": 0.3,
    "difficulty_coef": np.array([0.4, -0.2]),
    "difficulty_sd": 0.7,
    "skill_sd": 1.1,
    "learning_rate": 0.12,
    "persistence_median": 5.0,
    "persistence_sd": 0.8,
    "boredom_mean": 0.03,
    "boredom_concentration": 20.0,
    "churn_precision": 300.0,
}


def _assert_same_model(args, options, point, params, eps, jacobian):
    """The model with ``options`` at ``point`` and the non-centred one at ``eps`` are the same
    point (same residuals, same mean field) and their log densities differ by ``jacobian``."""
    other, other_trace = log_density(
        partial(bayes_model.population_model, grid=GRID, **options), args, {}, {**params, **point}
    )
    free, free_trace = log_density(
        partial(bayes_model.population_model, grid=GRID, centred=False),
        args,
        {},
        {**params, "difficulty_free": eps},
    )
    np.testing.assert_allclose(other_trace["difficulty_eps"]["value"], eps, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        other_trace["pass_rate_latent"]["value"],
        free_trace["pass_rate_latent"]["value"],
        rtol=1e-5,
    )
    np.testing.assert_allclose(float(other), float(free) + jacobian, rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize(
    ("pass_precision", "scale_precision"),
    [(5.0, None), (100.0, None), (3000.0, None), (3000.0, 2500.0), (5.0, 2500.0)],
)
def test_scaled_residuals_are_a_change_of_variables_of_the_non_centred_ones(
    pass_precision, scale_precision
):
    rng = np.random.default_rng(3)
    features = rng.normal(size=(N_LEVELS, 2))
    pass_rate = rng.uniform(0.01, 0.95, N_LEVELS)  # below the 0.02 clip on purpose
    pass_rate[0] = 0.01
    churn_rate = rng.uniform(0.005, 0.05, N_LEVELS)
    eps = rng.normal(size=N_LEVELS)
    params = {**GLOBALS, "pass_precision": pass_precision}
    sd_d = params["difficulty_sd"]

    p_hat = np.clip(pass_rate, 0.02, 0.98)
    kappa_0 = bayes_model.SCALE_PRECISION if scale_precision is None else scale_precision
    s_l = (1.0 / sd_d**2 + kappa_0 * p_hat * (1.0 - p_hat)) ** -0.5
    args = (features, None, pass_rate, churn_rate)
    # The default kappa_0 when scale_precision is None, so the default itself is checked too.
    given = {} if scale_precision is None else {"scale_precision": scale_precision}
    point = {"difficulty_scaled": sd_d * eps / s_l}
    jacobian = np.sum(np.log(s_l / sd_d))
    _assert_same_model(args, {"centred": True, **given}, point, params, eps, jacobian)


@pytest.mark.parametrize("pass_precision", [5.0, 240.0, 3000.0])
def test_pilot_centred_residuals_are_a_change_of_variables_of_the_non_centred_ones(
    pass_precision,
):
    rng = np.random.default_rng(4)
    features = rng.normal(size=(N_LEVELS, 2))
    observed = np.array([0, 2, 3, 5, 7])  # levels 2, 5 and 7 have no telemetry
    pass_rate = rng.uniform(0.01, 0.95, observed.size)
    churn_rate = rng.uniform(0.005, 0.05, observed.size)
    eps = rng.normal(size=N_LEVELS)
    params = {**GLOBALS, "pass_precision": pass_precision}
    sd_d = params["difficulty_sd"]
    # A centre as a pilot run would give one: residuals, kappa* and sd* off the point's own.
    centre = bayes_model.ResidualCentre(rng.normal(0.0, 0.5, observed.size), 180.0, 0.5)

    p_hat = np.clip(pass_rate, 0.02, 0.98)
    info = p_hat * (1.0 - p_hat)
    k_star, sd_star = centre.pass_precision, centre.difficulty_sd
    w_star = k_star * info / (1 / sd_star**2 + k_star * info)
    precision = 1.0 / sd_d**2 + pass_precision * info
    t_l = precision**-0.5
    mean_l = (pass_precision * info / precision) * centre.residual / w_star
    v = (sd_d * eps[observed] - mean_l) / t_l
    free_levels = np.setdiff1d(np.arange(N_LEVELS), observed)
    args = (features, observed, pass_rate, churn_rate)
    point = {"difficulty_centred": v, "difficulty_free": eps[free_levels]}
    jacobian = np.sum(np.log(t_l / sd_d))
    _assert_same_model(args, {"residual_centre": centre}, point, params, eps, jacobian)


def test_a_residual_centre_of_the_wrong_length_is_refused():
    centre = bayes_model.ResidualCentre(np.zeros(3), 100.0, 1.0)
    args = (np.zeros((N_LEVELS, 2)), None, np.full(N_LEVELS, 0.5), np.full(N_LEVELS, 0.02))
    with pytest.raises(ValueError, match="3 residuals but there are 8 observed levels"):
        log_density(
            partial(bayes_model.population_model, grid=GRID, residual_centre=centre),
            args,
            {},
            {**GLOBALS, "pass_precision": 100.0, "difficulty_centred": np.zeros(N_LEVELS)},
        )
