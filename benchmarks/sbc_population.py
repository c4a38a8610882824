"""Simulation-based calibration of the Bayesian population model (Talts et al. 2018).

For each replication: draw every parameter from the prior, simulate a Human table of
``--levels`` levels (``--players`` players per level, standard-normal features) from
:func:`~sbi_churn.population.bayes_model.population_model`, fit it with NUTS, thin the draws to
``--ranks - 1`` and record the rank of each true global parameter among them. If the
inference is calibrated, every rank is uniform on ``0..ranks-1``.

Uniformity test: Pearson's chi-square on the ranks in ``--bins`` equal bins, one per scalar
global parameter, judged at family-wise level 1 % with Bonferroni (each p-value against
``0.01 / n_parameters``). Results go to ``benchmarks/results/sbc_population.json`` and a
Markdown table beside it.

    python benchmarks/sbc_population.py --replications 100      # the committed run
    python benchmarks/sbc_population.py --replications 4 --quick # check that it runs
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np
from numpyro.infer import MCMC, NUTS, Predictive, init_to_median
from scipy import stats

from sbi_churn.population.bayes_model import GLOBAL_SITES, population_model
from sbi_churn.population.typegrid import TypeGrid

RESULTS = Path(__file__).parent / "results"


def scalar_names(n_features: int) -> list[str]:
    names = []
    for site in GLOBAL_SITES:
        names += (
            [f"{site}[{i}]" for i in range(n_features)] if site == "difficulty_coef" else [site]
        )
    return names


def flatten(values: dict, n_features: int) -> np.ndarray:
    """Global parameters as columns in :func:`scalar_names` order; rows are draws."""
    cols = []
    for site in GLOBAL_SITES:
        v = np.asarray(values[site], dtype=float)
        cols.append(v.reshape(v.shape[0], -1) if site == "difficulty_coef" else v.reshape(-1, 1))
    return np.concatenate(cols, axis=1)


def one_replication(seed: int, args, grid: TypeGrid) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(args.levels, args.features))
    players = np.full(args.levels, float(args.players))
    prior = Predictive(population_model, num_samples=1)
    draw = prior(jax.random.PRNGKey(seed), x, None, None, None, players, grid=grid)
    true = flatten({k: np.asarray(v) for k, v in draw.items()}, args.features)[0]
    # Float32 Beta draws can land on exactly 0 or 1, where the Beta density is not defined.
    pass_rate = np.clip(np.asarray(draw["pass_rate_obs"][0], dtype=float), 1e-6, 1 - 1e-6)
    churn_rate = np.asarray(draw["churn_rate_obs"][0], dtype=float) / players
    kernel = NUTS(
        population_model,
        dense_mass=True,
        target_accept_prob=0.9,
        max_tree_depth=8,
        init_strategy=init_to_median(num_samples=15),
    )
    mcmc = MCMC(
        kernel, num_warmup=args.warmup, num_samples=args.samples, num_chains=1, progress_bar=False
    )
    mcmc.run(jax.random.PRNGKey(seed + 1), x, None, pass_rate, churn_rate, players, grid=grid)
    post = flatten({k: np.asarray(v) for k, v in mcmc.get_samples().items()}, args.features)
    keep = np.linspace(0, len(post) - 1, args.ranks - 1).round().astype(int)
    return (post[keep] < true[None, :]).sum(axis=0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--levels", type=int, default=30)
    parser.add_argument("--features", type=int, default=2)
    parser.add_argument("--players", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--ranks", type=int, default=100)
    parser.add_argument("--bins", type=int, default=10)
    parser.add_argument("--n-skill", type=int, default=8)
    parser.add_argument("--max-failures", type=int, default=20)
    parser.add_argument("--quick", action="store_true", help="tiny budgets; results not saved")
    args = parser.parse_args()
    if args.quick:
        args.warmup = args.samples = 50
    grid = TypeGrid(args.n_skill, args.max_failures)
    names = scalar_names(args.features)
    ranks, start = [], time.perf_counter()
    for rep in range(args.replications):
        ranks.append(one_replication(1000 + rep, args, grid))
        print(
            f"replication {rep + 1}/{args.replications}: "
            f"{time.perf_counter() - start:.0f} s elapsed",
            flush=True,
        )
    ranks = np.array(ranks)
    edges = np.linspace(0, args.ranks, args.bins + 1)
    rows = []
    for j, name in enumerate(names):
        counts, _ = np.histogram(ranks[:, j], bins=edges)
        rows.append(
            {
                "parameter": name,
                "counts": counts.tolist(),
                "p_value": float(stats.chisquare(counts).pvalue),
            }
        )
    threshold = 0.01 / len(names)
    uniform = all(r["p_value"] > threshold for r in rows)
    result = {
        "config": vars(args),
        "test": f"Pearson chi-square on {args.bins} rank bins per parameter, Bonferroni 1 %",
        "threshold_per_parameter": threshold,
        "all_uniform": uniform,
        "parameters": rows,
        "seconds": time.perf_counter() - start,
    }
    for row in rows:
        print(f"{row['parameter']:28s} p = {row['p_value']:.3f}  {row['counts']}")
    print(f"all ranks uniform at family-wise 1 %: {uniform}")
    if not args.quick:
        RESULTS.mkdir(exist_ok=True)
        (RESULTS / "sbc_population.json").write_text(json.dumps(result, indent=2) + "\n")
        lines = ["| parameter | chi-square p | rank-bin counts |", "| --- | --- | --- |"]
        lines += [f"| {r['parameter']} | {r['p_value']:.3f} | {r['counts']} |" for r in rows]
        (RESULTS / "sbc_population.md").write_text(
            f"# SBC of the population model\n\n{result['test']}; "
            f"{args.replications} replications of {args.levels} levels; "
            f"all uniform: {uniform}.\n\n" + "\n".join(lines) + "\n"
        )


if __name__ == "__main__":
    main()
