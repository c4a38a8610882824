"""Study code (not the package's model): the mean-field cascade run level by level, with
each observed level's difficulty solved from its pass rate (JAX, differentiable).

:func:`~sbi_churn.population.typegrid.level_rates` maps difficulties ``d_1..d_L`` to rates.
Here the map runs the other way on the levels with telemetry: given a level's mean-field pass
rate ``p_l`` and the players who reach it (the survivors of the levels before), its difficulty
is the one root ``d_l`` of

    f_l(d) = sum_{s, m} w_l(s, m) E[1/A 1{pass} | s, m, d] - p_l = 0,

``w_l`` the share of type ``(s, m)`` among the level's players. ``f_l`` falls strictly with
``d`` (every type passes less often and later on a harder level) from 1 to 0, so the root exists
and is unique for ``0 < p_l < 1``. The survivors of level ``l`` then follow from ``d_l``, so one
scan over the levels gives every difficulty, rate and survivor share. A level without telemetry
keeps the difficulty it is given.

Derivatives: the root is found by Newton's method on ``logit f_l`` (a few steps from
``d = -logit p_l``, steps clipped) inside :func:`jax.lax.custom_root`, so gradients come from the
implicit function theorem, ``dd_l = -(df_l / dtheta) / f_l'(d_l)``, not from differentiating the
iterations. The change of variables from ``d_l`` to ``p_l`` has the triangular Jacobian
``dd_l / dp_l = 1 / f_l'(d_l)`` (earlier levels held fixed), returned as ``log_jacobian``.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from sbi_churn.population.typegrid import (
    DEFAULT_GRID,
    PopulationParams,
    TypeGrid,
    boredom_params,
    persistence_pmf,
)

__all__ = ["NEWTON_STEPS", "solve_cascade"]

NEWTON_STEPS = 3
"""Newton steps per level, from a start carried over from the level before (module docstring);
tests check the root against the forward mean field."""
_MAX_STEP = 2.0  # clip on one Newton step, in difficulty units: keeps the first steps safe


def _failed_through(d, skill, learning, attempt, upto):
    """``Q_k``, the probability that attempts ``1..k`` all fail, per skill node ``(n_skill, K)``.

    ``upto`` is the upper-triangular 0/1 matrix of the attempt axis: the sum of log failures
    over earlier attempts is one small matrix product, cheaper in XLA on CPU than a cumulative
    sum, and the only cumulative operation a level needs.
    """
    return jnp.exp(-jax.nn.softplus(skill[:, None] + learning * attempt[None, :] - d) @ upto)


def _level_terms(q, tail, w, k):
    """The level's mean-field sums from ``Q_k``: ``(E[1/A 1{pass}], E[1/A^2 1{pass}],
    P(fail out))`` over its players.

    ``tail[s, k]`` is the share of players of skill ``s`` who tolerate at least ``k - 1``
    failures (so reach attempt ``k`` if they keep failing), ``w[s, m]`` the share of type
    ``(s, m)``; a type ``(s, m)`` fails out with probability ``Q_{m+1}``.
    """
    q_before = jnp.concatenate([jnp.ones_like(q[:, :1]), q[:, :-1]], axis=1)
    passed_at = tail * (q_before - q)
    return jnp.sum(passed_at / k), jnp.sum(passed_at / k**2), jnp.sum(w * q)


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
    z_nodes, w_nodes = grid.skill_nodes()
    dtype = jnp.result_type(pass_rate, float)
    attempt = jnp.arange(grid.n_attempts, dtype=dtype)
    skill = params.skill_sd * jnp.asarray(z_nodes, dtype=dtype)
    learning = params.learning_rate
    upto = jnp.asarray(np.triu(np.ones((grid.n_attempts, grid.n_attempts))), dtype=dtype)
    log_w0 = jnp.log(jnp.asarray(w_nodes, dtype=dtype))[:, None] + jnp.log(
        jnp.maximum(
            persistence_pmf(params.persistence_median, params.persistence_sd, grid.max_failures),
            1e-30,
        )
    )[None, :].astype(dtype)

    k = attempt + 1.0

    def level(carry, inputs):
        log_w, offset = carry
        p_target, is_observed, d_given = inputs
        w = jax.nn.softmax(log_w.ravel()).reshape(log_w.shape)
        tail = w @ upto.T  # the pass-rate sums need only these tail shares, once a level

        def share(d):
            return _level_terms(_failed_through(d, skill, learning, attempt, upto), tail, w, k)[0]

        target_logit = jnp.log(p_target) - jnp.log1p(-p_target)

        def newton_step(d):
            f, slope = jax.jvp(share, (d,), (jnp.ones_like(d),))
            f = jnp.clip(f, 1e-12, 1.0 - 1e-7)
            gap = jnp.log(f) - jnp.log1p(-f) - target_logit
            move = gap * f * (1.0 - f) / jnp.minimum(slope, -1e-12)
            return d - jnp.clip(move, -_MAX_STEP, _MAX_STEP)

        root = jax.lax.stop_gradient(offset - target_logit)
        for _ in range(NEWTON_STEPS):
            root = jax.lax.stop_gradient(newton_step(root))
        # One last Newton step from the root, differentiated: at the root it moves d by ~0 and
        # its derivative is the implicit function theorem's, -(dgap/dtheta) / (dgap/dd).
        d = jnp.where(is_observed, newton_step(root), d_given)
        q, dq = jax.jvp(
            lambda x: _failed_through(x, skill, learning, attempt, upto), (d,), (jnp.ones_like(d),)
        )
        (pass_rate, pass_rate_sq, fail_out), (slope, _, _) = jax.jvp(
            lambda x: _level_terms(x, tail, w, k), (q,), (dq,)
        )
        log_jacobian = jnp.where(is_observed, -jnp.log(jnp.maximum(-slope, 1e-30)), 0.0)
        out = {
            "difficulty": d,
            "pass_rate": pass_rate,
            "pass_rate_sq": pass_rate_sq,
            "p_fail_out": fail_out,
            "log_jacobian": log_jacobian,
        }
        log_w = log_w + jnp.log1p(-jnp.minimum(q, 1.0 - 1e-7))
        p_here = jnp.clip(pass_rate, 1e-6, 1.0 - 1e-6)
        offset = d + jnp.log(p_here) - jnp.log1p(-p_here)
        return (log_w - jnp.max(log_w), offset), out

    pass_rate = jnp.asarray(pass_rate, dtype=dtype)
    safe_target = jnp.where(observed, pass_rate, 0.5)
    _, out = jax.lax.scan(
        level,
        (log_w0, jnp.zeros((), dtype)),
        (safe_target, jnp.asarray(observed), jnp.asarray(difficulty, dtype=dtype)),
    )
    alpha, beta = boredom_params(params.boredom_mean, params.boredom_concentration)
    boredom = alpha / (alpha + beta + jnp.arange(pass_rate.shape[0], dtype=dtype))
    out["churn_rate"] = out["p_fail_out"] + (1.0 - out["p_fail_out"]) * boredom
    return out
