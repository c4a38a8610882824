"""Benchmark: the Bayesian population fit against a naive per-level ``lax.scan`` version.

Both fit the same Human table simulated from the model (168 levels, 3 features, players),
the same priors and the same type grid. They differ in what the speed targets are about:

* ours: survivor shares by a cumulative sum of logs over all levels at once, non-centred
  difficulty in marginal units, dense mass matrix, chains in parallel on host devices,
  4 chains x (1000 warm-up + 1000 draws);
* naive: a ``lax.scan`` over levels carrying the type shares, centred difficulty
  ``d_l ~ Normal(a + x_l . beta, sd_d)`` in per-player units, diagonal mass, NumPyro's default
  initialisation, run at a reduced budget (``--naive-warmup/--naive-samples``, 2 chains) and
  compared per effective sample: seconds per bulk-ESS of the worst global parameter.

Also times the player-by-player simulation (95 266 players x 168 levels). Prints figures;
timings are wall-clock on a machine shared with other jobs, so CPU seconds are printed too.

    python benchmarks/bench_bayes_fit.py            # full run (a few minutes)
    python benchmarks/bench_bayes_fit.py --quick    # small budgets, to check it runs
"""

from __future__ import annotations

import argparse
import os
import resource
import time

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.diagnostics import summary
from numpyro.infer import MCMC, NUTS

from sbi_churn.population.bayes_model import (
    GLOBAL_SITES,
    POPULATION_SITES,
    TRUE_PARAMS,
    population_model,
    population_params,
    simulate_dataset,
)
from sbi_churn.population.player_sim import simulate_players
from sbi_churn.population.typegrid import (
    DEFAULT_GRID,
    boredom_params,
    persistence_pmf,
)
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor


def naive_model(features, pass_rate, churn_rate, players, grid=DEFAULT_GRID):
    """The same model written the plain way: centred difficulty, a scan over levels."""
    n_levels, n_features = features.shape
    a = numpyro.sample("difficulty_intercept", dist.Normal(0.0, 2.0))
    coef = numpyro.sample("difficulty_coef", dist.Normal(0.0, 1.0).expand([n_features]).to_event(1))
    sd_d = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    skill_sd = numpyro.sample("skill_sd", dist.LogNormal(0.0, 0.5))
    scale = jnp.sqrt(1.0 + jnp.pi * skill_sd**2 / 8.0)
    with numpyro.plate("level", n_levels):
        d = numpyro.sample("difficulty", dist.Normal(scale * (a + features @ coef), scale * sd_d))
    g = scale * numpyro.sample("learning_rate", dist.LogNormal(np.log(0.1), 1.0))
    med = numpyro.sample("persistence_median", dist.LogNormal(np.log(5.0), 1.0))
    psd = numpyro.sample("persistence_sd", dist.LogNormal(np.log(0.8), 0.5))
    bm = numpyro.sample("boredom_mean", dist.Beta(1.0, 30.0))
    bc = numpyro.sample("boredom_concentration", dist.LogNormal(np.log(20.0), 1.5))
    z, w = grid.skill_nodes()
    skill = skill_sd * jnp.asarray(z)
    k = jnp.arange(grid.n_attempts, dtype=jnp.float32)
    w0 = jnp.asarray(w)[:, None] * persistence_pmf(med, psd, grid.max_failures)[None, :]
    alpha, beta = boredom_params(bm, bc)

    def step(shares, inputs):
        d_l, l = inputs
        p = jax.nn.sigmoid(skill[:, None] + g * k[None, :] - d_l)
        q = jnp.cumprod(1.0 - p, axis=-1)
        first = p * jnp.concatenate([jnp.ones_like(q[:, :1]), q[:, :-1]], axis=-1)
        inv = jnp.cumsum(first / (k + 1.0), axis=-1)
        w_l = shares / shares.sum()
        fail = jnp.sum(w_l * q)
        churn = fail + (1.0 - fail) * alpha / (alpha + beta + l)
        return w_l * (1.0 - q), (jnp.sum(w_l * inv), churn)

    _, (mu_p, mu_c) = jax.lax.scan(step, w0, (d, jnp.arange(n_levels, dtype=jnp.float32)))
    mu_p, mu_c = jnp.clip(mu_p, 1e-6, 1 - 1e-6), jnp.clip(mu_c, 1e-6, 1 - 1e-6)
    kp = numpyro.sample("pass_precision", dist.LogNormal(np.log(100.0), 1.5))
    kc = numpyro.sample("churn_precision", dist.LogNormal(np.log(300.0), 1.5))
    phi = 1.0 / (1.0 / players + (players - 1.0) / (players * (kp + 1.0))) - 1.0
    with numpyro.plate("observed_level", n_levels):
        numpyro.sample("pass_rate_obs", dist.Beta(mu_p * phi, (1 - mu_p) * phi), obs=pass_rate)
        numpyro.sample(
            "churn_rate_obs",
            dist.BetaBinomial(mu_c * kc, (1 - mu_c) * kc, total_count=players),
            obs=jnp.round(churn_rate * players),
        )


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _worst(stats: dict) -> tuple[float, float]:
    rhat = max(float(np.max(stats[k]["r_hat"])) for k in GLOBAL_SITES)
    ess = min(float(np.min(stats[k]["n_eff"])) for k in GLOBAL_SITES)
    return rhat, ess


