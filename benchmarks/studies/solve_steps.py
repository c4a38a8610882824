"""Study: how many Newton and chord steps the difficulty solve needs, and what each costs.

On the bundled forecast's data (levels 1-134 with telemetry, F3P features) it finds the posterior
mode and draws ``--points`` points from its Laplace spread (the chains' starts,
:func:`sbi_churn.predictors.nuts_start.mode_start`), solves every observed level's difficulty
with each step schedule, and prints the largest gap between the mean-field pass rate of the
solved difficulties and the observed one (over levels, then the largest and the median over
points) and the milliseconds of one solve, all in one process.

    python benchmarks/studies/solve_steps.py      # results: benchmarks/results/solve_steps.txt
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

SCHEDULES = ((2, 2), (2, 1), (2, 0), (1, 2), (1, 1), (3, 0))
"""(full Newton steps, chord steps) compared."""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=16)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import jax
    import jax.numpy as jnp
    import numpy as np
    from bench_grid import bundled_model_kwargs
    from numpyro.infer.util import initialize_model

    from sbi_churn.population import difficulty_solve
    from sbi_churn.population.bayes_model import (
        POPULATION_SITES,
        population_model,
        population_params,
    )
    from sbi_churn.population.typegrid import DEFAULT_GRID, level_rates
    from sbi_churn.predictors.nuts import mass_structure
    from sbi_churn.predictors.nuts_start import mode_start

    kwargs = {**bundled_model_kwargs(), "grid": DEFAULT_GRID}
    start = mode_start(population_model, kwargs, seed=0, dense_blocks=mass_structure("globals"))
    points = start.starts(args.points, 0)
    info = initialize_model(jax.random.PRNGKey(0), population_model, model_kwargs=kwargs)
    at, observed_pass = kwargs["observed_levels"], kwargs["pass_rate"]
    through = int(at.max()) + 1
    observed = np.zeros(through, dtype=bool)
    observed[at] = True
    target = np.full(through, 0.5)
    target[at] = observed_pass
    target_logit = jnp.log(target) - jnp.log1p(-target)
    problems = []
    for i in range(args.points):
        values = info.postprocess_fn({k: v[i] for k, v in points.items()})
        params = population_params({k: values[k] for k in POPULATION_SITES})
        problems.append((params, jnp.asarray(values["difficulty"][:through])))
    print(f"grid {DEFAULT_GRID.describe()}, {len(at)} observed levels, {args.points} points")
    print("newton  chord  largest gap  median gap  solve ms")
    default = (difficulty_solve.NEWTON_STEPS, difficulty_solve.CHORD_STEPS)
    try:
        for newton, chord in SCHEDULES:
            difficulty_solve.NEWTON_STEPS, difficulty_solve.CHORD_STEPS = newton, chord
            solve = jax.jit(
                lambda p, g: difficulty_solve._solve(
                    p, target_logit, g, jnp.asarray(observed), DEFAULT_GRID
                )[0]
            )
            gaps = []
            for params, given in problems:
                rates = level_rates(solve(params, given), params, DEFAULT_GRID)
                gaps.append(np.max(np.abs(np.asarray(rates["pass_rate"])[at] - observed_pass)))
            params, given = problems[0]
            jax.block_until_ready(solve(params, given))
            begin = time.perf_counter()
            for _ in range(30):
                jax.block_until_ready(solve(params, given))
            ms = (time.perf_counter() - begin) / 30 * 1e3
            mark = "  (default)" if (newton, chord) == default else ""
            print(
                f"{newton:>6}  {chord:>5}  {max(gaps):>11.2e}  {np.median(gaps):>10.2e}  "
                f"{ms:>8.2f}{mark}"
            )
    finally:
        difficulty_solve.NEWTON_STEPS, difficulty_solve.CHORD_STEPS = default
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
