"""The Bayesian player-population model as a NumPyro model function, and data simulated from it.

Generative story, for a sequence of ``L`` levels with standardised features ``x_l`` (``F`` of
them) and telemetry on a subset ``O`` of the levels::

    a       ~ Normal(0, 2)                      difficulty_intercept
    beta_f  ~ Normal(0, 1/sqrt(F)),  f = 1..F   difficulty_coef
    sd_d    ~ HalfNormal(1)                     difficulty_sd
    eps_l   ~ Normal(0, 1),  l = 1..L           difficulty_eps
    skill_sd              ~ LogNormal(log 1, 0.5)
    c       = sqrt(1 + pi skill_sd^2 / 8)
    d_l     = c (a + x_l . beta + sd_d eps_l)   difficulty
    learning_rate         ~ LogNormal(log 0.1, 1),   g = c learning_rate
    persistence_median    ~ LogNormal(log 20, 1)
    persistence_sd        ~ LogNormal(log 0.8, 0.5)
    boredom_mean          ~ Beta(1, 30)
    boredom_concentration ~ LogNormal(log 20, 1.5)

    (pass_l, churn_l) = level_rates(d, population)     the exact mean field (typegrid.py)

How NUTS sees the difficulties (the same model whichever way). A level without telemetry is
sampled *non-centred*, as ``eps_l ~ Normal(0, 1)`` (site ``difficulty_free``): its posterior is
its prior. A level with telemetry is sampled as a *data-scaled residual*: its residual
``r_l = delta_l - a - x_l . beta ~ Normal(0, sd_d)`` (``delta_l`` its marginal difficulty) is
written ``r_l = s_l u_l`` with ``u_l ~ Normal(0, sd_d / s_l)`` (site ``difficulty_scaled``) and

    s_l = (1 / sd_d^2 + kappa_0 p_l (1 - p_l))^(-1/2),   kappa_0 a constant (default 100),

about the posterior sd of ``r_l`` under a Gaussian approximation of the pass-rate likelihood
(``p_l`` the observed pass rate, clipped to [0.02, 0.98]; 0.5 when there is none), with the
pass precision held at ``kappa_0`` (by default 100, its prior median; any positive constant
or function of the data gives the same model in other coordinates, see
``scale_precision``). ``difficulty_eps = r_l / sd_d`` is recorded for every level. Three
reasons:

* the *residual*, not ``delta_l``: a shift of every difficulty together, which a change of
  ``skill_sd`` or of persistence demands (survivors get more skilled), is then a move of ``a``
  alone, one coordinate of the dense block of the mass matrix over the global parameters;
* *scaled* by ``s_l``: the width of ``u_l`` a posteriori is about 1 however tightly the level's
  telemetry pins it (``s_l`` goes from ``sd_d`` for a level the data say little about to
  ``(kappa_0 p_l (1 - p_l))^(-1/2)`` for a well-measured one), and follows ``sd_d`` (no funnel);
* scaled with the *constant* ``kappa_0``, not the sampled ``kappa_p``: a well-measured level's
  residual is pinned by its data whatever ``kappa_p`` is, so with ``kappa_p`` in ``s_l`` every
  ``u_l`` had to grow like ``sqrt(kappa_p)`` whenever ``kappa_p`` moved, a 134-dimensional ridge
  (in the forecast fit, the log pass precision had correlation 0.94 with ``sum u_l^2``).

The measurements behind these coordinates are in ``docs/concepts/predictors.md``.

*Pilot-centred residuals* (``residual_centre``, the predictor's ``residual_centre="pilot"``)
undo that funnel too. Under the same Gaussian approximation, with the *sampled* ``kappa_p``,
the residual's conditional posterior given the globals is about ``Normal(w_l rhat_l, t_l)``:

    t_l = (1 / sd_d^2 + kappa_p I_l)^(-1/2),   w_l = kappa_p I_l t_l^2,   I_l = p_l (1 - p_l),

with ``rhat_l`` the residual the level's data imply. A short pilot run gives ``rhat_l`` as its
posterior mean ``r*_l`` of the residual divided by the shrinkage ``w*_l`` at its medians
``kappa*``, ``sd*`` (``rhat_l = r*_l / w*_l``; data, not parameters), and the residual is
written ``r_l = w_l rhat_l + t_l v_l`` (site ``difficulty_centred``), so

    v_l ~ Normal(-w_l rhat_l / t_l, sd_d / t_l)     (the prior r_l ~ Normal(0, sd_d)),

again the same model (the Jacobian is ``t_l``). Now a well-measured residual's centre stays
where its data put it and its width follows ``kappa_p^(-1/2)`` as ``kappa_p`` moves, so ``v_l``
is about Normal(0, 1) a posteriori wherever ``kappa_p`` is (measured against the default in
``docs/concepts/predictors.md``; an option, not the default).

    pass_precision  kappa_p ~ LogNormal(log 100, 1.5)
    churn_precision kappa_c ~ LogNormal(log 300, 1.5)
    for l in O:
      without players:  pass_rate_obs_l  ~ Beta(pass_l kappa_p, (1 - pass_l) kappa_p)
                        churn_rate_obs_l ~ Beta(churn_l kappa_c, (1 - churn_l) kappa_c)
      with n_l players: churn_rate_obs_l ~ BetaBinomial(n_l, churn_l kappa_c,
                                                         (1 - churn_l) kappa_c)  (a count)
                        pass_rate_obs_l  ~ Beta(pass_l phi_l, (1 - pass_l) phi_l),
                        1 / (phi_l + 1) = 1/n_l + (n_l - 1) / (n_l (kappa_p + 1)),

the last being the Beta with the Beta-binomial's variance: a mean of ``1/attempts`` over
``n_l`` players is not a count, but its noise is sampling (``1/n_l``) plus model misfit.

Skill and the mean field's difficulty are in units of the attempt noise (``t = 1``). The
sampled difficulty and learning are in *marginal* units: ``E_s[sigmoid(s - d)] ~ sigmoid(-d/c)``
(probit approximation), so ``a + x_l . beta + sd_d eps_l`` is about the logit of the average
player's first-attempt failure whatever ``skill_sd`` is; without ``c`` every difficulty would
have to move with ``skill_sd``, a curved ridge NUTS crawls along.

Why these priors:

* ``difficulty_intercept``: Normal(0, 2) spans first-attempt pass probabilities of about
  2 %-98 % for an average player; the data pin it down.
* ``difficulty_coef``: features are standardised, so one unit of a coefficient is one standard
  deviation of the feature; Normal(0, 1/sqrt(F)) gives the ``F`` of them together a prior
  spread of one logit unit whatever ``F`` is (with Normal(0, 1) each, a richer feature set
  meant a wider prior difficulty: in the prior predictive check of the bundled forecast, five
  covariates made the median game's worst level lose 82 % of its players), while one strong
  feature (a coefficient of 1-2 standard deviations) stays within the prior's reach.
* ``difficulty_sd``: HalfNormal(1): what features cannot explain is at most of the order of the
  whole difficulty spread. (Data-scaled residuals where observed, non-centred where not: see above.)
* ``skill_sd``: LogNormal(0, 0.5): players differ by about as much as one attempt's noise,
  within a factor of 3 either way.
* ``learning_rate``: LogNormal(log 0.1, 1): skill gained per failed attempt is small (0.01-0.7
  within two prior sd), never negative.
* ``persistence_median`` / ``persistence_sd``: casual players retry a level many times
  before they quit on it (median 20 failures, 2.7-150 within two sd; the default simulated
  truth has 15); a prior median of 5 made every hard level a churn spike before any data (see
  ``docs/concepts/predictors.md``). The log-scale spread 0.3-2 keeps the discretised
  distribution from collapsing onto one value, which would make its gradient vanish.
* ``boredom_mean``: Beta(1, 30) has mean 3 % and 95 % of its mass below 10 %: quitting right after
  a pass is rare, as the 0.3 %-5 % churn rates of released games show.
* ``boredom_concentration``: LogNormal(log 20, 1.5) covers near-homogeneous boredom (large) and
  a few easily bored players who leave early (small).
* ``pass_precision`` / ``churn_precision``: the population model is an approximation, so its
  misfit is learned; the prior medians (misfit sd about 0.05 on a pass rate of 0.5 and 0.008 on
  a churn rate of 0.02) with 1.5 log-units of spread let the data decide.

Why one module of some 440 lines: most of it is this docstring, the model's math and the
reasons for its priors kept beside the one model function that implements them, its
observation distributions and its simulator.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist

from .centring import ResidualCentre, centre_at, pass_information
from .typegrid import DEFAULT_GRID, PopulationParams, TypeGrid, level_rates

__all__ = [
    "GLOBAL_SITES",
    "POPULATION_SITES",
    "SCALE_PRECISION",
    "TRUE_PARAMS",
    "ResidualCentre",
    "churn_observation",
    "observation_distributions",
    "population_model",
    "population_params",
    "predictive_precision",
    "sample_population",
    "simulate_dataset",
    "skill_scale",
]

POPULATION_SITES = (
    "skill_sd",
    "learning_rate",
    "persistence_median",
    "persistence_sd",
    "boredom_mean",
    "boredom_concentration",
)
"""The population parameters, in :class:`PopulationParams` order."""

GLOBAL_SITES = (
    "difficulty_intercept",
    "difficulty_coef",
    "difficulty_sd",
    *POPULATION_SITES,
    "pass_precision",
    "churn_precision",
)
"""Every parameter that is not per level (``difficulty_coef`` has one entry per feature)."""

_RATE_FLOOR = 1e-6  # keeps Beta shapes positive where the mean field is numerically 0 or 1
SCALE_PRECISION = 100.0  # default kappa_0 of the residuals' scale s_l: kappa_p's prior median


def skill_scale(skill_sd):
    """``c = sqrt(1 + pi skill_sd^2 / 8)``: the factor from marginal to per-player logit units."""
    return (1.0 + np.pi * skill_sd**2 / 8.0) ** 0.5


def population_params(values: dict) -> PopulationParams:
    """:class:`PopulationParams` of the mean field from the model's sites (arrays of draws ok).

    The sampled ``learning_rate`` is in marginal units like the difficulty, so the mean field
    gets ``skill_scale(skill_sd) * learning_rate``.
    """
    scale = skill_scale(values["skill_sd"])
    return PopulationParams(
        skill_sd=values["skill_sd"],
        learning_rate=scale * values["learning_rate"],
        persistence_median=values["persistence_median"],
        persistence_sd=values["persistence_sd"],
        boredom_mean=values["boredom_mean"],
        boredom_concentration=values["boredom_concentration"],
    )


def _take(x, idx: np.ndarray):
    """``x[idx]`` for a static index, skipped when it is the identity (fewer XLA ops)."""
    return x if np.array_equal(idx, np.arange(x.shape[0])) else x[idx]


def predictive_precision(precision, players):
    """Beta precision ``phi`` with the Beta-binomial's variance for a mean over ``players``.

    ``1 / (phi + 1) = 1/n + (n - 1) / (n (kappa + 1))``; without players, ``phi = kappa``.
    """
    if players is None:
        return precision
    n = players
    v = 1.0 / n + (n - 1.0) / (n * (precision + 1.0))
    return 1.0 / v - 1.0


def population_model(
    features,
    observed_levels=None,
    pass_rate=None,
    churn_rate=None,
    players=None,
    *,
    grid: TypeGrid = DEFAULT_GRID,
    centred: bool = True,
    scale_precision: float = SCALE_PRECISION,
    residual_centre: ResidualCentre | None = None,
):
    """NumPyro model of per-level pass and churn rates (see the module docstring for the math).

    Parameters
    ----------
    features:
        Standardised features of every level of the sequence, shape ``(L, F)``.
    observed_levels:
        0-based positions of the levels with telemetry, shape ``(n_obs,)``; ``None`` means all.
    pass_rate, churn_rate:
        Observed rates at those levels, shape ``(n_obs,)``; ``None`` samples them (prior or
        posterior predictive). With ``players``, ``churn_rate`` holds the *rates* and the
        likelihood uses the count ``round(churn_rate * players)``.
    players:
        Players who tried each observed level, shape ``(n_obs,)``, or ``None``.
    grid:
        The type grid of the mean field.
    centred:
        Sample the observed levels as data-scaled residuals (site ``difficulty_scaled``, see
        the module docstring) rather than non-centred ``eps_l``; unobserved levels are always
        non-centred (site ``difficulty_free``). ``difficulty_eps`` is recorded for every level
        either way. The two parameterisations are the same model.
    scale_precision:
        ``kappa_0`` of the residuals' scale ``s_l`` (positive). A constant or any function of
        the data (not of the parameters): the model is the same whatever it is, only NUTS's
        geometry changes; it works best near the pass precision's posterior.
    residual_centre:
        ``None`` for the data-scaled residuals above; a :class:`ResidualCentre` (one residual
        per observed level) samples the observed levels as pilot-centred residuals instead
        (site ``difficulty_centred``, see the module docstring; ``scale_precision`` is then
        unused). Needs concrete observed pass rates. The same model either way.
    """
    features = jnp.asarray(features)
    n_levels, n_features = features.shape
    if observed_levels is None:
        observed_levels = np.arange(n_levels)

    intercept = numpyro.sample("difficulty_intercept", dist.Normal(0.0, 2.0))
    coef = numpyro.sample(
        "difficulty_coef",
        dist.Normal(0.0, 1.0 / np.sqrt(n_features)).expand([n_features]).to_event(1),
    )
    sd_d = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    kappa_p = numpyro.sample("pass_precision", dist.LogNormal(np.log(100.0), 1.5))
    mean_d = intercept + features @ coef
    observed = np.zeros(n_levels, dtype=bool)
    observed[np.asarray(observed_levels)] = centred
    # Data-scaled residuals where telemetry pins the level down, non-centred where it does not
    # (the module docstring says why).
    parts, order = [], []
    if observed.any():
        idx = np.flatnonzero(observed)
        info = pass_information(pass_rate, observed_levels, idx)
        if residual_centre is None:
            info = jnp.asarray(info, dtype=mean_d.dtype)
            s_l = 1.0 / jnp.sqrt(1.0 / sd_d**2 + scale_precision * info)
            with numpyro.plate("centred_level", idx.size):
                scaled = numpyro.sample("difficulty_scaled", dist.Normal(0.0, sd_d / s_l))
            resid = s_l * scaled
        else:
            data_resid = centre_at(residual_centre, observed_levels, idx, info, pass_rate)
            info = jnp.asarray(info, dtype=mean_d.dtype)
            precision = 1.0 / sd_d**2 + kappa_p * info
            t_l = precision**-0.5
            centre = (kappa_p * info / precision) * jnp.asarray(data_resid, dtype=mean_d.dtype)
            with numpyro.plate("centred_level", idx.size):
                v = numpyro.sample("difficulty_centred", dist.Normal(-centre / t_l, sd_d / t_l))
            resid = centre + t_l * v
        parts.append((_take(mean_d, idx) + resid, resid / sd_d))
        order.append(idx)
    if not observed.all():
        idx = np.flatnonzero(~observed)
        with numpyro.plate("free_level", idx.size):
            free = numpyro.sample("difficulty_free", dist.Normal(0.0, 1.0))
        parts.append((_take(mean_d, idx) + sd_d * free, free))
        order.append(idx)
    # Back to play order with one static gather (none when every level is observed).
    inverse = np.argsort(np.concatenate(order))
    marginal = _take(jnp.concatenate([p[0] for p in parts]), inverse)
    eps = _take(jnp.concatenate([p[1] for p in parts]), inverse)
    numpyro.deterministic("difficulty_eps", eps)
    skill_sd = numpyro.sample("skill_sd", dist.LogNormal(0.0, 0.5))
    # Marginal units: E_s[sigmoid(s - d)] ~ sigmoid(-d / c) with c = sqrt(1 + pi skill_sd^2 / 8)
    # (the probit approximation), so scaling by c keeps a level's average pass probability
    # fixed while skill_sd moves, which removes the banana between skill_sd and difficulty.
    scale = skill_scale(skill_sd)
    difficulty = numpyro.deterministic("difficulty", scale * marginal)
    population = sample_population(skill_sd)
    # A level's rates depend on it and the levels before it only (its players are the survivors
    # of those), so a fit needs the mean field through the last observed level, no further: the
    # studio's forecast (telemetry up to level 134 of 168) saves a fifth of every gradient. The
    # latent sites then stop there; BayesianPopulationPredictor recomputes the tail after
    # sampling. Without telemetry (prior or predictive draws) every level is computed.
    through = n_levels if pass_rate is None else int(np.max(observed_levels)) + 1
    rates = level_rates(difficulty[:through], population, grid)
    pass_mean = numpyro.deterministic("pass_rate_latent", rates["pass_rate"])
    churn_mean = numpyro.deterministic("churn_rate_latent", rates["churn_rate"])

    kappa_c = numpyro.sample("churn_precision", dist.LogNormal(np.log(300.0), 1.5))
    n = None if players is None else jnp.asarray(players)
    pass_dist, churn_dist = observation_distributions(
        pass_mean[observed_levels], churn_mean[observed_levels], kappa_p, kappa_c, n
    )
    with numpyro.plate("observed_level", len(observed_levels)):
        numpyro.sample("pass_rate_obs", pass_dist, obs=pass_rate)
        numpyro.sample("churn_rate_obs", churn_dist, obs=churn_observation(churn_rate, n))


def sample_population(skill_sd) -> PopulationParams:
    """Sample the population parameters after ``skill_sd`` (priors in the module docstring).

    ``learning_rate`` is sampled in marginal units and scaled by ``skill_scale(skill_sd)`` for
    the mean field, like the difficulty.
    """
    learning = numpyro.sample("learning_rate", dist.LogNormal(np.log(0.1), 1.0))
    return PopulationParams(
        skill_sd=skill_sd,
        learning_rate=skill_scale(skill_sd) * learning,
        persistence_median=numpyro.sample("persistence_median", dist.LogNormal(np.log(20.0), 1.0)),
        persistence_sd=numpyro.sample("persistence_sd", dist.LogNormal(np.log(0.8), 0.5)),
        boredom_mean=numpyro.sample("boredom_mean", dist.Beta(1.0, 30.0)),
        boredom_concentration=numpyro.sample(
            "boredom_concentration", dist.LogNormal(np.log(20.0), 1.5)
        ),
    )


def observation_distributions(pass_mean, churn_mean, pass_precision, churn_precision, players):
    """The likelihood of one level's telemetry given its mean-field rates (module docstring).

    Shapes broadcast: rates ``(..., n_obs)`` with precisions ``(..., 1)`` score many draws at
    once. Returns ``(pass_dist, churn_dist)``; with ``players`` the churn distribution is over
    the *count* of churned players (see :func:`churn_observation`).
    """
    mu_p = jnp.clip(pass_mean, _RATE_FLOOR, 1.0 - _RATE_FLOOR)
    mu_c = jnp.clip(churn_mean, _RATE_FLOOR, 1.0 - _RATE_FLOOR)
    phi = predictive_precision(pass_precision, players)
    pass_dist = dist.Beta(mu_p * phi, (1.0 - mu_p) * phi)
    a_c, b_c = mu_c * churn_precision, (1.0 - mu_c) * churn_precision
    if players is None:
        return pass_dist, dist.Beta(a_c, b_c)
    # Integer trials: the Beta-binomial's sampler (predictive draws) needs them.
    return pass_dist, dist.BetaBinomial(
        a_c, b_c, total_count=jnp.asarray(players).astype(jnp.int32)
    )


def churn_observation(churn_rate, players):
    """What the churn likelihood scores: the rate, or with ``players`` the churned count."""
    if churn_rate is None or players is None:
        return churn_rate
    return jnp.round(jnp.asarray(churn_rate) * players)


TRUE_PARAMS = {
    "difficulty_intercept": -1.0,
    "difficulty_sd": 0.5,
    "skill_sd": 1.0,
    "learning_rate": 0.1,
    "persistence_median": 15.0,
    "persistence_sd": 0.8,
    "boredom_mean": 0.02,
    "boredom_concentration": 30.0,
    "pass_precision": 150.0,
    "churn_precision": 500.0,
}
"""Default truth for :func:`simulate_dataset`: rates like a released puzzle game's."""


