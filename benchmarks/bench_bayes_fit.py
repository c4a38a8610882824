"""Benchmark: the Bayesian population fit against a naive per-level ``lax.scan`` version.

Both fit the same Human table simulated from the model (168 levels, 3 features, players, every
level observed), the same priors and the same type grid (the default: 8 skills x 400 attempts
in 42 entries). They differ in what the speed targets are about:

* ours: survivor shares by sums over earlier levels as one matrix product (no scan), each
  observed level's difficulty solved from its pass rate and its residual integrated out (so
  NUTS moves in the global parameters alone), difficulty in marginal units, dense mass matrix,
  chains in parallel on host devices, 4 chains x (1000 warm-up + 1000 draws) by default;
* naive: the same generative story written as a first model would: a ``lax.scan`` over levels
  carrying the type shares, every level's difficulty sampled, centred, in per-player units
  (``d_l ~ Normal(c (a + x_l . beta), c sd_d)``), the observed pass rate
  ``Normal(pass_l, sigma_l)`` with its sampling sd (of which ours is the residual-integrated
  form, to first order in ``sigma_l``), diagonal mass, NumPyro's default initialisation, run at
  a reduced budget (``--naive-warmup/--naive-samples``, 2 chains) and compared per effective
  sample: CPU seconds per bulk-ESS of the worst global parameter, measured in the same process.

Also times one log-density gradient of each, and the player-by-player simulation (95 266
players x 168 levels). Diagnostics are ArviZ's rank-normalised split R-hat and bulk / tail ESS
(Vehtari et al. 2021) over every scalar global parameter. Timings are wall-clock on a machine
shared with other jobs, so CPU seconds and the load average are printed beside each; the
output also goes to ``benchmarks/results/bench_bayes_fit.txt`` (``--out``).

    python benchmarks/bench_bayes_fit.py            # full run (tens of minutes when loaded)
    python benchmarks/bench_bayes_fit.py --quick    # small budgets, to check it runs
    python benchmarks/bench_bayes_fit.py --skip-naive --target-accept 0.95 \
        --data-seed 7                               # the fit of choice, on other data
"""

from __future__ import annotations

import argparse
import os
import resource
import time
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")

import jax
import jax.numpy as jnp
import numpy as np
import numpyro
import numpyro.distributions as dist
from numpyro.infer import MCMC, NUTS

from sbi_churn.population.bayes_model import (
    GLOBAL_SITES,
    POPULATION_SITES,
    TRUE_PARAMS,
    churn_distribution,
    churn_observation,
    pass_sampling_sd,
    population_model,
    population_params,
    sample_population,
    simulate_dataset,
    skill_scale,
)
from sbi_churn.population.player_sim import simulate_players
from sbi_churn.population.typegrid import DEFAULT_GRID, boredom_params
from sbi_churn.predictors.bayesian import BayesianPopulationPredictor

RESULT = Path(__file__).parent / "results" / "bench_bayes_fit.txt"


