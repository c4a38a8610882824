"""How far the mean-field rates move when the type grid is coarsened, and what each grid costs.

For persistence medians of 5, 15, 44 and 150 failures (44 is the bundled forecast's posterior
median), 168 levels of difficulties drawn once, it prints the largest error of the pass rate and
the largest relative error of the churn rate of each grid (the skill nodes, and the attempt axis:
``8 x 41 exact`` is the former default, 8 nodes x 41 attempts one by one) against a fine one
(32 skill nodes x 400 attempts, exact; ``blocked 24``: exact up to 24 attempts, the former
default, against 16 now), and the cost of one gradient of the population model's
log density on the bundled forecast's data (134 levels with telemetry, F3P features) relative to
the default grid, in the same process.

    python benchmarks/bench_grid.py            # results: benchmarks/results/bench_grid.txt
"""

from __future__ import annotations

import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
from numpyro.infer.util import initialize_model

from sbi_churn.population.bayes_model import population_model
from sbi_churn.population.typegrid import DEFAULT_GRID, PopulationParams, TypeGrid, level_rates
from sbi_churn.predictors.design import ReleasedDesign
from sbi_churn.virtual_humans import BUNDLED_DIR

GRIDS = [
    TypeGrid(8, 40, exact_attempts=41),
    TypeGrid(6, 399),
    DEFAULT_GRID,
    TypeGrid(8, 399, exact_attempts=24),
    TypeGrid(12, 399),
]
FINE = TypeGrid(32, 399, exact_attempts=400)


def rate_errors(grid: TypeGrid, d: np.ndarray, persistence: float) -> tuple[float, float]:
    params = PopulationParams(1.17, 0.1, persistence, 0.72, 0.008, 600.0)
    fine = level_rates(jnp.asarray(d), params, FINE)
    rates = level_rates(jnp.asarray(d), params, grid)
    pass_err = float(jnp.max(jnp.abs(rates["pass_rate"] - fine["pass_rate"])))
    churn_err = float(jnp.max(jnp.abs(rates["churn_rate"] / fine["churn_rate"] - 1)))
    return pass_err, churn_err


def bundled_model_kwargs() -> dict:
    features = pd.read_csv(BUNDLED_DIR / "features" / "features_mcts-drl-myopic_F3P.csv")
    human = pd.read_csv(BUNDLED_DIR / "human.csv")
    human = human[human["level"] <= 134]
    raw = features.set_index("level")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the constant best-run feature, left out as in forecast
        design = ReleasedDesign().fit(raw, raw.index[:134])
    return {
        "features": design.transform(raw.to_numpy(dtype=float)),
        "observed_levels": human["level"].to_numpy() - 1,
        "pass_rate": human["pass_rate"].to_numpy(),
        "churn_rate": human["churn_rate"].to_numpy(),
        "players": human["players"].to_numpy(dtype=float),
    }


def gradient_ms(kwargs: dict, grid: TypeGrid, repeats: int = 50, model=population_model) -> float:
    """Milliseconds of one jitted log-density gradient of ``model`` at its initial point."""
    info = initialize_model(jax.random.PRNGKey(0), model, model_kwargs={**kwargs, "grid": grid})
    grad = jax.jit(jax.value_and_grad(info.potential_fn))
    point = info.param_info.z
    jax.block_until_ready(grad(point))
    start = time.perf_counter()
    for _ in range(repeats):
        jax.block_until_ready(grad(point))
    return (time.perf_counter() - start) / repeats * 1e3


def main() -> None:
    d = np.random.default_rng(0).normal(-0.2, 1.2, 168)
    kwargs = bundled_model_kwargs()
    gradient_ms(kwargs, DEFAULT_GRID)  # warm up before timing anything
    cost = {grid: gradient_ms(kwargs, grid) for grid in GRIDS}
    base = cost[DEFAULT_GRID]
    print(f"default grid {DEFAULT_GRID.describe()}: {base:.1f} ms a gradient")
    print("grid                persistence  pass max err  churn max rel err  gradient / default")
    for grid in GRIDS:
        exact = "exact" if grid.exact_attempts > grid.max_failures else "blocked"
        if exact == "blocked" and grid.exact_attempts != DEFAULT_GRID.exact_attempts:
            exact = f"blocked {grid.exact_attempts}"
        name = f"{grid.n_skill} x {grid.n_attempts} {exact}"
        for persistence in (5.0, 15.0, 44.0, 150.0):
            pass_err, churn_err = rate_errors(grid, d, persistence)
            print(
                f"{name:<18}  {persistence:>11.0f}  "
                f"{pass_err:>12.4f}  {churn_err:>17.3f}  {cost[grid] / base:>18.2f}"
            )


if __name__ == "__main__":
    main()
