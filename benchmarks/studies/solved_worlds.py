"""Study: the solved-difficulty population model (``solved_difficulties/``) on the worlds of
``benchmarks/bench_worlds.py``, scored as bench_worlds scores the package's model.

Per world (``bundled``, ``model``, ``misspecified-<seed>``, built by bench_worlds's
``build_world``): the covariates the package's predictor would see (its released-level design
with the position trend), a NUTS fit (``--chains`` x (``--warmup`` + ``--draws``), dense mass
over the globals), then the held-out levels forecast from the posterior: each draw's solved
difficulties of the fitted levels, new levels' residuals from their prior, the mean field over
the whole sequence, and the telemetry's noise (a Beta-binomial churn count, the pass rate's
sampling noise). Printed per world: the diagnostics of the globals (max R-hat, min bulk and
tail ESS, divergences, fit wall time, min bulk ESS per second), the 90 % and 50 % interval
coverage of pass and churn with its binomial standard error, and the MSE of the posterior mean;
beside it the package model's line from the newest ``benchmarks/results/bench_worlds/`` result
of that world, and the pooled coverage over the worlds run.

    python benchmarks/studies/solved_worlds.py --worlds misspecified-0 model bundled

Results: ``benchmarks/results/solved_difficulties.txt``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_force_host_platform_device_count=4")
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench_worlds

import arviz as az
import jax
import jax.numpy as jnp
import numpy as np
from bench_solved_difficulties import SOLVED_GLOBALS, run_nuts
from solved_difficulties.blocked import BlockedGrid
from solved_difficulties.cascade import mean_field_rates
from solved_difficulties.model import solved_population_model

from sbi_churn.population.bayes_model import population_params, skill_scale
from sbi_churn.population.typegrid import DEFAULT_GRID, TypeGrid
from sbi_churn.predictors.base import check_fit_inputs
from sbi_churn.predictors.bayesian import _covariates
from sbi_churn.predictors.design import ReleasedDesign

RESULTS = Path(__file__).resolve().parents[1] / "results" / "bench_worlds"


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--worlds", nargs="+", default=["misspecified-0"])
    parser.add_argument("--chains", type=int, default=4)
    parser.add_argument("--warmup", type=int, default=250)
    parser.add_argument("--draws", type=int, default=250)
    parser.add_argument("--levels", type=int, default=168)
    parser.add_argument("--players", type=int, default=100_000)
    parser.add_argument("--data-seed", type=int, default=0)
    parser.add_argument("--max-failures", type=int, default=DEFAULT_GRID.max_failures)
    parser.add_argument(
        "--blocked",
        action="store_true",
        help="a blocked attempt axis (solved_difficulties.blocked.BlockedGrid()) instead",
    )
    parser.add_argument(
        "--save-draws", type=Path, help="folder for each world's draws of the globals (.npz)"
    )
    return parser.parse_args()


def covariates(features, human, cut: int):
    """The package predictor's covariates and the fitted levels' telemetry (bench_worlds)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # constant best-run features, left out as in forecast
        feats, human_by_level = check_fit_inputs(features, human)
        fitted = human_by_level[human_by_level.index <= cut]
        design = ReleasedDesign().fit(feats, fitted.index)
    raw = feats.to_numpy(dtype=float)
    x = _covariates(design, raw, len(raw), True)
    return x, human_by_level, fitted


def forecast(draws: dict, x: np.ndarray, players, grid, rng) -> dict:
    """Predictive draws of every level's telemetry ``(draws, L)`` (module docstring)."""
    n_draws = draws["difficulty_intercept"].shape[0]
    n_levels = x.shape[0]
    scale = skill_scale(draws["skill_sd"])
    mean_d = draws["difficulty_intercept"][:, None] + draws["difficulty_coef"] @ x.T
    eps = rng.normal(size=(n_draws, n_levels))
    d = scale[:, None] * (mean_d + draws["difficulty_sd"][:, None] * eps)
    through = draws["solved_difficulty"].shape[1]
    d[:, :through] = draws["solved_difficulty"]  # solved where observed, sampled elsewhere
    population = population_params(draws)._replace(temperature=np.ones(n_draws))
    # the model's own mean field on the model's grid
    rates = jax.vmap(lambda dd, p: mean_field_rates(dd, p, grid))(
        jnp.asarray(d, jnp.float32), jax.tree.map(jnp.asarray, population)
    )
    pass_mean = np.asarray(rates["pass_rate"], dtype=float)
    churn_mean = np.clip(np.asarray(rates["churn_rate"], dtype=float), 1e-6, 1 - 1e-6)
    kappa = draws["churn_precision"][:, None]
    churn_p = rng.beta(churn_mean * kappa, (1 - churn_mean) * kappa)
    n = np.asarray(players, dtype=float)[None, :]
    churn = rng.binomial(n.astype(np.int64), churn_p) / n
    sampling_sd = np.sqrt(np.clip(pass_mean * (1 - pass_mean), 0, None) / n)
    return {"pass": pass_mean + sampling_sd * rng.normal(size=pass_mean.shape), "churn": churn}


