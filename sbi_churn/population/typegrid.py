"""The exact mean-field player-population model on a type grid (JAX, differentiable).

A player is a type ``(s, m, b)``: skill ``s ~ N(0, skill_sd^2)``, persistence ``m`` (the number
of failed attempts it tolerates on one level, ``m = floor(P)`` with ``P ~ LogNormal(log
persistence_median, persistence_sd^2)``, the mass above ``max_failures`` lumped at
``max_failures``) and boredom ``b ~ Beta(alpha, beta)`` (the probability of quitting right after
a pass), all independent at level 1. On level ``l`` of difficulty ``d_l`` the ``k``-th attempt
(``k = 1, 2, ...``) passes with

    p_k = sigmoid((s + g (k - 1) - d_l) / t),

``g`` the within-level learning per failed attempt and ``t`` the attempt noise (fixed to 1: it
sets the unit of skill and difficulty, which are only identified up to that scale). A type that
tolerates ``m`` failures makes at most ``m + 1`` attempts, so with ``Q_k = prod_{j<=k} (1 - p_j)``

    P(pass)             = 1 - Q_{m+1}
    E[1/attempts 1{pass}] = sum_{k<=m+1} p_k Q_{k-1} / k
    P(fail out)         = Q_{m+1}
    P(churn)            = P(fail out) + P(pass) b,      survival  S = P(pass) (1 - b).

The sums over ``k`` are cumulative sums along the attempt axis, and the persistence axis *is* the
attempt axis (``m`` failures tolerated reads entry ``m``), so one pass over a
``(skill, attempt, level)`` array gives every type.

Who plays level ``l``: the share of type ``(s, m, b)`` is ``w0 * prod_{j<l} S_j``. Because ``b``
enters every survival factor as ``(1 - b)``, the share factorises into a ``(s, m)`` part
``w0(s, m) prod_{j<l} P_j(pass | s, m)`` and a boredom part ``pi(b) (1 - b)^(l-1)``: survivors at
level ``l`` have boredom ``Beta(alpha, beta + l - 1)`` whatever their skill and persistence, with
mean ``alpha / (alpha + beta + l - 1)``. So the grid is skill x persistence only, the churn rate is

    churn_l = F_l + (1 - F_l) alpha / (alpha + beta + l - 1),   F_l = E_l[P(fail out)],

and the survivor shares are an exclusive cumulative sum of ``log P(pass)`` along the level axis,
normalised per level with a log-sum-exp: no Python loop and no scan over levels. Skill is
integrated by Gauss-Hermite quadrature (``n_skill`` nodes, probabilists' form).

Precision: float32 (JAX's default) is enough. On 168 levels at the benchmark's parameters the
rates and their gradients agree with a float64 evaluation to about 2e-7 (relative), far below
any likelihood's resolution, and float32 halves the memory traffic of the big array.

Rates are the telemetry definitions: ``pass_rate`` the mean over players who tried the level of
``1/attempts`` (0 if never passed), ``churn_rate`` the share of those players who then stopped.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtr

__all__ = [
    "DEFAULT_GRID",
    "PopulationParams",
    "TypeGrid",
    "boredom_params",
    "level_rates",
    "persistence_pmf",
]


class PopulationParams(NamedTuple):
    """Global population parameters (scalars, or arrays of draws under ``jax.vmap``).

    Attributes
    ----------
    skill_sd:
        Standard deviation of skill at level 1, in difficulty units.
    learning_rate:
        ``g``: skill gained per failed attempt within a level.
    persistence_median:
        Median of the latent persistence ``P``; ``m = floor(P)`` failures are tolerated.
    persistence_sd:
        Log-scale standard deviation of ``P`` (its dispersion).
    boredom_mean:
        ``alpha / (alpha + beta)``: mean probability of quitting after a pass, at level 1.
    boredom_concentration:
        ``alpha + beta``: how alike players are in boredom; small values mean the easily bored
        leave early and boredom among survivors falls fast with the level index.
    temperature:
        ``t``: attempt noise; fixed to 1 by the Bayesian model (scale identification).
    """

    skill_sd: float
    learning_rate: float
    persistence_median: float
    persistence_sd: float
    boredom_mean: float
    boredom_concentration: float
    temperature: float = 1.0


@dataclass(frozen=True)
class TypeGrid:
    """The quadrature grid of player types: ``n_skill`` skill nodes x ``max_failures + 1``.

    Attributes
    ----------
    n_skill:
        Gauss-Hermite nodes for the standard-normal skill integral.
    max_failures:
        Largest persistence represented; players with more tolerance are lumped here
        (they make at most ``max_failures + 1`` attempts on one level).
    """

    n_skill: int = 8
    max_failures: int = 40

    def __post_init__(self) -> None:
        if self.n_skill < 2 or self.max_failures < 1:
            raise ValueError("TypeGrid needs n_skill >= 2 and max_failures >= 1")

    @property
    def n_attempts(self) -> int:
        """Attempt-axis length ``K = max_failures + 1``."""
        return self.max_failures + 1

    def skill_nodes(self) -> tuple[np.ndarray, np.ndarray]:
        """Standard-normal nodes ``z`` and weights ``w`` (sum 1), shapes ``(n_skill,)``."""
        z, w = np.polynomial.hermite_e.hermegauss(self.n_skill)
        return z, w / w.sum()


DEFAULT_GRID = TypeGrid()
"""The default grid (the one the speed targets refer to)."""


def boredom_params(mean, concentration):
    """``(alpha, beta)`` of the level-1 boredom Beta from its mean and concentration."""
    return mean * concentration, (1.0 - mean) * concentration


def persistence_pmf(median, sd, max_failures: int, xp=jnp):
    """Probabilities of ``m = 0..max_failures`` tolerated failures, shape ``(max_failures+1,)``.

    ``P(m = j) = Phi((log(j+1) - log median)/sd) - Phi((log j - log median)/sd)`` for
    ``j < max_failures``; the tail ``P(P >= max_failures)`` is lumped at ``max_failures``.
    ``xp`` is ``jax.numpy`` (default) or ``numpy`` for the player-by-player simulation.
    """
    if xp is np:
        from scipy.special import ndtr as cdf
    else:
        cdf = ndtr
    edges = xp.arange(1, max_failures + 1) * 1.0
    inner = cdf((xp.log(edges) - xp.log(median)) / sd)
    cum = xp.concatenate([xp.zeros(1), inner, xp.ones(1)])
    return cum[1:] - cum[:-1]


def _cumprod(x, axis):
    return jax.lax.associative_scan(jnp.multiply, x, axis=axis)


@partial(jax.jit, static_argnames="grid")
def level_rates(difficulty, params: PopulationParams, grid: TypeGrid = DEFAULT_GRID) -> dict:
    """Mean-field pass and churn rates of a level sequence.

    Parameters
    ----------
    difficulty:
        ``d_l`` for the levels in play order, shape ``(n_levels,)``.
    params:
        The population parameters (scalars; ``jax.vmap`` this function over draws).
    grid:
        The type grid.

    Returns
    -------
    dict of arrays of shape ``(n_levels,)``:
        ``pass_rate`` (mean ``1/attempts``, 0 if never passed), ``churn_rate``, ``p_pass``
        (share of players who pass), ``p_fail_out`` (share who exhaust their persistence),
        ``boredom`` (mean boredom of the level's players), ``retention`` (share of starting
        players still playing after the level, ``prod_{j<=l} (1 - churn_j)``).
    """
    difficulty = jnp.asarray(difficulty)
    z_nodes, w_nodes = grid.skill_nodes()
    n_levels = difficulty.shape[0]
    dtype = difficulty.dtype
    attempt = jnp.arange(grid.n_attempts, dtype=dtype)  # k - 1
    skill = params.skill_sd * jnp.asarray(z_nodes, dtype=dtype)
    # Layout (skill, attempt, level): the level axis, the longest, is the innermost, so the
    # elementwise work vectorises and the sums over earlier attempts and earlier levels are
    # matrix products with constant triangular 0/1 matrices (cheap GEMMs on CPU, and their
    # gradients are GEMMs too); together about twice as fast as scans along other layouts.
    logits = (
        skill[:, None, None]
        + params.learning_rate * attempt[None, :, None]
        - difficulty[None, None, :]
    ) / params.temperature
    fail = jax.nn.sigmoid(-logits)  # 1 - p_k
    q = _cumprod(fail, axis=1)  # Q_k: every attempt up to k failed = P(fail out | m = k-1)
    q_before = jnp.concatenate([jnp.ones_like(q[:, :1]), q[:, :-1]], axis=1)  # Q_{k-1}
    upto = jnp.asarray(np.tril(np.ones((grid.n_attempts, grid.n_attempts))), dtype=dtype)
    # inv_pass[s, m, l] = sum_{k <= m} (Q_{k-1} - Q_k) / k = E[1/A 1{pass} | m]
    inv_pass = jnp.einsum("mk,skl->sml", upto, (q_before - q) / (attempt + 1.0)[:, None])
    log_pass = jnp.log1p(-jnp.minimum(q, 1.0 - 1e-7))
    # Survivor shares: exclusive sum of log P(pass) over earlier levels j < l.
    earlier = jnp.asarray(np.triu(np.ones((n_levels, n_levels)), 1), dtype=dtype)
    log_surv = log_pass @ earlier
    log_surv = log_surv - jnp.max(log_surv, axis=(0, 1), keepdims=True)
    w0 = (
        jnp.asarray(w_nodes, dtype=dtype)[:, None, None]
        * persistence_pmf(params.persistence_median, params.persistence_sd, grid.max_failures)[
            None, :, None
        ]
    )
    w = w0 * jnp.exp(log_surv)
    w = w / jnp.sum(w, axis=(0, 1), keepdims=True)
    pass_rate = jnp.sum(w * inv_pass, axis=(0, 1))
    p_fail_out = jnp.sum(w * q, axis=(0, 1))
    alpha, beta = boredom_params(params.boredom_mean, params.boredom_concentration)
    level_index = jnp.arange(n_levels, dtype=difficulty.dtype)  # l - 1
    boredom = alpha / (alpha + beta + level_index)
    p_pass = 1.0 - p_fail_out
    churn_rate = p_fail_out + p_pass * boredom
    retention = jnp.cumprod(1.0 - churn_rate)
    return {
        "pass_rate": pass_rate,
        "churn_rate": churn_rate,
        "p_pass": p_pass,
        "p_fail_out": p_fail_out,
        "boredom": boredom,
        "retention": retention,
    }
