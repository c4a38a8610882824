"""Study code: the population model with solved observed difficulties (a candidate redesign).

Not the package's model (``sbi_churn.population.bayes_model``): the same priors and mean field,
but the levels with telemetry have no sampled residual and no pass-rate precision. The model,
as its docstring was written for the package:
The Bayesian player-population model as a NumPyro model function, and data simulated from it.

Generative story, for a sequence of ``L`` levels with standardised features ``x_l`` (``F`` of
them) and telemetry on a subset ``O`` of the levels::

    a       ~ Normal(0, 2)                      difficulty_intercept
    beta_f  ~ Normal(0, 1/sqrt(F)),  f = 1..F   difficulty_coef
    sd_d    ~ HalfNormal(1)                     difficulty_sd
    r_l     ~ Normal(0, sd_d),  l = 1..L        the level's residual difficulty
    skill_sd              ~ LogNormal(log 1, 0.5)
    c       = sqrt(1 + pi skill_sd^2 / 8)
    d_l     = c (a + x_l . beta + r_l)          difficulty
    learning_rate         ~ LogNormal(log 0.1, 1),   g = c learning_rate
    persistence_median    ~ LogNormal(log 20, 1)
    persistence_sd        ~ LogNormal(log 0.8, 0.5)
    boredom_mean          ~ Beta(1, 30)
    boredom_concentration ~ LogNormal(log 20, 1.5)
    churn_precision kappa ~ LogNormal(log 300, 1.5)

    (pass_l, churn_l) = level_rates(d, population)     the exact mean field (typegrid.py)

    for l in O, with n_l players who tried the level:
      pass_rate_obs_l  = pass_l + e_l,   e_l ~ Normal(0, sigma_l),
                         sigma_l^2 = (E_l[1/A^2 1{pass}] - pass_l^2) / n_l   (sampling only)
      churned_l        ~ BetaBinomial(n_l, churn_l kappa, (1 - churn_l) kappa)
    and without a player count: pass_rate_obs_l = pass_l, churn_rate_obs_l ~ Beta(churn_l kappa,
    (1 - churn_l) kappa).

The pass rate has no misfit term of its own: the residual ``r_l`` carries everything about a
level's pass rate that the features do not, so ``sd_d`` is the one quantity that learns it. A
learned pass-rate precision beside ``r_l`` would compete with ``sd_d`` for the same misfit with
one observation per level, a ridge no sampler crosses quickly. The churn rate keeps a learned
precision: given the difficulty that the pass rate fixes, the churn rate is a function of the
globals, and ``kappa`` is its misfit.

How NUTS sees it: the observed levels' residuals are not sampled. Given the globals and the
earlier levels, a level's mean-field pass rate falls strictly with ``r_l``, so the observed
pass rate fixes ``r_l`` (``cascade.solve_cascade`` solves for it,
every level at once). The density of the observation is then the change of variables

    log p(pass_rate_obs_l | globals, levels < l)
        = log Normal(r*_l; 0, sqrt(sd_d^2 + s_l^2)) + log |dr_l / dpass_l|,

with ``r*_l`` the residual whose mean-field pass rate is the observed one and ``s_l = sigma_l
|dr_l / dpass_l|`` the sampling noise carried to the residual scale (first order in
``sigma_l``, which is at most ``0.5 / sqrt(n_l)``; exact without a player count). So NUTS moves
in the globals alone (and the levels without telemetry, sampled non-centred as ``eps_l ~
Normal(0, 1)``, site ``difficulty_free``), where a change of a global that every observed
level's difficulty must follow costs no sampler effort: the difficulties follow it exactly.
``difficulty_eps`` records ``r_l / sd_d`` for every level, for an observed level at the
posterior mean of ``r_l`` given the globals, ``r*_l sd_d^2 / (sd_d^2 + s_l^2)``.

Skill and the mean field's difficulty are in units of the attempt noise (``t = 1``). The
sampled difficulty and learning are in *marginal* units: ``E_s[sigmoid(s - d)] ~ sigmoid(-d/c)``
(probit approximation), so ``a + x_l . beta + r_l`` is about the logit of the average player's
first-attempt failure whatever ``skill_sd`` is.

The priors are the package model's (its module docstring says why), less the pass precision.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from sbi_churn.population.bayes_model import sample_population, skill_scale
from sbi_churn.population.typegrid import DEFAULT_GRID, TypeGrid

from .cascade import solve_cascade

_RATE_FLOOR = 1e-6


def pass_sampling_sd(pass_rate, pass_rate_sq, players, xp=jnp):
    """``sigma_l``: the sd of a mean of ``1/attempts`` over ``players`` (0 without players).

    ``pass_rate`` and ``pass_rate_sq`` are the mean field's ``E[1/A 1{pass}]`` and
    ``E[1/A^2 1{pass}]`` for the level's players; shapes broadcast.
    """
    if players is None:
        return xp.zeros_like(pass_rate)
    variance = xp.maximum(pass_rate_sq - pass_rate**2, 1e-10)
    return xp.sqrt(variance / players)


def churn_distribution(churn_mean, churn_precision, players):
    """The churn likelihood given the mean-field churn rate (module docstring).

    With ``players`` a Beta-binomial over the *count* of churned players (see
    :func:`churn_observation`), else a Beta over the rate. Shapes broadcast: rates
    ``(..., n_obs)`` with a precision ``(..., 1)`` score many draws at once.
    """
    mu = jnp.clip(churn_mean, _RATE_FLOOR, 1.0 - _RATE_FLOOR)
    a, b = mu * churn_precision, (1.0 - mu) * churn_precision
    if players is None:
        return dist.Beta(a, b)
    # Integer trials: the Beta-binomial's sampler (predictive draws) needs them.
    return dist.BetaBinomial(a, b, total_count=jnp.asarray(players).astype(jnp.int32))


def _churn_observation(churn_rate, players):
    """What the churn likelihood scores: the rate, or with ``players`` the churned count."""
    if churn_rate is None or players is None:
        return churn_rate
    return jnp.round(jnp.asarray(churn_rate) * players)


def solved_population_model(
    features,
    observed_levels,
    pass_rate,
    churn_rate,
    players=None,
    *,
    grid: TypeGrid = DEFAULT_GRID,
):
    """NumPyro model of per-level pass and churn rates (see the module docstring for the math).

    Parameters
    ----------
    features:
        Standardised features of every level of the sequence, shape ``(L, F)``.
    observed_levels:
        0-based positions of the levels with telemetry, shape ``(n_obs,)``, increasing (a
        numpy array: it sets the model's structure); ``None`` means every level.
    pass_rate, churn_rate:
        Observed rates at those levels, shape ``(n_obs,)``, pass rates strictly inside (0, 1).
        With ``players``, ``churn_rate`` holds the *rates* and the likelihood uses the count
        ``round(churn_rate * players)``.
    players:
        Players who tried each observed level, shape ``(n_obs,)``, or ``None``.
    grid:
        The type grid of the mean field.

    The latent sites cover the levels through the last observed one: a level's rates depend on
    it and the levels before it only, so the later ones cannot change the likelihood
    (a predictor computes them after sampling).
    """
    features = jnp.asarray(features)
    n_levels, n_features = features.shape
    observed_levels = (
        np.arange(n_levels) if observed_levels is None else np.asarray(observed_levels)
    )
    through = int(observed_levels.max()) + 1
    observed = np.zeros(through, dtype=bool)
    observed[observed_levels] = True

    intercept = numpyro.sample("difficulty_intercept", dist.Normal(0.0, 2.0))
    coef = numpyro.sample(
        "difficulty_coef",
        dist.Normal(0.0, 1.0 / np.sqrt(n_features)).expand([n_features]).to_event(1),
    )
    sd_d = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    skill_sd = numpyro.sample("skill_sd", dist.LogNormal(0.0, 0.5))
    population = sample_population(skill_sd)
    kappa = numpyro.sample("churn_precision", dist.LogNormal(np.log(300.0), 1.5))
    # Marginal units: E_s[sigmoid(s - d)] ~ sigmoid(-d / c), so scaling by c keeps a level's
    # average pass probability fixed while skill_sd moves (no banana between the two).
    scale = skill_scale(skill_sd)
    mean_d = (intercept + features @ coef)[:through]

    free = np.flatnonzero(~observed)
    given = jnp.zeros(through, dtype=mean_d.dtype)
    eps = jnp.zeros(through, dtype=mean_d.dtype)
    if free.size:
        with numpyro.plate("free_level", free.size):
            eps_free = numpyro.sample("difficulty_free", dist.Normal(0.0, 1.0))
        given = given.at[free].set(scale * (mean_d[free] + sd_d * eps_free))
        eps = eps.at[free].set(eps_free)
    # jnp, not numpy: MCMC(jit_model_args=True) passes the data traced (the SBC benchmark).
    target = jnp.full(through, 0.5, dtype=mean_d.dtype).at[observed_levels].set(pass_rate)
    rates = solve_cascade(
        jnp.asarray(target, dtype=mean_d.dtype), observed, given, population, grid
    )

    # The observed pass rates: the change of variables from the residual (module docstring).
    at = observed_levels
    resid = rates["difficulty"][at] / scale - mean_d[at]
    n = None if players is None else jnp.asarray(players, dtype=mean_d.dtype)
    sigma = pass_sampling_sd(rates["pass_rate"][at], rates["pass_rate_sq"][at], n)
    dr_dp = jnp.exp(rates["log_jacobian"][at]) / scale
    spread2 = sd_d**2 + (sigma * dr_dp) ** 2
    log_density = dist.Normal(0.0, jnp.sqrt(spread2)).log_prob(resid) + jnp.log(dr_dp)
    numpyro.factor("pass_rate_obs", jnp.sum(log_density))
    numpyro.deterministic("pass_log_density", log_density)
    eps = eps.at[at].set(resid * sd_d / spread2)  # E[r_l | globals] / sd_d
    numpyro.deterministic("difficulty_eps", eps)
    numpyro.deterministic("difficulty", rates["difficulty"])
    numpyro.deterministic("pass_rate_latent", rates["pass_rate"])
    numpyro.deterministic("pass_rate_sq_latent", rates["pass_rate_sq"])
    churn_mean = numpyro.deterministic("churn_rate_latent", rates["churn_rate"])

    with numpyro.plate("observed_level", at.size):
        numpyro.sample(
            "churn_rate_obs",
            churn_distribution(churn_mean[at], kappa, n),
            obs=_churn_observation(churn_rate, n),
        )
