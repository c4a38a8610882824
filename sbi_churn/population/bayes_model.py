"""The Bayesian player-population model as a NumPyro model function, and data simulated from it.

Generative story, for a sequence of ``L`` levels with standardised features ``x_l`` (``F`` of
them) and telemetry on a subset ``O`` of the levels::

    a       ~ Normal(0, 2)                      difficulty_intercept
    beta_f  ~ Normal(0, 1/sqrt(F)),  f = 1..F   difficulty_coef
    sd_d    ~ HalfNormal(1)                     difficulty_sd
    r_l     ~ Normal(0, sd_d),  l = 1..L        the level's residual difficulty
    skill_sd              ~ LogNormal(log 1, 0.5)
    c       = sqrt(1 + pi skill_sd^2 / 8)
    d_l     = c (a + x_l . beta + r_l)          difficulty
    g       = 0                                 no learning within a level (below)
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
learned pass-rate precision beside ``r_l`` competes with ``sd_d`` for the same misfit with one
observation per level, a ridge no sampler crosses quickly (the model before this one had it,
and did not converge on its own simulated world; ``docs/concepts/predictors.md``). The
churn rate keeps a learned precision: given the difficulty the pass rate fixes, the churn rate
is a function of the globals, and ``kappa`` is its misfit.

**How NUTS sees it: the observed levels' residuals are not sampled.** Given the globals and the
earlier levels, a level's mean-field pass rate falls strictly with ``r_l``, so the observed
pass rate fixes ``r_l`` (:func:`~sbi_churn.population.difficulty_solve.solve_cascade` solves
for it, every level at once). Linearise the level's mean-field pass rate in its residual at
the solved one, ``pass_l(r) ~ f_l + D_l (r - r*_l)`` (``D_l = d pass_l / d r_l < 0``, ``f_l``
the mean field at ``r*_l``), and integrate ``r_l ~ Normal(0, sd_d)`` out:

    log p(pass_rate_obs_l | globals, levels < l)
        = log Normal(pass_rate_obs_l; f_l - D_l r*_l, sqrt(D_l^2 sd_d^2 + sigma_l^2)).

Where the solve reached the root (``f_l`` is the observed rate) this is the change of variables
``log Normal(r*_l; 0, sqrt(sd_d^2 + s_l^2)) + log |dr_l / dpass_l|``, ``s_l = sigma_l / |D_l|``
the sampling noise carried to the residual scale (first order in ``sigma_l``, at most ``0.5 /
sqrt(n_l)``; exact without a player count). Where no residual gives the observed rate (a
population whose mean field is flat in the difficulty, e.g. a skill spread so wide that the
quadrature's few skill nodes pass or fail deterministically), the form keeps the misfit
``pass_rate_obs_l - f_l`` in the density instead of rewarding the flat map's large
``|dr_l / dpass_l|`` (why it matters: ``docs/concepts/predictors.md``). So NUTS moves in the
globals alone (and the levels without telemetry before the last observed one, sampled
non-centred as ``eps_l ~ Normal(0, 1)``, site ``difficulty_free``; the levels after it are not
in the model, since nothing observed depends on them), and a change of a global that every
observed level's difficulty must follow (a shift of skill or persistence) costs it nothing: the
difficulties follow exactly. The residual is integrated out of this density, but it is
conditional on the earlier levels' telemetry (their solved difficulties set who reaches level
``l``), so leaving one level out would change every later level's factor too: PSIS-LOO on these
factors is not leave-one-level-out, and the fits compare models by the future-levels split
instead. ``difficulty_eps`` records ``r_l / sd_d`` for every modelled level, for an observed
level at the posterior mean of ``r_l`` given the globals under the same linearisation,
``sd_d D_l (pass_rate_obs_l - f_l + D_l r*_l) / (D_l^2 sd_d^2 + sigma_l^2)`` (``r*_l sd_d^2 /
(sd_d^2 + s_l^2)`` at the root).

Without observed pass rates (``pass_rate=None``: prior or posterior predictive draws) every
level is sampled non-centred (``difficulty_free``) and the observations are drawn from the
story above, by the same code.

Skill and the mean field's difficulty are in units of the attempt noise (``t = 1``). The
sampled difficulty is in *marginal* units: ``E_s[sigmoid(s - d)] ~ sigmoid(-d/c)``
(probit approximation), so ``a + x_l . beta + r_l`` is about the logit of the average player's
first-attempt failure whatever ``skill_sd`` is; without ``c`` every difficulty would have to
move with ``skill_sd``, a curved ridge.

**The spreads are sampled on a linear scale.** ``skill_sd`` and ``persistence_sd`` keep their
LogNormal priors, but NUTS moves each in the coordinate ``u`` with ``x = tau softplus(u / tau)``,
``tau = 0.1``: linear above ``tau``, logarithmic below it (where the priors have almost no mass),
the prior's density carried over exactly by the Jacobian. A spread of 0 is an ordinary point
of the likelihood: skills ``s`` and ``-s``, or log-persistence offsets ``z`` and ``-z``, make the
same population (the quadrature's nodes are symmetric), so the likelihood is an even, smooth
function of the spread, flat at 0. A log coordinate stretches that flat neighbourhood into a
tail as long as the prior allows, along which the globals that trade against the spread
(persistence median, intercept) follow a curve no constant mass matrix fits; on the linear
coordinate the posterior is close to Gaussian.

**No learning within a level.** The mean field can raise a player's logit by ``g`` after each
failed attempt (:mod:`~sbi_churn.population.typegrid`); this model sets ``g = 0``. With one
pass rate and one churn rate per level, a sampled ``g`` trades against the persistence (a
curved ridge) and was the worst-mixing parameter of most fits, for no gain in accuracy; what
learning does to a level's rates, persistence and skill absorb. The comparison is in
``docs/concepts/predictors.md``.

Why these priors:

* ``difficulty_intercept``: Normal(0, 2) spans first-attempt pass probabilities of about
  2 %-98 % for an average player; the data pin it down.
* ``difficulty_coef``: features are standardised, so one unit of a coefficient is one standard
  deviation of the feature; Normal(0, 1/sqrt(F)) gives the ``F`` of them together a prior
  spread of one logit unit whatever ``F`` is, while one strong feature (a coefficient of 1-2
  standard deviations) stays within the prior's reach.
* ``difficulty_sd``: HalfNormal(1): what features cannot explain is at most of the order of the
  whole difficulty spread.
* ``skill_sd``: LogNormal(0, 0.5): players differ by about as much as one attempt's noise,
  within a factor of 3 either way.
* ``persistence_median`` / ``persistence_sd``: casual players retry a level many times
  before they quit on it (median 20 failures, 2.7-150 within two sd); the log-scale spread
  0.3-2 keeps the discretised distribution from collapsing onto one value, which would make its
  gradient vanish. The type grid represents up to 400 attempts, so the prior's upper range is
  not cut off.
* ``boredom_mean``: Beta(1, 30) has mean 3 % and 95 % of its mass below 10 %: quitting right
  after a pass is rare, as the 0.3 %-5 % churn rates of released games show.
* ``boredom_concentration``: LogNormal(log 20, 1.5) covers near-homogeneous boredom (large) and
  a few easily bored players who leave early (small).
* ``churn_precision``: the population model is an approximation, so its churn misfit is
  learned; the prior median (misfit sd about 0.008 on a churn rate of 0.02) with 1.5 log-units
  of spread lets the data decide.

The measurements behind these choices are in ``docs/concepts/predictors.md``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.distributions import constraints
from numpyro.distributions.transforms import (
    AffineTransform,
    ComposeTransform,
    SoftplusTransform,
    biject_to,
)

from .difficulty_solve import solve_cascade
from .typegrid import DEFAULT_GRID, PopulationParams, TypeGrid, level_rates

__all__ = [
    "GLOBAL_SITES",
    "POPULATION_SITES",
    "TRUE_PARAMS",
    "churn_distribution",
    "churn_observation",
    "pass_sampling_sd",
    "population_model",
    "population_params",
    "sample_population",
    "simulate_dataset",
    "skill_scale",
]

POPULATION_SITES = (
    "skill_sd",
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
    "churn_precision",
)
"""Every parameter that is not per level (``difficulty_coef`` has one entry per feature)."""

_RATE_FLOOR = 1e-6  # keeps Beta shapes positive where the mean field is numerically 0 or 1
_LINEAR_ABOVE = 0.1  # tau of the spreads' sampling coordinate (module docstring)


class _SpreadConstraint(constraints._GreaterThan):
    """A spread ``x > 0`` whose unconstrained coordinate ``u`` has ``x = tau softplus(u / tau)``.

    The coordinate is linear above ``tau`` and logarithmic below (module docstring: the
    likelihood is even and smooth in a spread at 0, so a log coordinate stretches a flat
    stretch into a long tail).
    """

    def __init__(self, lower_bound=0.0):
        super().__init__(lower_bound)


_SPREAD = _SpreadConstraint()


@biject_to.register(_SpreadConstraint)
def _spread_coordinate(constraint):
    return ComposeTransform(
        [
            AffineTransform(0.0, 1.0 / _LINEAR_ABOVE),
            SoftplusTransform(),
            AffineTransform(0.0, _LINEAR_ABOVE),
        ]
    )


class _SpreadLogNormal(dist.LogNormal):
    """LogNormal prior of a spread, sampled on the spread coordinate."""

    support = _SPREAD


def skill_scale(skill_sd):
    """``c = sqrt(1 + pi skill_sd^2 / 8)``: the factor from marginal to per-player logit units."""
    return (1.0 + np.pi * skill_sd**2 / 8.0) ** 0.5


def population_params(values: dict) -> PopulationParams:
    """:class:`PopulationParams` of the mean field from the model's sites (arrays of draws ok).

    The model has no within-level learning: the mean field gets ``learning_rate=None``.
    """
    return PopulationParams(
        skill_sd=values["skill_sd"],
        learning_rate=None,
        persistence_median=values["persistence_median"],
        persistence_sd=values["persistence_sd"],
        boredom_mean=values["boredom_mean"],
        boredom_concentration=values["boredom_concentration"],
    )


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


def churn_observation(churn_rate, players):
    """What the churn likelihood scores: the rate, or with ``players`` the churned count."""
    if churn_rate is None or players is None:
        return churn_rate
    return jnp.round(jnp.asarray(churn_rate) * players)


def population_model(
    features,
    observed_levels=None,
    pass_rate=None,
    churn_rate=None,
    players=None,
    *,
    grid: TypeGrid = DEFAULT_GRID,
):
    """NumPyro model of per-level pass and churn rates (see the module docstring for the math).

    With telemetry every per-level site covers the levels through the last observed one. A
    level's rates depend on it and the levels before it only, so the later ones cannot change
    the likelihood and their posterior is their prior; the predictor draws their residuals
    and computes their rates after sampling, so NUTS does not spend its adaptation on them.

    Parameters
    ----------
    features:
        Standardised features of every level of the sequence, shape ``(L, F)``.
    observed_levels:
        0-based positions of the levels with telemetry, shape ``(n_obs,)``, increasing (a
        numpy array: it sets the model's structure); ``None`` means every level.
    pass_rate, churn_rate:
        Observed rates at those levels, shape ``(n_obs,)``, pass rates strictly inside (0, 1);
        ``pass_rate=None`` draws both (prior or posterior predictive). With ``players``,
        ``churn_rate`` holds the *rates* and the likelihood uses the count
        ``round(churn_rate * players)``.
    players:
        Players who tried each observed level, shape ``(n_obs,)``, or ``None``.
    grid:
        The type grid of the mean field.
    """
    features = jnp.asarray(features)
    n_levels, n_features = features.shape
    observed_levels = (
        np.arange(n_levels) if observed_levels is None else np.asarray(observed_levels)
    )
    intercept = numpyro.sample("difficulty_intercept", dist.Normal(0.0, 2.0))
    coef = numpyro.sample(
        "difficulty_coef",
        dist.Normal(0.0, 1.0 / np.sqrt(n_features)).expand([n_features]).to_event(1),
    )
    sd_d = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    population = sample_population()
    skill_sd = population.skill_sd
    kappa = numpyro.sample("churn_precision", dist.LogNormal(np.log(300.0), 1.5))
    # Marginal units: E_s[sigmoid(s - d)] ~ sigmoid(-d / c), so scaling by c keeps a level's
    # average pass probability fixed while skill_sd moves (no banana between the two).
    scale = skill_scale(skill_sd)
    mean_d = intercept + features @ coef
    n = None if players is None else jnp.asarray(players, dtype=mean_d.dtype)
    at = observed_levels

    if pass_rate is None:  # predictive draws: every residual sampled, observations drawn
        with numpyro.plate("free_level", n_levels):
            eps = numpyro.sample("difficulty_free", dist.Normal(0.0, 1.0))
        numpyro.deterministic("difficulty_eps", eps)
        difficulty = numpyro.deterministic("difficulty", scale * (mean_d + sd_d * eps))
        rates = level_rates(difficulty, population, grid)
        pass_mean = numpyro.deterministic("pass_rate_latent", rates["pass_rate"])
        numpyro.deterministic("pass_rate_sq_latent", rates["pass_rate_sq"])
        churn_mean = numpyro.deterministic("churn_rate_latent", rates["churn_rate"])
        sigma = pass_sampling_sd(pass_mean[at], rates["pass_rate_sq"][at], n)
        with numpyro.plate("observed_level", at.size):
            if n is None:
                numpyro.deterministic("pass_rate_obs", pass_mean[at])
            else:
                numpyro.sample("pass_rate_obs", dist.Normal(pass_mean[at], sigma))
            numpyro.sample("churn_rate_obs", churn_distribution(churn_mean[at], kappa, n))
        return

    # Only the levels through the last observed one: a later level cannot change the
    # likelihood, so its posterior is its prior (the predictor draws it after sampling).
    through = int(at.max()) + 1
    observed = np.zeros(through, dtype=bool)
    observed[at] = True
    free = np.flatnonzero(~observed)
    mean_d = mean_d[:through]
    given = jnp.zeros(through, dtype=mean_d.dtype)
    eps = jnp.zeros(through, dtype=mean_d.dtype)
    if free.size:
        with numpyro.plate("free_level", free.size):
            eps_free = numpyro.sample("difficulty_free", dist.Normal(0.0, 1.0))
        given = given.at[free].set(scale * (mean_d[free] + sd_d * eps_free))
        eps = eps.at[free].set(eps_free)
    # jnp, not numpy: MCMC(jit_model_args=True) passes the data traced (the SBC benchmark).
    target = jnp.full(through, 0.5, dtype=mean_d.dtype).at[at].set(pass_rate)
    rates = solve_cascade(target, observed, given, population, grid)

    # The observed pass rates: the residual integrated out of the mean field linearised at
    # the solved residual (module docstring); the change of variables where the solve
    # reached the root, a misfit penalty where it could not.
    solved = rates["difficulty"][at] / scale - mean_d[at]
    sigma = pass_sampling_sd(rates["pass_rate"][at], rates["pass_rate_sq"][at], n)
    slope = -scale * jnp.exp(-rates["log_jacobian"][at])  # d pass_l / d r_l < 0
    centre = rates["pass_rate"][at] - slope * solved
    spread2 = (slope * sd_d) ** 2 + sigma**2
    log_density = dist.Normal(centre, jnp.sqrt(spread2)).log_prob(target[at])
    with numpyro.plate("observed_level", at.size):
        numpyro.factor("pass_rate_obs", log_density)
    numpyro.deterministic("pass_rate_log_density", log_density)
    # E[r_l | globals, pass_rate_obs_l] / sd_d under the same linearisation.
    eps = eps.at[at].set(sd_d * slope * (target[at] - centre) / spread2)
    numpyro.deterministic("difficulty_eps", eps)
    numpyro.deterministic("difficulty", rates["difficulty"])
    numpyro.deterministic("pass_rate_latent", rates["pass_rate"])
    numpyro.deterministic("pass_rate_sq_latent", rates["pass_rate_sq"])
    churn_mean = numpyro.deterministic("churn_rate_latent", rates["churn_rate"])
    with numpyro.plate("observed_level", at.size):
        numpyro.sample(
            "churn_rate_obs",
            churn_distribution(churn_mean[at], kappa, n),
            obs=churn_observation(churn_rate, n),
        )


def sample_population() -> PopulationParams:
    """Sample the population parameters (priors and sampling coordinates in the module
    docstring); the mean field's parameters by :func:`population_params`. The one home of
    these priors: any model of the population samples them here."""
    return population_params(
        {
            "skill_sd": numpyro.sample("skill_sd", _SpreadLogNormal(0.0, 0.5)),
            "persistence_median": numpyro.sample(
                "persistence_median", dist.LogNormal(np.log(20.0), 1.0)
            ),
            "persistence_sd": numpyro.sample("persistence_sd", _SpreadLogNormal(np.log(0.8), 0.5)),
            "boredom_mean": numpyro.sample("boredom_mean", dist.Beta(1.0, 30.0)),
            "boredom_concentration": numpyro.sample(
                "boredom_concentration", dist.LogNormal(np.log(20.0), 1.5)
            ),
        }
    )


TRUE_PARAMS = {
    "difficulty_intercept": -1.0,
    "difficulty_sd": 0.5,
    "skill_sd": 1.0,
    "persistence_median": 15.0,
    "persistence_sd": 0.8,
    "boredom_mean": 0.02,
    "boredom_concentration": 30.0,
    "churn_precision": 500.0,
}
"""Default truth for :func:`simulate_dataset`: rates like a released puzzle game's."""

_PASS_CLIP = 1e-4  # a simulated pass rate stays inside (0, 1), as a mean over players does


def simulate_dataset(
    n_levels: int,
    n_features: int = 3,
    *,
    truth: dict | None = None,
    players: int | None = 95_266,
    seed: int = 0,
    grid: TypeGrid = DEFAULT_GRID,
):
    """Draw Features and Human tables from the story of :func:`population_model` with known
    parameters.

    Features are independent standard normals; ``difficulty_coef`` defaults to a fixed
    decreasing pattern ``(0.8, -0.5, 0.3, ...)`` and ``difficulty_eps`` is drawn. With
    ``players``, the cohort shrinks level by level by its own simulated churn counts (which is
    why this is a loop over levels and not the model's predictive draws, which take the player
    counts as given), pass rates carry their sampling noise and the Human table has a
    ``players`` column; without, pass rates are the mean field's and churn rates Beta draws.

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
    mu_c = np.clip(rates["churn_rate"], _RATE_FLOOR, 1 - _RATE_FLOOR)
    kc = truth["churn_precision"]
    human = {"level": np.arange(1, n_levels + 1)}
    if players is None:
        human["pass_rate"] = np.clip(rates["pass_rate"], _PASS_CLIP, 1 - _PASS_CLIP)
        human["churn_rate"] = rng.beta(mu_c * kc, (1 - mu_c) * kc)
    else:
        n = np.zeros(n_levels, dtype=np.int64)
        churned = np.zeros(n_levels, dtype=np.int64)
        alive = players
        for level in range(n_levels):  # the cohort's size depends on earlier churn draws
            n[level] = alive
            churned[level] = rng.binomial(alive, rng.beta(mu_c[level] * kc, (1 - mu_c[level]) * kc))
            alive -= churned[level]
        sigma = pass_sampling_sd(rates["pass_rate"], rates["pass_rate_sq"], n, xp=np)
        noisy = rates["pass_rate"] + sigma * rng.normal(size=n_levels)
        human["pass_rate"] = np.clip(noisy, _PASS_CLIP, 1 - _PASS_CLIP)
        human["churn_rate"] = churned / n
        human["players"] = n
    names = [f"x{i + 1}" for i in range(n_features)]
    features = pd.DataFrame(x, columns=names)
    features.insert(0, "level", np.arange(1, n_levels + 1))
    truth.update(
        difficulty=d, pass_rate_latent=rates["pass_rate"], churn_rate_latent=rates["churn_rate"]
    )
    return features, pd.DataFrame(human), truth
