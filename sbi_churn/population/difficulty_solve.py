"""The mean-field cascade run backwards: each observed level's difficulty solved from its pass
rate, every level at once (JAX, differentiable).

:func:`~sbi_churn.population.typegrid.level_rates` maps difficulties ``d_1..d_L`` to rates.
Here the map runs the other way on the levels with telemetry: given a level's mean-field pass
rate ``p_l`` and the players who reach it (the survivors of the levels before), its difficulty
is the one root ``d_l`` of

    f_l(d) = sum_t w_l(t) h_l(t) = p_l,    h_l(t) = E[1/A 1{pass} | t, d_l],

over the player types ``t = (persistence, skill node)``, ``w_l(t)`` the share of type ``t``
among level ``l``'s players. ``f_l`` falls strictly with ``d_l`` from 1 to 0, so the root exists
and is unique for ``0 < p_l < 1``; a level without telemetry keeps the difficulty it is given.

``f_l`` depends on ``d_j``, ``j <= l`` (the survivors of earlier levels, and ``d_l``), and its
Jacobian is lower triangular with a low-rank strict lower part,

    df_l / dd_l = D_l = sum_t w_l(t) dh_l(t) / dd_l,
    df_l / dd_j = sum_t A_l(t) B_j(t),   j < l,
    A_l(t) = w_l(t) (h_l(t) - f_l),   B_j(t) = d log P_j(pass | t) / dd_j

(a survivor share moves with ``d_j`` through ``log P_j(pass | t)``, renormalised over types).
Every term comes from one pass of the mean field with a forward derivative, and the ``L x L``
Jacobian from one matrix product, so a full Newton step on ``logit f_l(d) = logit p_l``
(levels without telemetry: ``d_l = given_l``) is one mean-field pass and one triangular solve.
It starts from the difficulty that gives ``p_l`` to the level-1 population (a table lookup),
takes ``NEWTON_STEPS`` full steps and ``CHORD_STEPS`` more with the last Jacobian (the
accuracy each step buys: ``docs/concepts/predictors.md``).

Derivatives: :func:`solve_difficulties` has a custom VJP from the implicit function theorem.
With ``G(d, theta) = 0`` the root equations and ``M = dG/dd`` (lower triangular), a cotangent
``v`` on ``d`` gives ``lambda = M^-T v`` (one triangular solve) and ``-lambda^T dG/dtheta``
(one reverse pass of the mean field at fixed ``d``), never differentiating the iterations. The
change of variables from ``d_l`` to ``p_l`` has the triangular Jacobian ``dd_l / dp_l = 1 /
D_l`` (earlier levels held fixed), returned as ``log_jacobian``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
from jax.scipy.linalg import solve_triangular

from .typegrid import (
    DEFAULT_GRID,
    PopulationParams,
    TypeGrid,
    churn_rates,
    per_type_rates,
    survivor_shares,
)

__all__ = ["CHORD_STEPS", "NEWTON_STEPS", "cascade_terms", "solve_cascade", "solve_difficulties"]

NEWTON_STEPS = 2
"""Full Newton steps from the first guess."""
CHORD_STEPS = 1
"""Then steps with the last full step's Jacobian (a forward pass each, no derivatives)."""
_MAX_STEP = 2.0  # clip on one Newton step per level, in difficulty units
_GUESS_POINTS = 64  # difficulties in the first guess's table


def cascade_terms(d, params: PopulationParams, grid: TypeGrid = DEFAULT_GRID) -> dict:
    """Mean-field rates of difficulties ``d`` and the pass rate's Jacobian terms (docstring).

    Returns ``pass_rate`` ``f``, ``pass_rate_sq``, ``p_fail_out``, ``slope`` (``D_l``) and the
    type-by-level factors ``A`` and ``B`` of the strict lower part, shapes ``(L,)`` and
    ``(S * J, L)``. Differentiable.
    """
    ones = jnp.ones_like(d)
    (h, h_sq, log_pass, q), (dh, _, dlog_pass, _) = jax.jvp(
        lambda x: per_type_rates(x, params, grid), (d,), (ones,)
    )
    w = survivor_shares(log_pass, params, grid)
    f = jnp.sum(w * h, axis=(0, 1))
    n_types = h.shape[0] * h.shape[1]
    return {
        "pass_rate": f,
        "pass_rate_sq": jnp.sum(w * h_sq, axis=(0, 1)),
        "p_fail_out": jnp.sum(w * q, axis=(0, 1)),
        "slope": jnp.sum(w * dh, axis=(0, 1)),
        "A": (w * (h - f)).reshape(n_types, -1),
        "B": dlog_pass.reshape(n_types, -1),
    }


def _logit(p):
    return jnp.log(p) - jnp.log1p(-p)


def _root_gap(d, params, target_logit, given, observed, grid):
    """``G(d)``: ``logit f_l - target_l`` where observed, ``d_l - given_l`` elsewhere."""
    h, _, log_pass, _ = per_type_rates(d, params, grid)
    f = jnp.sum(survivor_shares(log_pass, params, grid) * h, axis=(0, 1))
    return _gap(jnp.clip(f, 1e-7, 1.0 - 1e-7), d, target_logit, given, observed)


def _gap(f, d, target_logit, given, observed):
    """The root equations at pass rates ``f`` (clipped inside (0, 1)) and difficulties ``d``."""
    return jnp.where(observed, _logit(f) - target_logit, d - given)