def naive_model(features, pass_rate, churn_rate, players, grid=DEFAULT_GRID):
    """The same model written the plain way: every difficulty sampled, a scan over levels."""
    n_levels, n_features = features.shape
    a = numpyro.sample("difficulty_intercept", dist.Normal(0.0, 2.0))
    coef = numpyro.sample(
        "difficulty_coef",
        dist.Normal(0.0, 1.0 / np.sqrt(n_features)).expand([n_features]).to_event(1),
    )
    sd_d = numpyro.sample("difficulty_sd", dist.HalfNormal(1.0))
    population = sample_population()
    skill_sd = population.skill_sd
    scale = skill_scale(skill_sd)
    with numpyro.plate("level", n_levels):
        d = numpyro.sample("difficulty", dist.Normal(scale * (a + features @ coef), scale * sd_d))
    kc = numpyro.sample("churn_precision", dist.LogNormal(np.log(300.0), 1.5))
    z, w = grid.skill_nodes()
    skill = skill_sd * jnp.asarray(z)
    size, middle = (jnp.asarray(v, dtype=jnp.float32) for v in grid.block_sizes_and_middles())
    persistence = grid.persistence(population.persistence_median, population.persistence_sd)
    w0 = jnp.asarray(w)[:, None] * persistence[None, :]
    alpha, beta = boredom_params(population.boredom_mean, population.boredom_concentration)

    def step(shares, inputs):
        # Types (skill node, attempt-axis entry); an entry stands for a block of attempts at
        # its middle attempt's pass probability (sbi_churn/population/typegrid.py).
        d_l, l = inputs
        logit = skill[:, None] - d_l  # no learning within a level: one p per skill node
        q = jnp.exp(jnp.cumsum(-jax.nn.softplus(logit) * size, axis=-1))
        passed_at = jnp.concatenate([jnp.ones_like(q[:, :1]), q[:, :-1]], axis=-1) - q
        inv = jnp.cumsum(passed_at / middle, axis=-1)
        inv_sq = jnp.cumsum(passed_at / middle**2, axis=-1)
        w_l = shares / shares.sum()
        fail = jnp.sum(w_l * q)
        churn = fail + (1.0 - fail) * alpha / (alpha + beta + l)
        return w_l * (1.0 - q), (jnp.sum(w_l * inv), jnp.sum(w_l * inv_sq), churn)

    levels = jnp.arange(n_levels, dtype=jnp.float32)
    _, (mu_p, mu_sq, mu_c) = jax.lax.scan(step, w0, (d, levels))
    sigma = pass_sampling_sd(mu_p, mu_sq, players)
    with numpyro.plate("observed_level", n_levels):
        numpyro.sample("pass_rate_obs", dist.Normal(mu_p, sigma), obs=pass_rate)
        numpyro.sample(
            "churn_rate_obs",
            churn_distribution(mu_c, kc, players),
            obs=churn_observation(churn_rate, players),
        )


def _cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


