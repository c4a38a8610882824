"""Study: where one log-density gradient of the population model spends its time (bundled
forecast data, 134 observed levels), part by part, with each of the mean field's shortcuts
against the general computation it replaced, timed in the same process.

The shortcuts: without within-level learning (``learning_rate=None``) every attempt of a level
passes with the same probability, so ``log Q_j = -e_j softplus(s - d)`` needs one softplus a
skill node and level and no sum over the attempt axis (general path: ``learning_rate=0.0``,
35 softplus and a ``(J, J)`` product); the survivors' exclusive sum over earlier levels in
blocks of 16 levels (:func:`sbi_churn.population.typegrid._sum_before`) instead of one
product with an ``L x L`` triangular matrix. Pin it to one core:

    taskset -c 0 python benchmarks/studies/gradient_cost.py   # results/gradient_cost.txt
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from unittest import mock

import jax
import jax.numpy as jnp
import numpy as np
from numpyro.infer.util import initialize_model

from sbi_churn.population import bayes_model, difficulty_solve, typegrid

REPEATS = 300


def milliseconds(function, *args) -> float:
    """Median milliseconds of a compiled call, over three rounds of :data:`REPEATS` calls."""
    jax.block_until_ready(function(*args))
    rounds = []
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(REPEATS):
            jax.block_until_ready(function(*args))
        rounds.append((time.perf_counter() - start) / REPEATS * 1e3)
    return float(np.median(rounds))


def dense_sum_before(x):
    """The survivors' exclusive sum as one product with an ``L x L`` triangular matrix."""
    n = x.shape[-1]
    return x @ jnp.asarray(np.triu(np.ones((n, n)), 1), dtype=x.dtype)


def potential_gradient(kwargs: dict):
    """The jitted value-and-gradient of the model's potential and its initial point."""
    jax.clear_caches()  # the jitted solve would otherwise reuse a trace from before a patch
    info = initialize_model(
        jax.random.PRNGKey(0),
        bayes_model.population_model,
        model_kwargs=kwargs,
        validate_grad=False,
    )
    return jax.jit(jax.value_and_grad(info.potential_fn)), info.param_info.z


def main() -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from bench_grid import bundled_model_kwargs

    kwargs = bundled_model_kwargs()
    grid = typegrid.DEFAULT_GRID
    general = typegrid.PopulationParams(1.0, 0.0, 40.0, 0.8, 0.02, 20.0)
    params = {
        "no learning (None)": jax.tree.map(jnp.float32, general._replace(learning_rate=None)),
        "learning 0.0 (general)": jax.tree.map(jnp.float32, general),
    }
    d = jnp.asarray(np.random.default_rng(0).normal(0.0, 1.0, 168), jnp.float32)
    observed = np.zeros(168, dtype=bool)
    observed[:134] = True
    target = jnp.full(168, 0.5).at[:134].set(jnp.asarray(kwargs["pass_rate"], jnp.float32))
    print(f"bundled forecast: 134 observed of 168 levels, grid {grid.describe()}, ms a call")
    print(f"{'part':44s} " + " ".join(f"{name:>22s}" for name in params))

    def row(name, make):
        times = [milliseconds(*make(p)) for p in params.values()]
        print(f"{name:44s} " + " ".join(f"{t:22.3f}" for t in times), flush=True)

    row("per_type_rates", lambda p: (jax.jit(lambda x: typegrid.per_type_rates(x, p, grid)), d))
    row(
        "cascade_terms (rates + forward derivative)",
        lambda p: (jax.jit(lambda x: difficulty_solve.cascade_terms(x, p, grid)), d),
    )
    row(
        "solve_cascade, value",
        lambda p: (
            jax.jit(lambda t: difficulty_solve.solve_cascade(t, observed, d, p, grid)),
            target,
        ),
    )

    def solve_gradient(p):
        def churn_sum(q):
            return difficulty_solve.solve_cascade(target, observed, d, q, grid)["churn_rate"].sum()

        return jax.jit(jax.grad(churn_sum)), p

    row("solve_cascade, gradient of the churn sum", solve_gradient)
    log_pass = typegrid.per_type_rates(d, params["no learning (None)"], grid)[2]
    shares = jax.jit(lambda x: typegrid.survivor_shares(x, general, grid))
    blocked = milliseconds(shares, log_pass)
    with mock.patch.object(typegrid, "_sum_before", dense_sum_before):
        jax.clear_caches()
        dense = milliseconds(
            jax.jit(lambda x: typegrid.survivor_shares(x, general, grid)), log_pass
        )
    print(
        f"survivor_shares: blocks of 16 levels {blocked:.3f} ms, one L x L product {dense:.3f} ms"
    )

    print("\nthe model's potential, value and gradient (what NUTS calls), ms:")
    now = milliseconds(*potential_gradient(kwargs))

    shortcut_params = bayes_model.population_params

    def general_params(values):  # the general path, learning 0.0
        return shortcut_params(values)._replace(learning_rate=0.0 * values["skill_sd"])

    with mock.patch.object(bayes_model, "population_params", general_params):
        learning_zero = milliseconds(*potential_gradient(kwargs))
    with (
        mock.patch.object(bayes_model, "population_params", general_params),
        mock.patch.object(typegrid, "_sum_before", dense_sum_before),
    ):
        before = milliseconds(*potential_gradient(kwargs))
    print(f"  both shortcuts (the default)            {now:7.3f}")
    print(f"  general attempt path, blocked survivors {learning_zero:7.3f}")
    print(f"  neither (session 24's code)             {before:7.3f}   ratio {before / now:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
