"""Study: the population model with observed difficulties solved from their pass rates, against
the package's model, on the bundled forecast's data (134 levels with telemetry, F3P features).

The candidate (``solved_difficulties/``) samples the globals alone: each observed level's
difficulty is the root of its pass rate given the survivors of the levels before, found by a
scan over levels with Newton steps (implicit gradients), and the pass observation's density is
a change of variables, so there is no pass-rate precision competing with the residual spread.
It prints, in one process:

* the root's accuracy over prior draws of the population (largest pass-rate gap);
* the cost of one log-density gradient of each model (ms) and their ratio;
* with ``--fit``, a NUTS fit of each model (``--chains`` x (``--warmup`` + ``--draws``)):
  wall time, worst R-hat and smallest bulk ESS over the globals, divergences, mean leapfrog
  steps per draw.

    python benchmarks/studies/bench_solved_difficulties.py          # accuracy and gradients
    python benchmarks/studies/bench_solved_difficulties.py --fit    # and both fits (minutes)

Results: ``benchmarks/results/solved_difficulties.txt``.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench_grid

import jax
import jax.numpy as jnp
import numpy as np
from bench_grid import bundled_model_kwargs, gradient_ms
from numpyro.diagnostics import summary
from numpyro.infer import MCMC, NUTS, init_to_median
from solved_difficulties.cascade import solve_cascade
from solved_difficulties.model import solved_population_model

from sbi_churn.population.bayes_model import (
    GLOBAL_SITES,
    population_model,
    skill_scale,
)
from sbi_churn.population.typegrid import DEFAULT_GRID, PopulationParams, level_rates

SOLVED_GLOBALS = [s for s in GLOBAL_SITES if s != "pass_precision"]


def root_accuracy(n_draws: int = 40, seed: int = 0) -> np.ndarray:
    """|solved - forward| pass-rate gaps (largest over levels) for prior draws of the
    population whose pass rates are all inside (1e-3, 1 - 1e-3), sorted."""
    rng = np.random.default_rng(seed)
    gaps = []
    while len(gaps) < n_draws:
        skill = float(np.exp(rng.normal(0, 0.5)))
        c = float(skill_scale(skill))
        params = PopulationParams(
            skill,
            c * float(np.exp(rng.normal(np.log(0.1), 1))),
            float(np.exp(rng.normal(np.log(20), 1))),
            float(np.exp(rng.normal(np.log(0.8), 0.5))),
            0.02,
            30.0,
        )
        d = c * rng.normal(rng.normal(0, 2), abs(rng.normal(0, 1.0)) + 0.1, 120)
        forward = level_rates(jnp.asarray(d, jnp.float32), params)
        p = np.asarray(forward["pass_rate"])
        if not np.all((p > 1e-3) & (p < 1 - 1e-3)):
            continue
        back = solve_cascade(forward["pass_rate"], np.ones(120, bool), np.zeros(120), params)
        gaps.append(float(np.abs(np.asarray(back["pass_rate"]) - p).max()))
    return np.sort(gaps)


def run_nuts(model, kwargs: dict, sites: list[str], args, target_accept: float = 0.8):
    """NUTS on ``model`` (``args.chains`` x (``args.warmup`` + ``args.draws``), dense mass over
    ``sites``, seed 0): ``(draws, extra fields, wall seconds)``, draws grouped by chain."""
    kernel = NUTS(
        model,
        dense_mass=[tuple(sites)],
        max_tree_depth=8,
        target_accept_prob=target_accept,
        init_strategy=init_to_median(),
    )
    mcmc = MCMC(
        kernel,
        num_warmup=args.warmup,
        num_samples=args.draws,
        num_chains=args.chains,
        chain_method="parallel",
        progress_bar=False,
    )
    start = time.perf_counter()
    mcmc.run(jax.random.PRNGKey(0), extra_fields=("diverging", "num_steps"), **kwargs)
    draws = jax.device_get(mcmc.get_samples(group_by_chain=True))  # waits for the chains
    extra = jax.device_get(mcmc.get_extra_fields(group_by_chain=True))
    return draws, extra, time.perf_counter() - start


def fit(model, kwargs: dict, sites: list[str], args) -> str:
    draws, extra, wall = run_nuts(model, kwargs, sites, args)
    stats = summary({k: np.asarray(draws[k]) for k in sites})
    rhat = max(float(np.max(stats[k]["r_hat"])) for k in sites)
    ess = {k: float(np.min(stats[k]["n_eff"])) for k in sites}
    worst = min(ess, key=ess.get)
    return (
        f"wall {wall:.0f} s, max R-hat {rhat:.3f}, min bulk ESS {ess[worst]:.0f} ({worst}), "
        f"{int(np.sum(extra['diverging']))} divergences, "
        f"{float(np.mean(extra['num_steps'])):.1f} leapfrog steps a draw"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--fit", action="store_true", help="also fit both models with NUTS")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=250)
    parser.add_argument("--draws", type=int, default=250)
    args = parser.parse_args()
    kwargs = bundled_model_kwargs()
    gaps = root_accuracy()
    print(
        f"root accuracy over {gaps.size} prior draws, largest pass-rate gap of each: median "
        f"{np.median(gaps):.1e}, 90th percentile {gaps[int(0.9 * gaps.size)]:.1e}, "
        f"largest {gaps[-1]:.1e}"
    )
    solved = gradient_ms(kwargs, DEFAULT_GRID, model=solved_population_model)
    package = gradient_ms(kwargs, DEFAULT_GRID)
    print(
        f"gradient: solved {solved:.1f} ms, package {package:.1f} ms, ratio {solved / package:.1f}"
    )
    if args.fit:
        print("package model:", fit(population_model, kwargs, list(GLOBAL_SITES), args))
        print("solved model: ", fit(solved_population_model, kwargs, SOLVED_GLOBALS, args))


if __name__ == "__main__":
    main()
