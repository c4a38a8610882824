"""Simulation-based calibration of the Bayesian population model (Talts et al. 2018).

For each replication ``r``: draw every parameter from the prior (seed ``1000 + r``), simulate
a Human table of ``--levels`` levels (``--players`` players per level, standard-normal
features) from :func:`~sbi_churn.population.bayes_model.population_model`, fit it with one
NUTS chain, thin the kept draws evenly to ``--ranks - 1`` (near-independent: the script
records each fit's smallest bulk ESS beside the thinned count) and record the rank of each
true global parameter among them. If the inference is calibrated, every rank is uniform on
``0..ranks-1``.

Uniformity test: Pearson's chi-square on the ranks in ``--bins`` equal bins, one per scalar
global parameter (``bins - 1`` degrees of freedom), judged at family-wise level 1 % with
Bonferroni (each p-value against ``0.01 / n_parameters``).

Resumable: each replication appends one row (seed, ranks, fit diagnostics) to
``benchmarks/results/sbc_population_ranks.csv`` as soon as it finishes; a rerun with the same
settings skips the seeds already there (other settings are refused). The summary
(``sbc_population.txt``) and the rank histograms (``sbc_population.png``) are rewritten from
every row present after each run, so a partial run still leaves honest partial results.

    nice -n 10 python benchmarks/studies/sbc_population.py --replications 100
    python benchmarks/studies/sbc_population.py --replications 2 --quick   # check that it runs

The model is the current one: every level observed, so NUTS samples the global parameters only
(each observed level's difficulty is solved from its pass rate). The type grid is
``TypeGrid(--n-skill, --max-failures, --exact-attempts)``, small by default (6 skills x 13
attempts, exact) to keep a replication cheap; simulation and fit share it. ``--seeds`` runs the
listed seeds instead of ``1000..1000 + replications - 1`` (to look at chosen fits; use another
``--out``). The ranks of the model before this one (a learned pass precision and sampled
residuals) are kept in ``benchmarks/results/sbc_before_solved/`` and
``benchmarks/results/sbc_pilot*/``; this script refuses to add rows to a table of those (its
columns include ``pass_precision``).

The samplers run with numpyro's progress-bar loop, its bars switched off (``TQDM_DISABLE``):
without a progress bar, numpyro 0.22's ``MCMC.run`` compiles its sampling loop anew on every
call (``fori_collect`` passes a fresh ``jax.jit`` wrapper as a static argument, and jit wrappers
compare by identity), which cost two 17 s compilations per replication here, and every
compilation maps new executable memory: after ~2 400 maps a fit the process reached Linux's
``vm.max_map_count`` (65 530) and LLVM failed with "Cannot allocate memory" after ~51 fits.
The progress-bar loop calls one jitted iteration, compiled once. Every finished replication is
on disk, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import os

# One XLA thread: SBC runs for a long time in the background on a shared machine.
os.environ.setdefault(
    "XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
)
# numpyro's progress bars off (tqdm reads this when imported): the samplers use the progress-bar
# loop only because it compiles once (see the module docstring).
os.environ.setdefault("TQDM_DISABLE", "1")

import argparse
import json
import time
from functools import partial
from pathlib import Path

import jax
import numpy as np
import pandas as pd
from numpyro.diagnostics import effective_sample_size
from numpyro.infer import MCMC, NUTS, Predictive, init_to_median
from scipy import stats

from sbi_churn.population.bayes_model import GLOBAL_SITES, population_model
from sbi_churn.population.typegrid import DEFAULT_GRID, TypeGrid

RESULTS = Path(__file__).parents[1] / "results"
SETTINGS = (
    "levels",
    "features",
    "players",
    "warmup",
    "samples",
    "ranks",
    "n_skill",
    "max_failures",
    "exact_attempts",
)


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


class Replicator:
    """One compiled sampler reused for every replication (same shapes, new data)."""

    def __init__(self, args) -> None:
        self.args = args
        grid = TypeGrid(args.n_skill, args.max_failures, args.exact_attempts)
        # Every level observed; the grid bound here so the model's arguments are all arrays
        # and ``jit_model_args`` compiles the sampler once for all replications.
        self.model = partial(population_model, grid=grid)
        kernel = NUTS(
            self.model,
            dense_mass=True,
            target_accept_prob=0.9,
            max_tree_depth=8,
            init_strategy=init_to_median(num_samples=15),
        )
        # One chain; progress_bar=True is the loop that compiles once (bars off: TQDM_DISABLE).
        one_chain = partial(MCMC, kernel, num_chains=1, progress_bar=True, jit_model_args=True)
        self.mcmc = one_chain(num_warmup=args.warmup, num_samples=args.samples)
        self.prior = Predictive(self.model, num_samples=1)

    def __call__(self, seed: int) -> dict:
        args = self.args
        rng = np.random.default_rng(seed)
        x = rng.normal(size=(args.levels, args.features))
        players = np.full(args.levels, float(args.players))
        draw = self.prior(jax.random.PRNGKey(seed), x, None, None, None, players)
        true = flatten({k: np.asarray(v) for k, v in draw.items()}, args.features)[0]
        # A Normal draw of the pass rate can leave (0, 1), where no difficulty gives it.
        pass_rate = np.clip(np.asarray(draw["pass_rate_obs"][0], dtype=float), 1e-6, 1 - 1e-6)
        churn_rate = np.asarray(draw["churn_rate_obs"][0], dtype=float) / players
        start = time.process_time()
        self.mcmc.run(
            jax.random.PRNGKey(seed + 1),
            x,
            None,
            pass_rate,
            churn_rate,
            players,
            extra_fields=("diverging", "num_steps"),
        )
        samples = self.mcmc.get_samples()
        post = flatten({k: np.asarray(v) for k, v in samples.items()}, args.features)
        keep = np.linspace(0, len(post) - 1, args.ranks - 1).round().astype(int)
        ranks = (post[keep] < true[None, :]).sum(axis=0)
        ess = effective_sample_size(post[None])  # (1 chain, draws, parameters)
        extra = self.mcmc.get_extra_fields()
        return {
            "seed": seed,
            **dict(zip(scalar_names(args.features), ranks.tolist(), strict=True)),
            "min_bulk_ess": float(np.min(ess)),
            "divergences": int(np.sum(extra["diverging"])),
            "mean_steps": float(np.mean(extra["num_steps"])),
            "cpu_s": time.process_time() - start,
        }


def summarise(table: pd.DataFrame, args) -> tuple[str, list[dict]]:
    """Chi-square uniformity per parameter; the text report and the per-parameter rows."""
    names = scalar_names(args.features)
    edges = np.linspace(0, args.ranks, args.bins + 1)
    rows = []
    for name in names:
        counts, _ = np.histogram(table[name], bins=edges)
        rows.append(
            {"parameter": name, "counts": counts, "p_value": stats.chisquare(counts).pvalue}
        )
    threshold = 0.01 / len(names)
    uniform = all(r["p_value"] > threshold for r in rows)
    lines = [
        "SBC of the Bayesian population model (benchmarks/studies/sbc_population.py)",
        f"settings: {json.dumps({k: getattr(args, k) for k in SETTINGS})}",
        f"replications done: {len(table)} (seeds {table.seed.min()}..{table.seed.max()})",
        f"thinned draws per fit: {args.ranks - 1}; smallest bulk ESS of a global parameter per "
        f"fit: median {table.min_bulk_ess.median():.0f}, 5th percentile "
        f"{table.min_bulk_ess.quantile(0.05):.0f}",
        f"divergences: {int(table.divergences.sum())} in all, in "
        f"{int((table.divergences > 0).sum())} fits; mean leapfrog steps "
        f"{table.mean_steps.mean():.1f}; CPU per fit {table.cpu_s.median():.1f} s (median)",
        f"test: Pearson chi-square on {args.bins} equal rank bins ({args.bins - 1} dof) per "
        f"parameter; Bonferroni family-wise 1 %: p > {threshold:.2g} each",
        "",
        f"{'parameter':28s} {'p':>7s}  rank-bin counts",
    ]
    lines += [
        f"{r['parameter']:28s} {r['p_value']:7.3f}  {' '.join(f'{c:3d}' for c in r['counts'])}"
        for r in rows
    ]
    lines += ["", f"all ranks uniform at family-wise 1 %: {uniform}"]
    return "\n".join(lines) + "\n", rows


def plot(rows: list[dict], n_reps: int, bins: int, path: Path) -> None:
    """Rank histograms, one panel per parameter, with the uniform's 99 % band per bin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 4
    fig, axes = plt.subplots(
        -(-len(rows) // cols), cols, figsize=(3 * cols, 2.2 * -(-len(rows) // cols))
    )
    lo, hi = stats.binom.ppf([0.005, 0.995], n_reps, 1 / bins)
    for ax, row in zip(axes.flat, rows, strict=False):
        ax.axhspan(lo, hi, color="0.85")
        ax.bar(np.arange(bins), row["counts"], width=0.9, color="tab:blue")
        ax.axhline(n_reps / bins, color="k", lw=0.8)
        ax.set_title(f"{row['parameter']}  p={row['p_value']:.2f}", fontsize=8)
        ax.set_xticks([])
    for ax in axes.flat[len(rows) :]:
        ax.axis("off")
    fig.suptitle(f"SBC rank histograms, {n_reps} replications (grey: uniform's 99 % band)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--replications", type=int, default=100)
    parser.add_argument("--levels", type=int, default=30)
    parser.add_argument("--features", type=int, default=2)
    parser.add_argument("--players", type=int, default=5000)
    parser.add_argument("--warmup", type=int, default=300)
    parser.add_argument("--samples", type=int, default=300)
    parser.add_argument("--ranks", type=int, default=40, help="thinned draws + 1")
    parser.add_argument("--bins", type=int, default=10)
    parser.add_argument("--n-skill", type=int, default=6)
    parser.add_argument("--max-failures", type=int, default=12)
    parser.add_argument(
        "--exact-attempts",
        type=int,
        default=DEFAULT_GRID.exact_attempts,
        help="attempts of one grid entry each (later ones in blocks)",
    )
    parser.add_argument("--seeds", default=None, help="comma-separated seeds to run instead")
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("--quick", action="store_true", help="tiny budgets, a scratch folder")
    args = parser.parse_args()
    try:
        seeds = (
            [int(s) for s in args.seeds.split(",")]
            if args.seeds
            else [1000 + r for r in range(args.replications)]
        )
    except ValueError:
        parser.error(f"--seeds {args.seeds!r}: comma-separated integers, e.g. 1028,1072")
    if args.quick:
        args.warmup, args.samples, args.out = 50, 78, Path("/tmp/sbc_quick")
    args.out.mkdir(parents=True, exist_ok=True)
    csv = args.out / "sbc_population_ranks.csv"
    settings_file = args.out / "sbc_population_settings.json"
    done = set()
    if csv.exists():
        table = pd.read_csv(csv)
        if "pass_precision" in table:
            raise SystemExit(
                f"{csv} holds ranks of the model before (a pass_precision column); "
                "use another --out, or move the CSV and settings away to start over"
            )
        done = set(table.seed)
    settings = {k: getattr(args, k) for k in SETTINGS}
    recorded = json.loads(settings_file.read_text()) if settings_file.exists() else settings
    if recorded != settings:
        raise SystemExit(
            f"{settings_file} records other settings ({settings_file.read_text().strip()}); "
            "rerun with those, or remove the CSV and settings to start over"
        )
    settings_file.write_text(json.dumps(settings) + "\n")
    todo = [seed for seed in seeds if seed not in done]
    run = Replicator(args)
    start = time.perf_counter()
    for i, seed in enumerate(todo):
        row = run(seed)
        pd.DataFrame([row]).to_csv(csv, mode="a", header=not csv.exists(), index=False)
        print(
            f"seed {seed} ({i + 1}/{len(todo)} this run): {row['cpu_s']:.1f} s CPU, min ESS "
            f"{row['min_bulk_ess']:.0f}, {row['divergences']} divergences; "
            f"{time.perf_counter() - start:.0f} s elapsed, load {os.getloadavg()[0]:.1f}",
            flush=True,
        )
    table = pd.read_csv(csv)
    text, rows = summarise(table, args)
    print(text)
    (args.out / "sbc_population.txt").write_text(text)
    plot(rows, len(table), args.bins, args.out / "sbc_population.png")


if __name__ == "__main__":
    main()
