"""Benchmark: how the parameterisation and the mass matrix shape NUTS on the population model.

Fits one Human table simulated from the model (``simulate_dataset(L, seed=2026)``, players
given) with one chain per variant and prints, per variant, leapfrog steps per draw, divergences,
the adapted step size and the bulk ESS of every scalar global parameter:

* ``scaled-block``: the package's model (observed levels as data-scaled residuals, site
  ``difficulty_scaled``) with the mass matrix dense over the globals only (the default);
* ``centred-block``: the previous parameterisation, each observed level's marginal difficulty
  ``delta_l ~ Normal(a + x_l . beta, sd_d)`` sampled directly, same mass structure;
* ``scaled-dense``: the package's model with one dense mass matrix over every parameter.

Timings are wall and CPU seconds on a shared machine; steps per draw and ESS are the figures to
compare. Output also goes to ``benchmarks/results/bench_bayes_geometry.txt``.

    python benchmarks/studies/bench_bayes_geometry.py   # 168 levels, 500 + 500 (minutes each)
    python benchmarks/studies/bench_bayes_geometry.py --quick  # 20 levels, 40 + 40: does it run
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=1")

import jax
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.diagnostics import effective_sample_size
from numpyro.infer import MCMC, NUTS, init_to_median

from sbi_churn.population import bayes_model
from sbi_churn.population.bayes_model import GLOBAL_SITES, population_model, simulate_dataset

RESULT = Path(__file__).parents[1] / "results" / "bench_bayes_geometry.txt"


def centred_model(features, observed_levels=None, pass_rate=None, churn_rate=None, players=None):
    """The package's model with every level's marginal difficulty sampled centred."""
    import jax.numpy as jnp

    from sbi_churn.population.typegrid import level_rates

    features = jnp.asarray(features)
    n_levels, n_features = features.shape
    a = numpyro.sample("difficulty_intercept", dist.Normal(0.0, 2.0))
    coef = numpyro.sample("difficulty_coef", dist.Normal(0.0, 1.0).expand([n_features]).to_event(1))
    sd_d = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    with numpyro.plate("level", n_levels):
        delta = numpyro.sample("difficulty_level", dist.Normal(a + features @ coef, sd_d))
    skill_sd = numpyro.sample("skill_sd", dist.LogNormal(0.0, 0.5))
    scale = bayes_model.skill_scale(skill_sd)
    population = bayes_model.sample_population(skill_sd)
    rates = level_rates(scale * delta, population)
    kappa_p = numpyro.sample("pass_precision", dist.LogNormal(np.log(100.0), 1.5))
    kappa_c = numpyro.sample("churn_precision", dist.LogNormal(np.log(300.0), 1.5))
    n = jnp.asarray(players)
    pass_dist, churn_dist = bayes_model.observation_distributions(
        rates["pass_rate"], rates["churn_rate"], kappa_p, kappa_c, n
    )
    with numpyro.plate("observed_level", n_levels):
        numpyro.sample("pass_rate_obs", pass_dist, obs=pass_rate)
        numpyro.sample(
            "churn_rate_obs", churn_dist, obs=bayes_model.churn_observation(churn_rate, n)
        )


VARIANTS = {
    "scaled-block": (population_model, [tuple(GLOBAL_SITES)]),
    "centred-block": (centred_model, [tuple(GLOBAL_SITES)]),
    "scaled-dense": (population_model, True),
}


def run(name: str, data: dict, warmup: int, draws: int, seed: int) -> str:
    model, dense = VARIANTS[name]
    kernel = NUTS(
        model,
        dense_mass=dense,
        target_accept_prob=0.85,
        max_tree_depth=8,
        init_strategy=init_to_median(num_samples=15),
    )
    mcmc = MCMC(kernel, num_warmup=warmup, num_samples=draws, num_chains=1, progress_bar=False)
    wall, cpu = time.perf_counter(), time.process_time()
    mcmc.run(
        jax.random.PRNGKey(seed),
        extra_fields=("diverging", "num_steps", "adapt_state.step_size"),
        **data,
    )
    samples = jax.device_get(mcmc.get_samples())  # waits for the sampler
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    extra = jax.device_get(mcmc.get_extra_fields())
    ess = {}
    for site in GLOBAL_SITES:
        values = np.asarray(samples[site]).reshape(draws, -1)
        ess[site] = float(np.min(effective_sample_size(values[None])))
    worst = min(ess, key=ess.get)
    return (
        f"{name:14s} {wall:6.0f} s wall {cpu:6.0f} s CPU  steps/draw "
        f"{np.mean(extra['num_steps']):5.1f}  divergences {int(np.sum(extra['diverging']))}  "
        f"step size {float(extra['adapt_state.step_size'][-1]):.3f}  min bulk ESS "
        f"{ess[worst]:.0f} ({worst})\n    " + ", ".join(f"{k} {v:.0f}" for k, v in ess.items())
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--warmup", type=int, default=500)
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--variants", default=",".join(VARIANTS))
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--quick", action="store_true", help="20 levels, 40 + 40 draws")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    if args.quick:
        args.levels, args.warmup, args.draws = 20, 40, 40
    features, human, _ = simulate_dataset(args.levels, seed=2026)
    x = features.drop(columns="level").to_numpy()
    data = {
        "features": (x - x.mean(0)) / x.std(0),
        "observed_levels": np.arange(args.levels),
        "pass_rate": human["pass_rate"].to_numpy(),
        "churn_rate": human["churn_rate"].to_numpy(),
        "players": human["players"].to_numpy(dtype=float),
    }
    lines = [
        f"bench_bayes_geometry, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
        f"jax {jax.__version__}; {args.levels} simulated levels, 1 chain x "
        f"({args.warmup} + {args.draws}); load average {os.getloadavg()[0]:.1f}"
    ]
    print(lines[0], flush=True)
    for name in args.variants.split(","):
        lines.append(run(name.strip(), data, args.warmup, args.draws, args.seed))
        print(lines[-1], flush=True)
    if not args.quick:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("a") as handle:
            handle.write("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