class Report:
    """Prints each line and keeps it, to write the whole output to a file at the end."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def __call__(self, line: str) -> None:
        print(line, flush=True)
        self.lines.append(line)


def _load() -> str:
    return "load average " + " ".join(f"{v:.1f}" for v in os.getloadavg())


def _worst(draws: dict) -> dict:
    """Rank-normalised max R-hat, min bulk and tail ESS over the scalar global parameters of
    ``draws`` (by site, ``(chains, draws, ...)``)."""
    from sbi_churn.inference import arviz_compat as azc

    obj = azc.from_draws({k: np.asarray(draws[k]) for k in GLOBAL_SITES})
    table = azc.summary(obj, var_names=list(GLOBAL_SITES))
    return {
        "max_rhat": float(table["r_hat"].max()),
        "min_bulk_ess": float(table["ess_bulk"].min()),
        "min_tail_ess": float(table["ess_tail"].min()),
        "worst": str(table["ess_bulk"].idxmin()),
    }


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


def _sampler_line(stats: dict) -> str:
    steps = np.asarray(stats["num_steps"])
    return (
        f"divergences {int(np.sum(stats['diverging']))}, leapfrog steps per draw mean "
        f"{steps.mean():.1f} (max {steps.max()})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--data-seed", type=int, default=2026, help="seed of the simulated data")
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--naive-warmup", type=int, default=150)
    parser.add_argument("--naive-samples", type=int, default=150)
    parser.add_argument("--skip-naive", action="store_true")
    parser.add_argument(
        "--target-accept", type=float, default=0.85, help="NUTS target acceptance of ours"
    )
    parser.add_argument("--out", default=str(RESULT), help="file for the output ('' for none)")
    parser.add_argument(
        "--gradient-only",
        action="store_true",
        help="time one log-density gradient of each model, no sampling",
    )
    args = parser.parse_args()
    if args.quick:
        args.warmup = args.samples = 200
        args.naive_warmup = args.naive_samples = 50
        args.out = ""
    say = Report()

    say(f"bench_bayes_fit, {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    say(f"machine: {os.cpu_count()} cores, shared with other jobs; jax {jax.__version__}")
    features, human, truth = simulate_dataset(args.levels, 3, seed=args.data_seed)
    say(
        f"data: {args.levels} levels simulated from the model (seed {args.data_seed}), pass rate "
        f"{human.pass_rate.min():.2f}-{human.pass_rate.max():.2f}, churn "
        f"{human.churn_rate.min():.4f}-{human.churn_rate.max():.4f}, players "
        f"{human.players.iloc[0]}..{human.players.iloc[-1]}"
    )

    # The player-by-player simulation at the benchmark's size.
    p = population_params({k: TRUE_PARAMS[k] for k in POPULATION_SITES})
    start, cpu = time.perf_counter(), _cpu()
    sim = simulate_players(truth["difficulty"], p, 95_266, seed=1)
    say(
        f"player simulation 95266 x {args.levels}: {time.perf_counter() - start:.2f} s wall, "
        f"{_cpu() - cpu:.2f} s CPU, {_load()} ({sim.tried[-1]} players reach the last level)"
    )

    x = features.drop(columns="level").to_numpy()
    x = (x - x.mean(0)) / x.std(0)
    pass_rate, churn_rate = human.pass_rate.to_numpy(), human.churn_rate.to_numpy()
    n = human.players.to_numpy(dtype=float)
    ours_grad = gradient_seconds(population_model, (x, None, pass_rate, churn_rate, n), {})
    naive_grad = gradient_seconds(naive_model, (jnp.asarray(x), pass_rate, churn_rate, n), {})
    say(
        f"log-density gradient, default grid {DEFAULT_GRID.describe()}: ours "
        f"{ours_grad * 1e3:.2f} ms CPU, naive scan {naive_grad * 1e3:.2f} ms CPU "
        f"({naive_grad / ours_grad:.1f}x), {_load()}"
    )
    if args.gradient_only:
        return

    model = BayesianPopulationPredictor(
        num_chains=args.chains,
        num_warmup=args.warmup,
        num_samples=args.samples,
        target_accept=args.target_accept,
    )
    say(f"ours: start, target_accept {args.target_accept}, {_load()}")
    start, cpu = time.perf_counter(), _cpu()
    model.fit(features, human)
    ours_wall, ours_cpu = time.perf_counter() - start, _cpu() - cpu
    ours = _worst(model.draws_)
    say(
        f"ours: {args.chains} chains x ({args.warmup} + {args.samples}), "
        f"chain_method={model.chain_method_}: {ours_wall:.1f} s wall, {ours_cpu:.1f} s CPU, "
        f"{_load()}"
    )
    say(f"  {_sampler_line(model.sample_stats_)}")
    say(
        f"  globals: max R-hat {ours['max_rhat']:.3f}, min bulk ESS {ours['min_bulk_ess']:.0f} "
        f"({ours['worst']}), min tail ESS {ours['min_tail_ess']:.0f}"
    )
    ours_per_ess = ours_cpu / ours["min_bulk_ess"]

    if not args.skip_naive:
        kernel = NUTS(naive_model, max_tree_depth=10)
        mcmc = MCMC(
            kernel,
            num_warmup=args.naive_warmup,
            num_samples=args.naive_samples,
            num_chains=2,
            chain_method="parallel",
            progress_bar=False,
        )
        say(f"naive: start, {_load()}")
        start, cpu = time.perf_counter(), _cpu()
        mcmc.run(
            jax.random.PRNGKey(0),
            jnp.asarray(x),
            pass_rate,
            churn_rate,
            n,
            extra_fields=("num_steps", "diverging"),
        )
        naive_wall, naive_cpu = time.perf_counter() - start, _cpu() - cpu
        naive = _worst(mcmc.get_samples(group_by_chain=True))
        say(
            f"naive scan, sampled difficulties (reduced budget): 2 chains x ({args.naive_warmup} + "
            f"{args.naive_samples}): {naive_wall:.1f} s wall, {naive_cpu:.1f} s CPU, {_load()}"
        )
        say(f"  {_sampler_line(mcmc.get_extra_fields(group_by_chain=True))}")
        say(
            f"  globals: max R-hat {naive['max_rhat']:.3f}, min bulk ESS "
            f"{naive['min_bulk_ess']:.0f} ({naive['worst']}), min tail ESS "
            f"{naive['min_tail_ess']:.0f}"
        )
        naive_per_ess = naive_cpu / max(naive["min_bulk_ess"], 1.0)
        say(
            f"CPU seconds per effective sample of the worst global: ours {ours_per_ess:.3f}, "
            f"naive {naive_per_ess:.3f}; speed-up {naive_per_ess / ours_per_ess:.1f}x "
            "(the naive ESS of a short, unconverged run is optimistic, so this understates it)"
        )
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text("\n".join(say.lines) + "\n")


if __name__ == "__main__":
    main()