def gradient_seconds(model, args, kwargs, repeats: int = 50) -> float:
    """CPU seconds per log-density gradient of ``model`` at its prior-median point."""
    from numpyro.infer import init_to_median
    from numpyro.infer.util import initialize_model

    info = initialize_model(
        jax.random.PRNGKey(0),
        model,
        model_args=args,
        model_kwargs=kwargs,
        init_strategy=init_to_median(),
    )
    grad = jax.jit(jax.value_and_grad(info.potential_fn))
    z = info.param_info.z
    jax.block_until_ready(grad(z))
    cpu = _cpu()
    for _ in range(repeats):
        jax.block_until_ready(grad(z))
    return (_cpu() - cpu) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--naive-warmup", type=int, default=150)
    parser.add_argument("--naive-samples", type=int, default=150)
    parser.add_argument("--skip-naive", action="store_true")
    parser.add_argument(
        "--gradient-only",
        action="store_true",
        help="time one log-density gradient of each model, no sampling",
    )
    args = parser.parse_args()
    warmup, samples = (200, 200) if args.quick else (1000, 1000)
    if args.quick:
        args.naive_warmup = args.naive_samples = 50

    print(f"machine: {os.cpu_count()} cores, shared with other jobs; jax {jax.__version__}")
    features, human, truth = simulate_dataset(args.levels, 3, seed=2026)
    print(
        f"data: {args.levels} levels, pass rate {human.pass_rate.min():.2f}-"
        f"{human.pass_rate.max():.2f}, churn {human.churn_rate.min():.4f}-"
        f"{human.churn_rate.max():.4f}, players {human.players.iloc[0]}..{human.players.iloc[-1]}"
    )

    # The player-by-player simulation at the benchmark's size.
    p = population_params({k: TRUE_PARAMS[k] for k in POPULATION_SITES})
    start = time.perf_counter()
    sim = simulate_players(truth["difficulty"], p, 95_266, seed=1)
    print(
        f"player simulation 95266 x {args.levels}: {time.perf_counter() - start:.2f} s wall "
        f"({sim.tried[-1]} players reach the last level)"
    )

    x = features.drop(columns="level").to_numpy()
    x = (x - x.mean(0)) / x.std(0)
    pass_rate, churn_rate = human.pass_rate.to_numpy(), human.churn_rate.to_numpy()
    n = human.players.to_numpy(dtype=float)
    ours_grad = gradient_seconds(population_model, (x, None, pass_rate, churn_rate, n), {})
    naive_grad = gradient_seconds(naive_model, (jnp.asarray(x), pass_rate, churn_rate, n), {})
    print(
        f"log-density gradient, default grid {DEFAULT_GRID}: ours {ours_grad * 1e3:.2f} ms "
        f"CPU, naive scan {naive_grad * 1e3:.2f} ms CPU ({naive_grad / ours_grad:.1f}x)"
    )
    if args.gradient_only:
        return

    model = BayesianPopulationPredictor(num_chains=4, num_warmup=warmup, num_samples=samples)
    start, cpu = time.perf_counter(), _cpu()
    model.fit(features, human)
    ours_wall, ours_cpu = time.perf_counter() - start, _cpu() - cpu
    diag = model.diagnostics()
    print(
        f"ours: 4 chains x ({warmup} + {samples}), chain_method={model.chain_method_}: "
        f"{ours_wall:.1f} s wall, {ours_cpu:.1f} s CPU; divergences {diag['divergences']}, "
        f"max R-hat {diag['max_rhat']:.3f}, min bulk ESS {diag['min_bulk_ess']:.0f}, "
        f"mean leapfrog steps {diag['mean_steps']:.1f}"
    )
    ours_per_ess = ours_wall / diag["min_bulk_ess"]

    if args.skip_naive:
        return
    kernel = NUTS(naive_model, max_tree_depth=10)
    mcmc = MCMC(
        kernel,
        num_warmup=args.naive_warmup,
        num_samples=args.naive_samples,
        num_chains=2,
        chain_method="parallel",
        progress_bar=False,
    )
    start = time.perf_counter()
    mcmc.run(
        jax.random.PRNGKey(0),
        jnp.asarray(x),
        human.pass_rate.to_numpy(),
        human.churn_rate.to_numpy(),
        human.players.to_numpy(dtype=float),
        extra_fields=("num_steps", "diverging"),
    )
    naive_wall = time.perf_counter() - start
    extra = mcmc.get_extra_fields()
    rhat, ess = _worst(summary(mcmc.get_samples(group_by_chain=True)))
    print(
        f"naive scan + centred: 2 chains x ({args.naive_warmup} + {args.naive_samples}): "
        f"{naive_wall:.1f} s wall; divergences {int(extra['diverging'].sum())}, "
        f"max R-hat {rhat:.3f}, min bulk ESS {ess:.0f}, "
        f"mean leapfrog steps {float(extra['num_steps'].mean()):.1f}"
    )
    naive_per_ess = naive_wall / max(ess, 1.0)
    print(
        f"seconds per effective sample (worst global): ours {ours_per_ess:.3f}, "
        f"naive {naive_per_ess:.3f}; speed-up {naive_per_ess / ours_per_ess:.0f}x "
        "(naive ESS from a short run is optimistic, so this understates the gap)"
    )


if __name__ == "__main__":
    main()