def run_world(name: str, args: argparse.Namespace) -> dict:
    from bench_worlds import build_world

    features, human, cut, _ = build_world(name, args)
    grid = BlockedGrid() if args.blocked else TypeGrid(DEFAULT_GRID.n_skill, args.max_failures)
    x, human_by_level, fitted = covariates(features, human, cut)
    levels = human_by_level.index.to_numpy()
    observed_levels = fitted.index.to_numpy() - 1
    kwargs = {
        "features": x,
        "observed_levels": observed_levels,
        "pass_rate": fitted["pass_rate"].to_numpy(),
        "churn_rate": fitted["churn_rate"].to_numpy(),
        "players": fitted["players"].to_numpy(dtype=float),
        "grid": grid,
    }
    samples, extra, wall = run_nuts(
        solved_population_model, kwargs, SOLVED_GLOBALS, args, target_accept=0.85
    )
    posterior = az.from_dict(posterior={k: np.asarray(samples[k]) for k in SOLVED_GLOBALS})
    rhat = float(max(np.nanmax(v.values) for v in az.rhat(posterior).data_vars.values()))
    bulk = {k: float(np.min(v.values)) for k, v in az.ess(posterior).data_vars.items()}
    tail = float(min(np.min(v.values) for v in az.ess(posterior, method="tail").data_vars.values()))
    worst = min(bulk, key=bulk.get)

    if args.save_draws:
        args.save_draws.mkdir(parents=True, exist_ok=True)
        np.savez(args.save_draws / f"{name}.npz", **{k: samples[k] for k in SOLVED_GLOBALS})
    flat = {k: np.asarray(v).reshape(-1, *np.shape(v)[2:]) for k, v in samples.items()}
    # every level's players: the fitted ones', and the held-out ones' from their telemetry
    predictive = forecast(
        {**flat, "solved_difficulty": flat["difficulty"]},
        x,
        human_by_level["players"].to_numpy(),
        grid,
        np.random.default_rng(0),
    )
    held = levels > cut
    scores = {}
    for short, col in (("pass", "pass_rate"), ("churn", "churn_rate")):
        truth = human_by_level[col].to_numpy()[held]
        sim = predictive[short][:, held]
        for p in (90, 50):
            lo, hi = np.quantile(sim, [(1 - p / 100) / 2, 1 - (1 - p / 100) / 2], axis=0)
            inside = (truth >= lo) & (truth <= hi)
            scores[f"{short}_cov{p}"] = (float(inside.mean()), int(inside.size), inside)
        scores[f"{short}_mse"] = float(np.mean((sim.mean(axis=0) - truth) ** 2))
    return {
        "world": name,
        "held": int(held.sum()),
        "max_rhat": rhat,
        "min_bulk": bulk[worst],
        "min_bulk_site": worst,
        "min_tail": tail,
        "divergences": int(np.sum(extra["diverging"])),
        "steps": float(np.mean(extra["num_steps"])),
        "wall": wall,
        "scores": scores,
    }


def package_line(name: str) -> str:
    """The package model's figures from the newest bench_worlds result of this world."""
    found = sorted(
        ((json.loads(p.read_text()), p.name) for p in RESULTS.glob(f"{name}_*.json")),
        key=lambda item: item[0]["written"],
    )
    if not found:
        return "package: no bench_worlds result for this world"
    stored, file_name = found[-1]
    data = stored["result"]
    dg, cov = data["diagnostics"], data["coverage"]
    score = data["scores"]["bayesian"]

    def pct(key):
        return f"{100 * cov[key]['coverage']:.0f}%"

    return (
        f"package ({file_name}, {stored['written']}): R-hat {dg['max_rhat']:.3f}, "
        f"bulk {dg['min_bulk_ess']:.0f} ({dg['min_bulk_ess_site']}), "
        f"tail {dg['min_tail_ess']:.0f}, {dg['divergences']} div, "
        f"fit {dg['fit_wall_s']:.0f} s, {dg['mean_leapfrog_steps']:.1f} steps; cover 90 % "
        f"pass {pct('pass_90')} churn {pct('churn_90')}, 50 % pass {pct('pass_50')} "
        f"churn {pct('churn_50')}; MSE pass {score['pass_mse']:.2e} "
        f"churn {score['churn_mse']:.2e}"
    )


def main() -> None:
    args = parse_args()
    print(
        f"solved model, NUTS {args.chains} x ({args.warmup} + {args.draws}), dense mass over "
        "the globals, target_accept 0.85, seed 0; grid "
        + (str(BlockedGrid()) if args.blocked else f"8 x {args.max_failures}"),
        flush=True,
    )
    pooled: dict[str, list] = {}
    for name in args.worlds:
        r = run_world(name, args)
        s = r["scores"]

        def cov(key, s=s):
            c, n, inside = s[key]
            pooled.setdefault(key, []).append(inside)
            return f"{100 * c:.0f}%±{100 * np.sqrt(c * (1 - c) / n):.0f}"

        print(
            f"{name} (held {r['held']}): R-hat {r['max_rhat']:.3f}, bulk {r['min_bulk']:.0f} "
            f"({r['min_bulk_site']}), tail {r['min_tail']:.0f}, {r['divergences']} div, fit "
            f"{r['wall']:.0f} s, {r['steps']:.1f} steps, {r['min_bulk'] / r['wall']:.2f} ESS/s; "
            f"cover 90 % pass {cov('pass_cov90')} churn {cov('churn_cov90')}, 50 % pass "
            f"{cov('pass_cov50')} churn {cov('churn_cov50')}; MSE pass {s['pass_mse']:.2e} "
            f"churn {s['churn_mse']:.2e}",
            flush=True,
        )
        print("  " + package_line(name), flush=True)
    for key, parts in pooled.items():
        inside = np.concatenate(parts)
        c = inside.mean()
        print(f"pooled {key}: {100 * c:.1f}% ± {100 * np.sqrt(c * (1 - c) / inside.size):.1f}")


if __name__ == "__main__":
    main()