def simulate_dataset(
    n_levels: int,
    n_features: int = 3,
    *,
    truth: dict | None = None,
    players: int | None = 95_266,
    seed: int = 0,
    grid: TypeGrid = DEFAULT_GRID,
):
    """Draw Features and Human tables from :func:`population_model` with known parameters.

    Features are independent standard normals; ``difficulty_coef`` defaults to a fixed
    decreasing pattern ``(0.8, -0.5, 0.3, ...)`` and ``difficulty_eps`` is drawn. With
    ``players``, the cohort shrinks level by level by its own simulated churn counts and the
    Human table has a ``players`` column; without, rates come from the Beta likelihoods.

    Returns ``(features, human, truth)``: DataFrames with a ``level`` column (1-based) and the
    dict of every parameter value used, including ``difficulty_eps`` and the latent rates.
    """
    import pandas as pd

    rng = np.random.default_rng(seed)
    truth = {**TRUE_PARAMS, **(truth or {})}
    pattern = np.array([0.8, -0.5, 0.3, -0.2, 0.1])
    truth.setdefault("difficulty_coef", np.resize(pattern, n_features)[:n_features])
    truth["difficulty_coef"] = np.asarray(truth["difficulty_coef"], dtype=float)
    x = rng.normal(size=(n_levels, n_features))
    truth.setdefault("difficulty_eps", rng.normal(size=n_levels))
    scale = skill_scale(truth["skill_sd"])
    d = scale * (
        truth["difficulty_intercept"]
        + x @ truth["difficulty_coef"]
        + truth["difficulty_sd"] * np.asarray(truth["difficulty_eps"])
    )
    population = population_params({k: truth[k] for k in POPULATION_SITES})
    rates = {k: np.asarray(v, dtype=float) for k, v in level_rates(d, population, grid).items()}
    mu_p = np.clip(rates["pass_rate"], _RATE_FLOOR, 1 - _RATE_FLOOR)
    mu_c = np.clip(rates["churn_rate"], _RATE_FLOOR, 1 - _RATE_FLOOR)
    kp, kc = truth["pass_precision"], truth["churn_precision"]
    human = {"level": np.arange(1, n_levels + 1)}
    if players is None:
        human["pass_rate"] = rng.beta(mu_p * kp, (1 - mu_p) * kp)
        human["churn_rate"] = rng.beta(mu_c * kc, (1 - mu_c) * kc)
    else:
        n = np.zeros(n_levels, dtype=np.int64)
        churned = np.zeros(n_levels, dtype=np.int64)
        alive = players
        for level in range(n_levels):  # the cohort's size depends on earlier churn draws
            n[level] = alive
            churned[level] = rng.binomial(alive, rng.beta(mu_c[level] * kc, (1 - mu_c[level]) * kc))
            alive -= churned[level]
        phi = predictive_precision(kp, n.astype(float))
        human["pass_rate"] = rng.beta(mu_p * phi, (1 - mu_p) * phi)
        human["churn_rate"] = churned / n
        human["players"] = n
    names = [f"x{i + 1}" for i in range(n_features)]
    features = pd.DataFrame(x, columns=names)
    features.insert(0, "level", np.arange(1, n_levels + 1))
    truth.update(
        difficulty=d, pass_rate_latent=rates["pass_rate"], churn_rate_latent=rates["churn_rate"]
    )
    return features, pd.DataFrame(human), truth