def _gap_jacobian(d, params, target_logit, given, observed, grid):
    """``(G(d), M = dG/dd)``: ``M`` lower triangular, from :func:`cascade_terms`."""
    terms = cascade_terms(d, params, grid)
    f = jnp.clip(terms["pass_rate"], 1e-7, 1.0 - 1e-7)
    n = d.shape[0]
    lower = jnp.tril(terms["A"].T @ terms["B"], -1) + jnp.diag(terms["slope"])
    scaled = lower / (f * (1.0 - f))[:, None]
    m = jnp.where(observed[:, None], scaled, jnp.eye(n, dtype=d.dtype))
    return _gap(f, d, target_logit, given, observed), m


@partial(jax.custom_vjp, nondiff_argnums=(4,))
def solve_difficulties(params, target_logit, given, observed, grid):
    """Difficulties ``d`` with ``logit f_l(d) = target_logit_l`` where ``observed`` and
    ``d_l = given_l`` elsewhere (module docstring); ``(L,)`` arrays, ``observed`` boolean."""
    return _solve(params, target_logit, given, observed, grid)[0]


def _first_guess(params, target_logit, grid):
    """``d_l`` whose pass rate *for the level-1 population* is ``target_l``: the root of a
    one-level map read off a table of ``_GUESS_POINTS`` difficulties by interpolation."""
    dtype = target_logit.dtype
    table = jnp.linspace(-12.0, 16.0, _GUESS_POINTS, dtype=dtype)
    h, _, _, _ = per_type_rates(table, params, grid)
    _, w_nodes = grid.skill_nodes()
    pmf = grid.persistence(params.persistence_median, params.persistence_sd)
    w0 = pmf.astype(dtype)[:, None, None] * jnp.asarray(w_nodes, dtype=dtype)[None, :, None]
    f = jnp.clip(jnp.sum(w0 * h, axis=(0, 1)), 1e-7, 1.0 - 1e-7)
    # f falls with d: interpolate d against -logit f, which rises.
    return jnp.interp(-target_logit, -_logit(f), table)


def _solve(params, target_logit, given, observed, grid):
    d = jnp.where(observed, _first_guess(params, target_logit, grid), given)
    for step_index in range(NEWTON_STEPS + CHORD_STEPS):
        if step_index < NEWTON_STEPS:
            gap, m = _gap_jacobian(d, params, target_logit, given, observed, grid)
        else:  # the last full step's Jacobian again: a forward pass only
            gap = _root_gap(d, params, target_logit, given, observed, grid)
        step = solve_triangular(m, -gap, lower=True)
        d = d + jnp.clip(step, -_MAX_STEP, _MAX_STEP)
    return d, m


def _solve_fwd(params, target_logit, given, observed, grid):
    d, m = _solve(params, target_logit, given, observed, grid)
    return d, (d, m, params, target_logit, given, observed)


def _solve_bwd(grid, residuals, v):
    d, m, params, target_logit, given, observed = residuals
    lam = solve_triangular(m, v, lower=True, trans="T")
    _, vjp = jax.vjp(
        lambda p, t, g: _root_gap(d, p, t, g, observed, grid), params, target_logit, given
    )
    params_bar, target_bar, given_bar = vjp(-lam)
    return params_bar, target_bar, given_bar, None


solve_difficulties.defvjp(_solve_fwd, _solve_bwd)


@partial(jax.jit, static_argnames="grid")
def solve_cascade(
    pass_rate, observed, difficulty, params: PopulationParams, grid: TypeGrid = DEFAULT_GRID
) -> dict:
    """Difficulties and rates of a level sequence whose observed levels are set by pass rates.

    Parameters
    ----------
    pass_rate:
        Mean-field pass rate ``p_l`` of each level, shape ``(L,)``; read where ``observed``
        (values elsewhere are ignored but must be in (0, 1)).
    observed:
        Boolean ``(L,)``: where the difficulty is solved from ``pass_rate``.
    difficulty:
        ``(L,)``: the difficulty of the levels that are not ``observed`` (ignored elsewhere).
    params:
        Population parameters (scalars; ``jax.vmap`` over draws).
    grid:
        The type grid.

    Returns
    -------
    dict of ``(L,)`` arrays: ``difficulty``, ``pass_rate`` (mean field; equals the input where
    observed), ``pass_rate_sq`` (``E[1/A^2 1{pass}]``, for the sampling variance of a mean over
    players), ``churn_rate``, ``p_fail_out`` and ``log_jacobian`` (``log |dd_l / dp_l|``,
    0 where not observed).
    """
    dtype = jnp.result_type(pass_rate, float)
    pass_rate = jnp.asarray(pass_rate, dtype=dtype)
    observed = jnp.asarray(observed)
    target = jnp.where(observed, pass_rate, 0.5)
    d = solve_difficulties(
        params, _logit(target), jnp.asarray(difficulty, dtype=dtype), observed, grid
    )
    terms = cascade_terms(d, params, grid)
    return {
        "difficulty": d,
        "pass_rate": terms["pass_rate"],
        "pass_rate_sq": terms["pass_rate_sq"],
        "p_fail_out": terms["p_fail_out"],
        "log_jacobian": jnp.where(observed, -jnp.log(jnp.maximum(-terms["slope"], 1e-30)), 0.0),
        "churn_rate": churn_rates(terms["p_fail_out"], params)[0],
    }
